"""The seam between learning and simulation.

Everything in ``m2oe.core`` talks to a simulator only through the types in this file.  A backend
builds a :class:`Scene` from a :class:`SceneSpec`; the scene holds ``num_worlds`` copies of every
requested morphology and exposes each morphology as a :class:`RobotGroup` of batched torch tensors
on the scene's device, refreshed after every control step.

Conventions (every backend follows them, so a policy moves between simulators unchanged):

* Quaternions are ``(x, y, z, w)`` (Newton's and Warp's order).
* ``*_w`` tensors are in the world frame, ``*_b`` tensors in the root body's frame.  Positions in the
  world frame are relative to the env's origin on its terrain layer (``env_origins``), so every env
  of every layer starts near ``(0, 0, standing height)``.
* Per-module tensors are ``[E, M, ...]`` with modules in the morphology's order and each module's
  nine joints in the order of :data:`m2oe.morph.JOINTS_PER_MODULE` (7 arm joints, then the left and
  right wheel).
* Actions: one ``[E, M, 9]`` tensor of targets; the first 7 entries of a module are arm joint
  *position* targets in radians, the last 2 are wheel *velocity* targets in rad/s.
"""

from __future__ import annotations

import abc
import math
from dataclasses import dataclass, field
from typing import Any, Literal, Sequence

import numpy as np
import torch

from m2oe.morph import Morphology
from m2oe.morph.arm import ARM_JOINTS, JOINT_NAMES

ARM = slice(0, len(ARM_JOINTS))
"""A module's seven arm joints (position drives) within its nine, in every ``[E, M, 9]`` tensor."""
WHEELS = slice(len(ARM_JOINTS), len(JOINT_NAMES))
"""A module's left and right wheel (velocity drives) within its nine."""
TerrainKind = Literal["flat", "wave"]

LUNAR_GRAVITY = 1.62
"""m/s², the paper's own code's gravity (Moonbot is a lunar robot)."""
EARTH_GRAVITY = 9.81
GRAVITY_NAMES = {"moon": LUNAR_GRAVITY, "earth": EARTH_GRAVITY}


def parse_gravity(value: str | float) -> float:
    """``"moon"``, ``"earth"`` or a number of m/s² (the magnitude, pointing along −z) → m/s²."""
    if isinstance(value, str) and value.strip().lower() in GRAVITY_NAMES:
        return GRAVITY_NAMES[value.strip().lower()]
    try:
        g = float(value)
    except (TypeError, ValueError):
        g = math.nan
    if not (math.isfinite(g) and g > 0):
        raise ValueError(f"gravity {value!r} is invalid; expected 'moon', 'earth' or a number of m/s² > 0")
    return g


