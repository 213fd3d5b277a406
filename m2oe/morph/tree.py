"""Trees of modules: which module docks to which port of which parent, at which yaw.

A :class:`Tree` lists its modules (:class:`Node`) in learning order, each docked to a port of its
parent: the hub's (the hub gets one port per child, at equal angles in the children's order) or an
earlier module's.  A module type docks by what it has (:func:`docking`): a module with a limb on
wheels (``arm``) by its limb end, to the hub or to an ``out_port`` (the back of a wheel module); a
bare wheel module (``wheel``) by its ``front_port``, held 0.3 m behind an ``out_port`` (a cart's
rigid coupler); a bare limb (``limb``) by its first joint, on a wheel module's ``top_port``.  A tree
without a hub is a chain from module 0, which has wheels.  A node's ``yaw`` (degrees) turns its
first limb joint away from the default pose: an ``arm``'s wheel module turns about it (a star's
spokes roll along the hub's x, a follower rolls parallel to its parent), a mounted limb turns on
its wheel module.

Text form (what ``--morphs``, ``--tree`` and the zero-shot suite take)::

    arm                      one module (Minimal)
    arm>arm>arm              a chain: each ``>`` docks the next module to the previous one's out_port
    hub(arm,arm,arm)         a star (Tricycle)
    hub(arm>arm,arm@90,arm)  a tree: a spoke with a follower, a spoke turned by 90°, a plain spoke
    wheel[limb]>wheel        mixed types: ``[X]`` mounts X on the module's top_port (a wheel module
                             carrying a limb), coupled to a bare wheel module behind it

:func:`canonical` is the text of a tree's structure with the hub's children in a fixed order among
their rotations and mirror images (a mirror image negates every yaw): two trees with the same
canonical text are one structure for held-out tests.
"""

from __future__ import annotations

import hashlib
import math
import re
from dataclasses import dataclass

import numpy as np

from m2oe.morph.arm import PORT_LIMB_END, PORT_OUT, PORT_TOP
from m2oe.morph.modules import ModuleType, module_type
from m2oe.morph.morphology import MAX_MODULES, Morphology, build_morphology, default_name, is_carrier
from m2oe.morph.stance import (
    HEAD_PITCH,
    STAR_PORT_HEIGHT,
    bridge_pitch,
    module_angles,
    spoke_pitch,
    tripod_pitch,
    wrap,
)

HUB = "hub"
KINDS = ("single", "chain", "star", "tree")
_NAME = r"([a-z][a-z0-9_]*)(?:@(-?\d+(?:\.\d+)?))?"
_MODULE = re.compile(_NAME + r"(?:\[" + _NAME + r"\])?")
DOCKINGS = ("limb_end", "front", "mount")


def docking(t: ModuleType) -> str:
    """How a module of type ``t`` docks in a tree: ``limb_end`` (a limb on wheels, as ``arm``: to
    the hub or an ``out_port``), ``front`` (a bare wheel module: its front port coupled behind an
    ``out_port``) or ``mount`` (a bare limb: its first joint on a ``top_port``)."""
    if t.wheel is not None and t.limb is not None and {PORT_OUT, PORT_LIMB_END} <= set(t.ports):
        return "limb_end"
    if is_carrier(t):
        return "front"
    if t.limb is not None and t.wheel is None:
        return "mount"
    raise ValueError(
        f"module type {t.name!r} cannot take part in a tree: it needs a limb on a wheel module with ports "
        f"{[PORT_OUT, PORT_LIMB_END]} (as 'arm' has), to be a wheel module with a front, out and top port "
        "(as 'wheel') or a limb without wheels (as 'limb')"
    )


@dataclass(frozen=True)
class Node:
    """One module of a tree: its type, the node it docks to (``None``: the hub, or the root of a
    tree without a hub), that parent's port, and its yaw in degrees."""

    module: str = "arm"
    parent: int | None = None
    port: str = PORT_OUT
    yaw: float = 0.0


