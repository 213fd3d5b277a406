"""What to simulate: the scene's morphologies, terrain, physics and its randomization.

A :class:`SceneSpec` is all a backend needs to build a :class:`~m2oe.backends.base.Scene`; the
contract the built scene then follows is :mod:`m2oe.backends.base`, which re-exports these names.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass, field
from typing import Any, Sequence

import numpy as np

from m2oe.morph import Morphology
from m2oe.terrains import Flat, Terrain
from m2oe.terrains import parse as parse_terrain

LUNAR_GRAVITY = 1.62
"""m/s², the paper's own code's gravity (Moonbot is a lunar robot)."""
EARTH_GRAVITY = 9.81
GRAVITY_NAMES = {"moon": LUNAR_GRAVITY, "earth": EARTH_GRAVITY}
MAX_GRAVITY = 100.0
"""m/s², above any planet's surface gravity (Jupiter's is 24.8): a larger value is a typo."""
MAX_RANDOMIZATION = 10.0
"""The largest wheel friction coefficient or base-mass factor a world may draw."""


def usable_cores() -> int:
    """The CPU cores this process may run on (its affinity: ``taskset`` narrows it), else every core."""
    return len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count() or 1


def parse_gravity(value: str | float) -> float:
    """``"moon"``, ``"earth"`` or a number of m/s² (the magnitude, pointing along −z) → m/s²."""
    if isinstance(value, str) and value.strip().lower() in GRAVITY_NAMES:
        return GRAVITY_NAMES[value.strip().lower()]
    try:
        g = float(value)
    except (TypeError, ValueError):
        g = math.nan
    if not (math.isfinite(g) and 0 < g <= MAX_GRAVITY):
        raise ValueError(
            f"gravity {value!r} is invalid; expected 'moon', 'earth' or a number of m/s² in (0, {MAX_GRAVITY:g}]"
        )
    return g


@dataclass
class TerrainSpec:
    """One terrain layer per morphology, stacked along z, each with the ground ``ground``: a
    terrain kind of :mod:`m2oe.terrains` (``Wave(amplitude=0.1)``) or its text (``"wave"``,
    ``"rough:amplitude=0.1,seed=3"``, read by :func:`m2oe.terrains.parse`)."""

    ground: Terrain | str = field(default_factory=Flat)
    env_spacing: float = 6.0
    layer_spacing: float = 10.0
    border: float = 10.0
    """How far (m) each layer extends beyond the outermost env origins."""
    friction: float = 1.0

    def __post_init__(self) -> None:
        if isinstance(self.ground, str):
            self.ground = parse_terrain(self.ground)
        if not isinstance(self.ground, Terrain):
            raise ValueError(f"terrain ground {self.ground!r} is invalid; expected a Terrain or its text, e.g. 'wave'")
        for name in ("env_spacing", "layer_spacing", "border"):
            if not getattr(self, name) > 0:
                raise ValueError(f"terrain {name} must be > 0, got {getattr(self, name)!r}")
        if self.friction < 0:
            raise ValueError(f"terrain friction must be >= 0, got {self.friction!r}")

    @property
    def kind(self) -> str:
        """The ground's registered name (``"flat"``, ``"wave"``, …)."""
        return self.ground.name

    @property
    def spawn_clearance(self) -> float:
        """How far above its standing height a robot starts by default (m), so that no wheel
        starts inside the terrain: env origins lie on the surface, but a robot's wheels a metre
        away may stand up to the ground's relief higher.  0 on flat ground."""
        return self.ground.relief

    @property
    def heightfield_cell(self) -> float | None:
        """Heightfield sample spacing (m) every backend samples :meth:`height` at; ``None`` when flat."""
        return self.ground.cell

    def height(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        """Ground height at ``(x, y)`` (m) above the layer's base: the one field every backend
        samples (written once, in the terrain kind, so the backends' terrains cannot drift apart)."""
        x, y = np.asarray(x, dtype=np.float64), np.asarray(y, dtype=np.float64)
        return np.broadcast_to(self.ground.height(x, y), np.broadcast(x, y).shape).astype(np.float64)

    def grid_shape(self, num_worlds: int) -> tuple[int, int]:
        """``(rows, cols)`` of the grid of ``num_worlds`` env origins: as square as possible, filled row by row."""
        cols = math.ceil(math.sqrt(num_worlds))
        return math.ceil(num_worlds / cols), cols

    def env_xy(self, num_worlds: int) -> np.ndarray:
        """Env origins in the horizontal plane, ``[E, 2]`` (m), centred on ``(0, 0)``."""
        rows, cols = self.grid_shape(num_worlds)
        idx = np.arange(num_worlds)
        x = (idx % cols - (cols - 1) / 2.0) * self.env_spacing
        y = (idx // cols - (rows - 1) / 2.0) * self.env_spacing
        return np.stack([x, y], axis=1)


@dataclass
class PhysicsRandomization:
    """Physical parameters drawn once per world and robot when the scene is built (the original
    code's startup events): every wheel's friction coefficient uniform in ``wheel_friction`` and
    the root body's mass (and inertia) scaled by a factor uniform in ``base_mass_scale``.

    MuJoCo has one sliding friction per contact, so the original's static (0.8–1.2) and dynamic
    (0.4–0.9) ranges become the static one: a rolling wheel grips with static friction.
    """

    wheel_friction: tuple[float, float] = (0.8, 1.2)
    base_mass_scale: tuple[float, float] = (0.8, 1.2)

    def __post_init__(self) -> None:
        for name in ("wheel_friction", "base_mass_scale"):
            value = getattr(self, name)
            value = tuple(value) if isinstance(value, list) else value
            ok = (
                isinstance(value, tuple)
                and len(value) == 2
                and all(isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) for v in value)
                and 0 < value[0] <= value[1] <= MAX_RANDOMIZATION
            )
            if not ok:
                raise ValueError(
                    f"PhysicsRandomization.{name} = {value!r} is invalid; expected a (low, high) "
                    f"pair of numbers with 0 < low <= high <= {MAX_RANDOMIZATION:g}"
                )
            setattr(self, name, (float(value[0]), float(value[1])))

    def draw(
        self, seed: int, num_worlds: int, morphologies: Sequence[Morphology]
    ) -> list[tuple[np.ndarray, np.ndarray]]:
        """Per morphology, ``(wheel friction [E, W], root mass scale [E])``, wheels in
        ``body_paths`` order.  Every backend draws through here, so one seed gives the same
        physics on each."""
        rng = np.random.default_rng(seed)
        draws = []
        for morphology in morphologies:
            wheels = sum(len(module.wheel_bodies) for module in morphology.modules)
            friction = rng.uniform(*self.wheel_friction, (num_worlds, wheels))
            draws.append((friction, rng.uniform(*self.base_mass_scale, num_worlds)))
        return draws


@dataclass
class SceneSpec:
    """What to simulate.  Defaults are the paper's: 200 Hz physics, control at 50 Hz, and its
    code's lunar ``gravity`` (m/s², the magnitude of gravity along −z).  ``randomization`` (None:
    the authored values) draws wheel friction and base masses per world and robot, seeded by
    ``seed``."""

    morphologies: Sequence[Morphology]
    num_worlds: int = 1
    terrain: TerrainSpec = field(default_factory=TerrainSpec)
    device: str = "cpu"
    dt: float = 0.005
    decimation: int = 4
    solver: dict[str, Any] = field(default_factory=dict)
    seed: int = 0
    gravity: float = LUNAR_GRAVITY
    randomization: PhysicsRandomization | None = None
    threads: int | None = None

    def __post_init__(self) -> None:
        if len(self.morphologies) == 0:
            raise ValueError("SceneSpec needs at least one morphology, got none")
        names = [m.name for m in self.morphologies]
        if len(set(names)) != len(names):
            raise ValueError(f"morphology names must be unique within a scene, got {names}")
        if not isinstance(self.num_worlds, int) or self.num_worlds < 1:
            raise ValueError(f"num_worlds must be a positive integer, got {self.num_worlds!r}")
        if not self.dt > 0:
            raise ValueError(f"dt must be > 0 seconds, got {self.dt!r}")
        if not isinstance(self.decimation, int) or self.decimation < 1:
            raise ValueError(f"decimation must be a positive integer, got {self.decimation!r}")
        ok = isinstance(self.gravity, (int, float)) and not isinstance(self.gravity, bool)
        if not (ok and math.isfinite(self.gravity) and 0 < self.gravity <= MAX_GRAVITY):
            raise ValueError(
                f"gravity must be a number of m/s² in (0, {MAX_GRAVITY:g}] (along −z), got {self.gravity!r}"
            )
        if self.threads is not None and not (
            isinstance(self.threads, int) and not isinstance(self.threads, bool) and self.threads >= 1
        ):
            raise ValueError(f"threads must be a positive integer or None (every core), got {self.threads!r}")

    @property
    def control_dt(self) -> float:
        """Seconds between two policy actions."""
        return self.dt * self.decimation

    @property
    def joints_per_module(self) -> int:
        """``J`` of every joint tensor of the scene: the most joints a module of it has."""
        return max(m.joints_per_module for m in self.morphologies)