@dataclass
class TerrainSpec:
    """One terrain layer per morphology, stacked along z.

    ``wave`` is the paper's zero-shot test terrain: ``h(x, y) = amplitude * sin(2πx/λ) * cos(2πy/λ)``.
    """

    kind: TerrainKind = "flat"
    amplitude: float = 0.08
    wavelength: float = 3.0
    env_spacing: float = 6.0
    layer_spacing: float = 10.0
    border: float = 10.0
    """How far (m) each layer extends beyond the outermost env origins."""
    friction: float = 1.0

    def __post_init__(self) -> None:
        if self.kind not in ("flat", "wave"):
            raise ValueError(f"terrain kind {self.kind!r} is unknown; expected 'flat' or 'wave'")
        for name in ("wavelength", "env_spacing", "layer_spacing", "border"):
            if not getattr(self, name) > 0:
                raise ValueError(f"terrain {name} must be > 0, got {getattr(self, name)!r}")
        if self.amplitude < 0:
            raise ValueError(f"terrain amplitude must be >= 0, got {self.amplitude!r}")
        if self.friction < 0:
            raise ValueError(f"terrain friction must be >= 0, got {self.friction!r}")

    @property
    def spawn_clearance(self) -> float:
        """How far above its standing height a robot starts by default (m), so that no wheel
        starts inside the terrain: env origins lie on the surface, but a robot's wheels a metre
        away may stand up to the wave's peak-to-trough ``2·amplitude`` higher.  0 on flat ground."""
        return 2.0 * self.amplitude if self.kind == "wave" else 0.0

    SAMPLES_PER_WAVELENGTH = 16
    """Heightfield samples per wavelength: the sampled wave's peak within 2 % of the analytic one
    (cos(π/16) = 0.98), few enough that a 2048-world layer stays a few MiB."""

    @property
    def heightfield_cell(self) -> float | None:
        """Heightfield sample spacing (m) every backend samples :meth:`height` at; ``None`` when flat."""
        return self.wavelength / self.SAMPLES_PER_WAVELENGTH if self.kind == "wave" else None

    def height(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        """Ground height at ``(x, y)`` (m) above the layer's base: the analytic field every backend
        samples (written once here, so the backends' terrains cannot drift apart)."""
        x, y = np.asarray(x, dtype=np.float64), np.asarray(y, dtype=np.float64)
        if self.kind == "flat":
            return np.zeros(np.broadcast(x, y).shape)
        k = 2.0 * math.pi / self.wavelength
        return self.amplitude * np.sin(k * x) * np.cos(k * y)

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
                and 0 < value[0] <= value[1]
            )
            if not ok:
                raise ValueError(
                    f"PhysicsRandomization.{name} = {value!r} is invalid; expected a (low, high) "
                    "pair of finite numbers with 0 < low <= high"
                )
            setattr(self, name, (float(value[0]), float(value[1])))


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
        if not (ok and math.isfinite(self.gravity) and self.gravity > 0):
            raise ValueError(f"gravity must be a finite number of m/s² > 0 (along −z), got {self.gravity!r}")

    @property
    def control_dt(self) -> float:
        """Seconds between two policy actions."""
        return self.dt * self.decimation