@dataclass(frozen=True)
class Tree:
    """Modules in learning order, docked to a hub (``hub=True``) or, without one, a chain from node 0."""

    nodes: tuple[Node, ...]
    hub: bool = False

    def __post_init__(self) -> None:
        nodes = self.nodes
        if not 1 <= len(nodes) <= MAX_MODULES:
            raise ValueError(f"a tree of {len(nodes)} modules; expected 1 to {MAX_MODULES}")
        types = [module_type(node.module) for node in nodes]
        used = set()
        for i, (node, t) in enumerate(zip(nodes, types)):
            how = docking(t)
            if not math.isfinite(node.yaw):
                raise ValueError(f"module {i}: yaw {node.yaw!r} is not a finite number of degrees")
            if node.yaw and t.limb is None:
                raise ValueError(f"module {i}: {t.name!r} has no limb joint to turn by @{node.yaw:g}")
            if node.parent is None:
                _check_root(i, t, how, self.hub)
                continue
            if not (isinstance(node.parent, int) and 0 <= node.parent < i):
                raise ValueError(f"module {i}: parent {node.parent!r} must be an earlier module's index (0 to {i - 1})")
            port = PORT_TOP if how == "mount" else PORT_OUT
            if node.port != port:
                raise ValueError(f"module {i}: {t.name!r} docks to a {port!r}, not to a {node.port!r}")
            if port not in types[node.parent].ports:
                raise ValueError(
                    f"module {i}: {t.name!r} docks to a {port!r}, which module {node.parent} "
                    f"({types[node.parent].name!r}) lacks: its ports are {list(types[node.parent].ports)}"
                )
            if (node.parent, node.port) in used:
                raise ValueError(f"module {i}: port {node.port!r} of module {node.parent} is taken")
            used.add((node.parent, node.port))
        if self.hub and len(self.hub_children) < 2:
            raise ValueError(f"a hub needs at least 2 modules docked to it, got {len(self.hub_children)}")
        wheeled = [i for i, t in enumerate(types) if t.wheel is not None]
        if len(wheeled) == 1 and is_carrier(types[0]) and len(nodes) != 2:
            raise ValueError(f"a lone {types[0].name!r} module needs exactly one limb, its third foot, to stand")

    @property
    def hub_children(self) -> list[int]:
        return [i for i, n in enumerate(self.nodes) if n.parent is None] if self.hub else []

    @property
    def kind(self) -> str:
        """``single``, ``chain``, ``star`` (every module on the hub) or ``tree``."""
        if not self.hub:
            return "single" if len(self.nodes) == 1 else "chain"
        return "star" if len(self.hub_children) == len(self.nodes) else "tree"

    def children(self, i: int, port: str = PORT_OUT) -> list[int]:
        """The modules docked to ``port`` of module ``i``."""
        return [k for k, n in enumerate(self.nodes) if n.parent == i and n.port == port]

    def text(self) -> str:
        """The text form, which :func:`parse` reads back."""
        if not self.hub:
            return self._chain_text(0)
        return f"{HUB}(" + ",".join(self._chain_text(i) for i in self.hub_children) + ")"

    def _chain_text(self, i: int, sign: float = 1.0) -> str:
        parts = []
        while True:
            node = self.nodes[i]
            parts.append(
                _module_text(node, sign)
                + "".join(f"[{_module_text(self.nodes[k], sign)}]" for k in self.children(i, PORT_TOP))
            )
            nxt = self.children(i)
            if not nxt:
                return ">".join(parts)
            i = nxt[0]


def _check_root(i: int, t: ModuleType, how: str, hub: bool) -> None:
    """Refuse module ``i`` without a parent where it cannot be one: on a hub only a limb end docks;
    without a hub, module 0 is the root and needs wheels."""
    if hub and how != "limb_end":
        raise ValueError(f"module {i}: {t.name!r} cannot dock to the hub, which holds limb ends (as 'arm' has)")
    if not hub and i > 0:
        raise ValueError(f"module {i} has no parent; only module 0 may, in a tree without a hub")
    if not hub and t.wheel is None:
        raise ValueError(
            f"module 0: {t.name!r} has no wheels to be the root; mount it on a wheel module ('wheel[{t.name}]')"
        )


def _module_text(node: Node, sign: float) -> str:
    yaw = _degrees(sign * node.yaw)
    return node.module + (f"@{yaw:g}" if yaw else "")


def _degrees(yaw: float) -> float:
    """``yaw`` in (-180, 180], rounded to a thousandth of a degree."""
    turn = round(yaw % 360.0, 3) % 360.0
    return (turn - 360.0 if turn > 180.0 else turn) + 0.0


def parse(text: str) -> Tree:
    """The tree written ``text`` (see the module docstring); a bad text raises a one-line ``ValueError``."""
    if not isinstance(text, str):
        raise ValueError(f"a tree is a text such as 'hub(arm>arm,arm,arm)', got {text!r}")
    body = text.replace(" ", "")
    hub = body.startswith(f"{HUB}(") and body.endswith(")")
    chains = body[len(HUB) + 1 : -1].split(",") if hub else [body]
    nodes: list[Node] = []
    for chain in chains:
        parent = None
        for part in chain.split(">"):
            match = _MODULE.fullmatch(part)
            if match is None:
                raise ValueError(
                    f"tree {text!r}: {part!r} is not a module such as 'arm', 'arm@90' or 'wheel[limb]'; "
                    "expected e.g. 'arm>arm' or 'hub(arm>arm,arm,arm)'"
                )
            nodes.append(Node(match[1], parent, PORT_OUT, float(match[2] or 0.0)))
            parent = len(nodes) - 1
            if match[3] is not None:
                nodes.append(Node(match[3], parent, PORT_TOP, float(match[4] or 0.0)))
    try:
        return Tree(tuple(nodes), hub)
    except ValueError as exc:
        raise ValueError(f"tree {text!r}: {exc}") from None


