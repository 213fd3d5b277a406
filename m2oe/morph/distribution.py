"""A seeded distribution of module trees for training, which never draws the zero-shot suite.

Draws whose modules overlap at spawn (a chain folded back onto itself by its yaws) are skipped.
A run draws its K morphologies once, at its start, from the run's seed (``--morphs random:K``),
and keeps them: a resumed run reads them back from its ``config.json``.  There is no curriculum:
every world holds one robot of every morphology (homogeneous worlds), so a redraw would rebuild
the scene and its compiled kernels, and the paper's setting is a fixed set of morphologies.
"""

from __future__ import annotations

import random
from dataclasses import dataclass

from m2oe.morph.compose import MAX_MODULES, check_dockable
from m2oe.morph.modules import module_type
from m2oe.morph.overlap import spawn_overlaps
from m2oe.morph.tree import Node, Tree, canonical, compose_tree, parse
from m2oe.morph.zeroshot import ZEROSHOT

KINDS = ("single", "chain", "star", "tree")
MAX_TRIES = 200


@dataclass(frozen=True)
class MorphDistribution:
    """What ``random:K`` draws from: each morphology's module count, kind, module types and yaws
    (degrees, one drawn per module) uniformly from these choices; kinds that cannot have a drawn
    count are skipped (``single`` is 1 module, ``chain`` and ``star`` 2 or more, ``tree`` 3 or more)."""

    module_counts: tuple[int, ...] = (1, 2, 3, 4, 5, 6)
    kinds: tuple[str, ...] = KINDS
    module_types: tuple[str, ...] = ("arm",)
    yaws: tuple[float, ...] = (0.0, 180.0)

    def __post_init__(self) -> None:
        for name in ("module_counts", "kinds", "module_types", "yaws"):
            value = tuple(getattr(self, name))
            object.__setattr__(self, name, value)
            if not value:
                raise ValueError(f"MorphDistribution.{name} is empty; expected at least one choice")
        for count in self.module_counts:
            if not (isinstance(count, int) and 1 <= count <= MAX_MODULES):
                raise ValueError(f"MorphDistribution.module_counts has {count!r}; expected 1 to {MAX_MODULES}")
        for kind in self.kinds:
            if kind not in KINDS:
                raise ValueError(f"MorphDistribution.kinds has {kind!r}; expected some of {list(KINDS)}")
        for name in self.module_types:
            try:
                check_dockable(module_type(name), "tree")
            except ValueError as exc:
                raise ValueError(f"MorphDistribution.module_types has {name!r}: {exc}") from None
        if not any(_fits(k, n) for k in self.kinds for n in self.module_counts):
            raise ValueError(f"no kind of {list(self.kinds)} has a module count of {list(self.module_counts)}")


def _fits(kind: str, count: int) -> bool:
    return {"single": count == 1, "chain": count >= 2, "star": count >= 2, "tree": count >= 3}[kind]


def _chains(rng: random.Random, count: int, roots: int) -> list[int]:
    """Lengths of ``roots`` chains of ``count`` modules in all, each at least 1."""
    cuts = sorted(rng.sample(range(1, count), roots - 1))
    return [b - a for a, b in zip([0, *cuts], [*cuts, count])]


def draw_tree(dist: MorphDistribution, rng: random.Random) -> Tree:
    """One tree of ``dist``."""
    pairs = [(k, n) for k in dist.kinds for n in dist.module_counts if _fits(k, n)]
    kind, count = rng.choice(pairs)

    def node(parent: int | None) -> Node:
        return Node(rng.choice(dist.module_types), parent, yaw=rng.choice(dist.yaws))

    if kind in ("single", "chain"):
        return Tree(tuple(node(None if i == 0 else i - 1) for i in range(count)))
    lengths = [1] * count if kind == "star" else _chains(rng, count, rng.randint(2, count - 1))
    nodes: list[Node] = []
    for length in lengths:
        for k in range(length):
            nodes.append(node(None if k == 0 else len(nodes) - 1))
    return Tree(tuple(nodes), hub=True)


HELD_OUT = frozenset(canonical(parse(t)) for t in ZEROSHOT)
"""The canonical forms of the zero-shot suite."""


def draw(dist: MorphDistribution, k: int, seed: int) -> list[str]:
    """``k`` trees of different structure (tree texts), none of the zero-shot suite and none whose
    modules overlap at spawn (they are skipped), from ``seed``."""
    if not (isinstance(k, int) and k >= 1):
        raise ValueError(f"random:{k}: expected a positive number of morphologies")
    rng = random.Random(seed)
    drawn: dict[str, str] = {}
    tries = 0
    while len(drawn) < k:
        tries += 1
        if tries > MAX_TRIES * k:
            raise ValueError(
                f"random:{k}: the distribution {dist} gave only {len(drawn)} different morphologies "
                "outside the zero-shot suite without overlapping modules; widen it or draw fewer"
            )
        tree = draw_tree(dist, rng)
        key = canonical(tree)
        if key not in HELD_OUT and key not in drawn and not spawn_overlaps(compose_tree(tree)):
            drawn[key] = tree.text()
    return list(drawn.values())