class RobotGroup(abc.ABC):
    """All ``num_worlds`` copies of one morphology in a scene, as batched tensors.

    Tensors are read-only views or batched copies refreshed by :meth:`Scene.step` and
    :meth:`Scene.reset`; callers must not write into them.
    """

    morphology: Morphology
    num_worlds: int
    device: torch.device

    @property
    def num_modules(self) -> int:
        return self.morphology.num_modules

    # --- joints, [E, M, 9] -------------------------------------------------------------------
    @property
    @abc.abstractmethod
    def joint_pos(self) -> torch.Tensor:
        """Joint positions (rad), ``[E, M, 9]``."""

    @property
    @abc.abstractmethod
    def joint_vel(self) -> torch.Tensor:
        """Joint velocities (rad/s), ``[E, M, 9]``; entries 7 and 8 are the wheel spin rates."""

    @property
    @abc.abstractmethod
    def joint_torque(self) -> torch.Tensor:
        """Actuator torque applied at each joint in the last physics substep of the control step
        (N·m), ``[E, M, 9]``: the drive law after effort clipping, as the simulator applied it."""

    # --- module bodies, root frame, [E, M, 3] ------------------------------------------------
    @property
    @abc.abstractmethod
    def module_base_pos_b(self) -> torch.Tensor:
        """Each module's wheel-module body position in the root frame (m), ``[E, M, 3]``."""

    @property
    @abc.abstractmethod
    def ee_pos_b(self) -> torch.Tensor:
        """Each module's limb-end (end-effector) position in the root frame (m), ``[E, M, 3]``."""

    @property
    @abc.abstractmethod
    def body_pose_w(self) -> torch.Tensor:
        """Pose of every body of ``morphology.body_paths``, in that order, ``[E, B, 7]``: position
        relative to the env origin (m), then quaternion ``(x, y, z, w)``.  For recording and
        inspection."""

    # --- root ---------------------------------------------------------------------------------
    @property
    @abc.abstractmethod
    def root_pos_w(self) -> torch.Tensor:
        """Root body position relative to the env origin (m), ``[E, 3]``."""

    @property
    @abc.abstractmethod
    def root_quat_w(self) -> torch.Tensor:
        """Root body orientation, ``(x, y, z, w)``, ``[E, 4]``."""

    @property
    @abc.abstractmethod
    def root_lin_vel_w(self) -> torch.Tensor:
        """Root body linear velocity in the world frame (m/s), ``[E, 3]``."""

    @property
    @abc.abstractmethod
    def root_ang_vel_w(self) -> torch.Tensor:
        """Root body angular velocity in the world frame (rad/s), ``[E, 3]``."""

    @property
    @abc.abstractmethod
    def root_lin_vel_b(self) -> torch.Tensor:
        """Root body linear velocity in the root frame (m/s), ``[E, 3]``."""

    @property
    @abc.abstractmethod
    def root_ang_vel_b(self) -> torch.Tensor:
        """Root body angular velocity in the root frame (rad/s), ``[E, 3]``."""

    @property
    @abc.abstractmethod
    def projected_gravity_b(self) -> torch.Tensor:
        """Unit gravity direction in the root frame, ``[E, 3]`` (``(0, 0, -1)`` when level)."""

    # --- contacts and health ------------------------------------------------------------------
    @property
    @abc.abstractmethod
    def undesired_contact_force(self) -> torch.Tensor:
        """Contact force magnitude (N) on each body of ``morphology.undesired_contact_bodies``,
        ``[E, B_u]``: every body that is not meant to touch the ground."""

    @property
    @abc.abstractmethod
    def nonfinite(self) -> torch.Tensor:
        """``[E]`` bool: the env's state went non-finite during the last step.  Such an env's
        tensors hold zeros, not NaN, until it is reset, so a batch is never poisoned."""

    # --- control ------------------------------------------------------------------------------
    @abc.abstractmethod
    def set_targets(self, targets: torch.Tensor) -> None:
        """Set drive targets, ``[E, M, 9]``: arm position targets (rad), then wheel velocity
        targets (rad/s).  They hold until set again."""

    @abc.abstractmethod
    def reset(
        self,
        env_ids: torch.Tensor,
        root_pos: torch.Tensor | None = None,
        root_quat: torch.Tensor | None = None,
        joint_pos: torch.Tensor | None = None,
        joint_vel: torch.Tensor | None = None,
        root_vel: torch.Tensor | None = None,
    ) -> None:
        """Put the envs ``env_ids`` into the given state, at rest otherwise.

        ``root_pos`` ``[n, 3]`` is relative to the env origin; ``root_quat`` ``[n, 4]`` is
        ``(x, y, z, w)`` (normalized here); ``joint_pos``/``joint_vel`` are ``[n, M, 9]``;
        ``root_vel`` ``[n, 6]`` is the root's linear velocity (world frame, m/s) then its angular
        velocity (rad/s).  Anything left ``None`` takes the morphology's default standing state at
        rest, the root raised by ``TerrainSpec.spawn_clearance``.  Drive targets of these envs are
        set to hold the new joint positions with wheels still.  Other envs are not touched.
        """

    @abc.abstractmethod
    def push(self, env_ids: torch.Tensor, lin_vel_w: torch.Tensor) -> None:
        """Add ``lin_vel_w`` ``[n, 3]`` (m/s, world frame) to the root velocity of ``env_ids``
        (Isaac Lab's ``push_by_setting_velocity``); it takes effect at the next step."""


class Scene(abc.ABC):
    """A built simulation: ``num_worlds`` worlds, each holding one robot of every morphology."""

    spec: SceneSpec
    groups: list[RobotGroup]

    @property
    def num_worlds(self) -> int:
        return self.spec.num_worlds

    @property
    def device(self) -> torch.device:
        return torch.device(self.spec.device)

    @property
    def control_dt(self) -> float:
        return self.spec.control_dt

    def group(self, name: str) -> RobotGroup:
        """The group of the morphology called ``name``."""
        for g in self.groups:
            if g.morphology.name == name:
                return g
        raise KeyError(f"no morphology {name!r} in this scene; it has {[g.morphology.name for g in self.groups]}")

    @abc.abstractmethod
    def step(self) -> None:
        """Advance one control step (``decimation`` physics steps) and refresh every group."""

    def close(self) -> None:
        """Release simulator resources.  The scene is unusable afterwards."""


class Backend(abc.ABC):
    """A simulator that can build scenes.  Registered under the entry-point group ``m2oe.backends``."""

    name: str = "?"

    @abc.abstractmethod
    def build(self, spec: SceneSpec) -> Scene:
        """Build the scene ``spec`` describes."""

    @abc.abstractmethod
    def devices(self) -> list[str]:
        """Devices this backend can run on here, e.g. ``["cpu", "cuda:0"]``."""

    @property
    def version(self) -> str:
        return "unknown"