def of_topology(names: list[str], topology: str) -> Tree:
    """The tree of ``compose(names, topology)``: ``single``, ``chain`` or ``star``."""
    if topology == "star":
        return Tree(tuple(Node(n) for n in names), hub=True)
    return Tree(tuple(Node(n, None if i == 0 else i - 1) for i, n in enumerate(names)))


def canonical(tree: Tree) -> str:
    """The structure's text, the same for every order of the hub's children that is a rotation or
    a mirror image of it (the smallest such text)."""
    if not tree.hub:
        return tree.text()
    roots = tree.hub_children
    forms = []
    for sign, order in ((1.0, roots), (-1.0, roots[::-1])):
        chains = [tree._chain_text(i, sign) for i in order]
        forms += [chains[k:] + chains[:k] for k in range(len(chains))]
    return f"{HUB}(" + ",".join(min(forms)) + ")"


def _poses(tree: Tree, types: list[ModuleType]) -> tuple[list[str], list[np.ndarray], float]:
    """Each module's role and default joint angles, and the root body's standing height."""
    yaws = [math.radians(n.yaw) for n in tree.nodes]
    angles: list[np.ndarray | None] = [None] * len(types)
    roles = ["bridge"] * len(types)
    if tree.hub:
        spokes = tree.hub_children
        root_z = max(types[i].wheel_radius for i in spokes) + STAR_PORT_HEIGHT
        for j, i in enumerate(spokes):
            roles[i] = "spoke"
            pitch = spoke_pitch(types[i], root_z - types[i].wheel_radius)
            limb_yaw = 2 * math.pi * j / len(spokes) + math.pi  # the limb points from the module to the hub
            yaw = min((wrap(limb_yaw - heading) for heading in (0.0, math.pi)), key=abs)  # wheels roll along x
            angles[i] = module_angles(types[i], wrap(yaw + yaws[i]), pitch)
    else:
        t = types[0]
        root_z = t.wheel_radius
        if docking(t) == "front":
            roles[0], angles[0] = "carrier", module_angles(t)
        else:
            roles[0] = "tripod" if len(types) == 1 else "head"
            pitch = tripod_pitch(t.limb, t.wheel) if len(types) == 1 else HEAD_PITCH
            angles[0] = module_angles(t, wrap(yaws[0]), pitch)
    lone_wheel = sum(t.wheel is not None for t in types) == 1  # a mounted limb is then the third foot
    for i, node in enumerate(tree.nodes):
        if node.parent is None:
            continue
        t, parent = types[i], types[node.parent]
        how = docking(t)
        if how == "front":
            roles[i], angles[i] = "carrier", module_angles(t)
        elif how == "mount":
            roles[i] = "tripod" if lone_wheel else "head"
            angles[i] = module_angles(
                t, wrap(yaws[i]), tripod_pitch(t.limb, parent.wheel) if lone_wheel else HEAD_PITCH
            )
        else:
            angles[i] = module_angles(t, wrap(yaws[i]), bridge_pitch(parent, t))
    return roles, angles, root_z


def tree_name(tree: Tree) -> str:
    """Today's names for plain single modules, chains and stars (``dragon``, ``chain4_arm``); any
    other tree is named by its kind, size and a digest of its canonical text (``tree5_3f2a1c``)."""
    names = [n.module for n in tree.nodes]
    if tree.kind != "tree" and not any(n.yaw for n in tree.nodes) and len(set(names)) == 1:
        return default_name(names, tree.kind)
    digest = hashlib.sha1(canonical(tree).encode()).hexdigest()[:6]
    return f"{tree.kind}{len(names)}_{digest}"


def compose_tree(tree: Tree | str, name: str | None = None) -> Morphology:
    """The morphology of ``tree`` (a :class:`Tree` or its text), named ``name`` or :func:`tree_name`."""
    tree = parse(tree) if isinstance(tree, str) else tree
    types = [module_type(n.module) for n in tree.nodes]
    roles, angles, root_z = _poses(tree, types)
    by = [docking(t) for t in types]
    docked = [(i, n.parent) for i, n in enumerate(tree.nodes) if n.parent is not None or tree.hub]
    return build_morphology(
        tree_name(tree) if name is None else name,
        [n.module for n in tree.nodes],
        tree.kind,
        roles,
        angles,
        root_z,
        [(i, parent) for i, parent in docked if by[i] == "limb_end"],
        hub_ports=len(tree.hub_children),
        couplings=[(i, parent) for i, parent in docked if by[i] == "front"],
        mounts={i: parent for i, parent in docked if by[i] == "mount"},
    )


def is_tree_text(text: str) -> bool:
    return any(mark in text for mark in ">(@[")
