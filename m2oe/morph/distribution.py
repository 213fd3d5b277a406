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

from m2oe.morph.arm import PORT_OUT, PORT_TOP
from m2oe.morph.modules import module_type
from m2oe.morph.morphology import MAX_MODULES
from m2oe.morph.overlap import spawn_overlaps
from m2oe.morph.tree import Node, Tree, canonical, compose_tree, docking, parse
from m2oe.morph.zeroshot import ZEROSHOT

KINDS = ("single", "chain", "star", "tree")
MAX_TRIES = 200


@dataclass(frozen=True)
class MorphDistribution:
    """What ``random:K`` draws from: each morphology's module count, kind, module types and yaws
    (degrees, one drawn per module with a limb) uniformly from these choices; kinds that cannot
    have a drawn count are skipped (``single`` is 1 module, ``chain`` and ``star`` 2 or more,
    ``tree`` 3 or more).  Module types mix by how they dock (:func:`m2oe.morph.tree.docking`):
    the hub's modules and a lone module are of the types with a limb on wheels (``arm``), any
    other place on a chain takes any type with wheels (``arm``, ``wheel``), and a bare wheel
    module that is not its chain's last place carries a limb type (``limb``) with probability 1/2,
    the limb taking the next place."""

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
                docking(module_type(name))
            except ValueError as exc:
                raise ValueError(f"MorphDistribution.module_types has {name!r}: {exc}") from None
        if not _of(self, "limb_end"):
            raise ValueError(
                f"MorphDistribution.module_types {list(self.module_types)} has no type with a limb on wheels "
                "(such as 'arm') for the hub and lone modules"
            )
        if not any(_fits(k, n) for k in self.kinds for n in self.module_counts):
            raise ValueError(f"no kind of {list(self.kinds)} has a module count of {list(self.module_counts)}")


def _of(dist: MorphDistribution, *dockings: str) -> tuple[str, ...]:
    """The distribution's module types that dock as one of ``dockings``, in its order."""
    return tuple(n for n in dist.module_types if docking(module_type(n)) in dockings)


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

    first, wheeled, limbs = _of(dist, "limb_end"), _of(dist, "limb_end", "front"), _of(dist, "mount")
    nodes: list[Node] = []

    def add(name: str, parent: int | None, port: str = PORT_OUT) -> None:
        yaw = rng.choice(dist.yaws) if module_type(name).limb is not None else 0.0
        nodes.append(Node(name, parent, port, yaw))

    def chain(length: int, parent: int | None, head: tuple[str, ...]) -> None:
        placed = 0
        while placed < length:
            add(rng.choice(head if placed == 0 else wheeled), parent)
            parent, placed = len(nodes) - 1, placed + 1
            if docking(module_type(nodes[-1].module)) == "front" and limbs and placed < length and rng.random() < 0.5:
                add(rng.choice(limbs), parent, PORT_TOP)
                placed += 1

    if kind in ("single", "chain"):
        chain(count, None, first if kind == "single" else wheeled)
        return Tree(tuple(nodes))
    lengths = [1] * count if kind == "star" else _chains(rng, count, rng.randint(2, count - 1))
    for length in lengths:
        chain(length, None, first)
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
