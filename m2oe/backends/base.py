"""The seam between learning and simulation.

Everything in ``m2oe.core`` talks to a simulator only through the types in this file.  A backend
builds a :class:`Scene` from a :class:`SceneSpec` (:mod:`m2oe.backends.spec`, re-exported here);
the scene holds ``num_worlds`` worlds, each with one robot of every requested morphology, and
exposes each morphology as a :class:`RobotGroup` of batched torch tensors on the scene's device,
refreshed after every control step.

Conventions (every backend follows them, so a policy moves between simulators unchanged):

* Quaternions are ``(x, y, z, w)`` (Newton's and Warp's order).
* ``*_w`` tensors are in the world frame, ``*_b`` tensors in the root body's frame.  Positions in the
  world frame are relative to the env's origin on its terrain layer (``env_origins``), so every env
  of every layer starts near ``(0, 0, standing height)``.
* Per-module tensors are ``[E, M, ...]`` with modules in the morphology's order; joint tensors
  are ``[E, M, J]``, ``J`` = :attr:`SceneSpec.joints_per_module` (the widest module type of the
  scene), each module's joints in its type's order (``ModuleLayout.joint_paths``) and zeros after
  them (padding).
* Actions: one ``[E, M, J]`` tensor of targets: *position* targets (rad) for ``"limb"`` joints,
  *velocity* targets (rad/s) for ``"wheel"`` joints (``ModuleLayout.joint_kinds``); padding
  entries are ignored.
* Resets belong to the scene: :meth:`Scene.reset` puts the robots a ``[G, W]`` mask selects (group
  ``g`` of ``Scene.groups``, world ``w``) into a given state, for every group at once and without a
  host sync, so the task can reset by mask at every step.  It is the one reset a backend writes;
  :meth:`RobotGroup.reset` (ids of one group, checked on the host) is built on it here.
"""

from __future__ import annotations

import abc
import functools
from dataclasses import dataclass
from typing import ClassVar

import numpy as np
import torch

from m2oe.backends.spec import (
    EARTH_GRAVITY,
    GRAVITY_NAMES,
    LUNAR_GRAVITY,
    PhysicsRandomization,
    SceneSpec,
    TerrainSpec,
    parse_gravity,
    usable_cores,
)
from m2oe.morph import Morphology

__all__ = [
    "EARTH_GRAVITY",
    "GRAVITY_NAMES",
    "LUNAR_GRAVITY",
    "Backend",
    "PhysicsRandomization",
    "ResetState",
    "RobotGroup",
    "Scene",
    "SceneSpec",
    "TerrainSpec",
    "parse_gravity",
    "usable_cores",
]


@dataclass(frozen=True)
class ResetState:
    """What :meth:`Scene.reset` puts robots into, full size for ``G`` groups and ``W`` worlds:
    root position relative to the env origin ``[G, W, 3]`` (m), root quaternion ``[G, W, 4]``
    ``(x, y, z, w)``, joint positions and velocities ``[G, W, M_max, J]`` (rad, rad/s; modules
    beyond a group's own are padding), root velocity ``[G, W, 6]``: linear (world frame, m/s),
    then angular (rad/s)."""

    root_pos: torch.Tensor
    root_quat: torch.Tensor
    joint_pos: torch.Tensor
    joint_vel: torch.Tensor
    root_vel: torch.Tensor


class RobotGroup(abc.ABC):
    """All ``num_worlds`` copies of one morphology in a scene, as batched tensors.

    Tensors are read-only views or batched copies refreshed by :meth:`Scene.step` and
    :meth:`Scene.reset`; callers must not write into them.
    """

    morphology: Morphology
    num_worlds: int
    device: torch.device
    scene: Scene
    """The scene this group belongs to; its resets go through :meth:`Scene.reset`."""
    index: int
    """This group's position in ``scene.groups``: its row of the scene's ``[G, W]`` reset mask."""

    @property
    def num_modules(self) -> int:
        return self.morphology.num_modules

    @property
    def num_joints(self) -> int:
        """``J`` of the joint tensors: the widest module type of the scene."""
        return self.scene.spec.joints_per_module

    def joint_masks(self) -> tuple[np.ndarray, np.ndarray]:
        """``[M, J]`` bool masks of this group's limb joints and of its wheel joints."""
        kinds = np.full((self.num_modules, self.num_joints), "", dtype=object)
        for k, module in enumerate(self.morphology.modules):
            kinds[k, : len(module.joint_kinds)] = module.joint_kinds
        return kinds == "limb", kinds == "wheel"

    # --- joints, [E, M, J] -------------------------------------------------------------------
    @property
    @abc.abstractmethod
    def joint_pos(self) -> torch.Tensor:
        """Joint positions (rad), ``[E, M, J]``."""

    @property
    @abc.abstractmethod
    def joint_vel(self) -> torch.Tensor:
        """Joint velocities (rad/s), ``[E, M, J]``; a wheel joint's is its spin rate."""

    @property
    @abc.abstractmethod
    def joint_torque(self) -> torch.Tensor:
        """Actuator torque applied at each joint in the last physics substep of the control step
        (N·m), ``[E, M, J]``: the drive law after effort clipping, as the simulator applied it."""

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
        """Set drive targets, ``[E, M, J]``: position targets (rad) of limb joints, velocity
        targets (rad/s) of wheel joints; padding is ignored.  They hold until set again."""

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
        ``(x, y, z, w)`` (normalized here); ``joint_pos``/``joint_vel`` are ``[n, M, J]``;
        ``root_vel`` ``[n, 6]`` is the root's linear velocity (world frame, m/s) then its angular
        velocity (rad/s).  Anything left ``None`` takes the morphology's default standing state at
        rest, the root raised by ``TerrainSpec.spawn_clearance``.  Drive targets of these envs are
        set to hold the new joint positions with wheels still.  Other envs are not touched.

        The checked form of :meth:`Scene.reset` for one group, for tests and tools: ids in range,
        shapes, and quaternions of non-zero finite length, which it reads on the host.  The task
        resets every group at once, by mask and without a host sync, through the scene.
        """
        ids = torch.as_tensor(env_ids, dtype=torch.long, device=self.device).reshape(-1)
        if ids.numel() == 0:
            return
        if ids.min() < 0 or ids.max() >= self.num_worlds:
            raise ValueError(f"env_ids must lie in [0, {self.num_worlds}), got {ids.tolist()}")
        default = self.scene.default_state

        def full(name: str, value: torch.Tensor | None) -> torch.Tensor | None:
            """The scene-wide tensor: defaults everywhere but this group's rows ``ids``."""
            if value is None:
                return None
            out = getattr(default, name).clone(memory_format=torch.contiguous_format)
            mine = out[self.index, :, : self.num_modules] if out.dim() == 4 else out[self.index]
            shape = (ids.numel(), *mine.shape[1:])
            value = torch.as_tensor(value, dtype=torch.float32, device=self.device)
            if tuple(value.shape) != shape:
                raise ValueError(
                    f"reset {name} for {self.morphology.name!r} has shape {tuple(value.shape)}; expected {shape}"
                )
            mine[ids] = value  # a view: this writes into out
            return out

        given = dict(
            root_pos=root_pos, root_quat=root_quat, joint_pos=joint_pos, joint_vel=joint_vel, root_vel=root_vel
        )
        values = {name: full(name, value) for name, value in given.items()}
        if root_quat is not None:
            norm = torch.linalg.vector_norm(values["root_quat"][self.index, ids], dim=-1)
            if not bool((torch.isfinite(norm) & (norm > 1e-6)).all()):
                raise ValueError(
                    f"reset root_quat for {self.morphology.name!r} holds a zero or non-finite quaternion; "
                    "expected (x, y, z, w) of non-zero length"
                )
        mask = torch.zeros(len(self.scene.groups), self.num_worlds, dtype=torch.bool, device=self.device)
        mask[self.index, ids] = True
        self.scene.reset(mask, **values)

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

    @property
    def max_modules(self) -> int:
        """The most modules any morphology of the scene has: ``M_max`` of a :class:`ResetState`."""
        return max(g.num_modules for g in self.groups)

    @abc.abstractmethod
    def step(self) -> None:
        """Advance one control step (``decimation`` physics steps) and refresh every group."""

    @abc.abstractmethod
    def reset(
        self,
        mask: torch.Tensor,
        root_pos: torch.Tensor | None = None,
        root_quat: torch.Tensor | None = None,
        joint_pos: torch.Tensor | None = None,
        joint_vel: torch.Tensor | None = None,
        root_vel: torch.Tensor | None = None,
    ) -> None:
        """Put the robots where ``mask`` (bool ``[G, W]``: group ``g`` of :attr:`groups`, world
        ``w``) is set into the given state, at rest otherwise, and refresh their groups.  Every
        other robot is untouched.

        Values are full size, shaped as :class:`ResetState` says; their rows where ``mask`` is
        False and their padding modules are ignored, and ``None`` takes each group's
        :attr:`default_state`.  Drive targets of the reset robots hold the new joint positions with
        wheels still.  Backends start from :meth:`resolve_reset` and must not synchronise with the
        host on an accelerator (``torch.where`` and masked writes; no ``.any()``, ``.nonzero()``,
        ``.item()`` or boolean-mask indexing), because the task resets by mask at every step.  A
        zero quaternion cannot be seen here without a sync: :meth:`RobotGroup.reset` refuses it.
        """

    def resolve_reset(
        self,
        mask: torch.Tensor,
        root_pos: torch.Tensor | None = None,
        root_quat: torch.Tensor | None = None,
        joint_pos: torch.Tensor | None = None,
        joint_vel: torch.Tensor | None = None,
        root_vel: torch.Tensor | None = None,
    ) -> ResetState:
        """What :meth:`reset` writes: shapes checked (host metadata, so no sync), ``None``
        replaced by :attr:`default_state`, quaternions normalized, all on the scene's device."""
        expected = (len(self.groups), self.num_worlds)
        if mask.dtype != torch.bool or tuple(mask.shape) != expected:
            raise ValueError(
                f"reset mask is {mask.dtype} of shape {tuple(mask.shape)}; expected torch.bool of shape "
                f"{expected} (groups, worlds)"
            )
        values = dict(
            root_pos=root_pos, root_quat=root_quat, joint_pos=joint_pos, joint_vel=joint_vel, root_vel=root_vel
        )
        state = {}
        for name, value in values.items():
            default = getattr(self.default_state, name)
            if value is not None and tuple(value.shape) != tuple(default.shape):
                raise ValueError(f"reset {name} has shape {tuple(value.shape)}; expected {tuple(default.shape)}")
            state[name] = default if value is None else value.to(device=self.device, dtype=torch.float32)
        quat = state["root_quat"]
        state["root_quat"] = quat / torch.linalg.vector_norm(quat, dim=-1, keepdim=True).clamp_min(1e-12)
        return ResetState(**state)

    @functools.cached_property
    def default_state(self) -> ResetState:
        """Every robot's default standing state at rest, the root raised by
        ``TerrainSpec.spawn_clearance``: built once on the device, so that a reset copies nothing
        from the host."""
        g, w, m, j = len(self.groups), self.num_worlds, self.max_modules, self.spec.joints_per_module
        pos, quat, joints = np.zeros((g, 3)), np.zeros((g, 4)), np.zeros((g, m, j))
        for k, group in enumerate(self.groups):
            morph = group.morphology
            pos[k] = morph.default_root_pos + [0.0, 0.0, self.spec.terrain.spawn_clearance]
            quat[k] = morph.default_root_quat
            joints[k, : group.num_modules, : morph.joints_per_module] = morph.default_joint_pos

        def per_world(a: np.ndarray) -> torch.Tensor:
            t = torch.as_tensor(a, dtype=torch.float32, device=self.device)
            return t[:, None].expand(g, w, *a.shape[1:])

        zeros = per_world(np.zeros((g, m, j)))
        return ResetState(per_world(pos), per_world(quat), per_world(joints), zeros, per_world(np.zeros((g, 6))))

    def close(self) -> None:
        """Release simulator resources.  The scene is unusable afterwards."""


class Backend(abc.ABC):
    """A simulator that can build scenes.  Registered under the entry-point group ``m2oe.backends``."""

    name: str = "?"
    throughput: ClassVar[dict[str, float]] = {}
    """What the backend declares about its speed, by device type (``"cpu"``, ``"cuda"``): worlds
    per second of the paper's three presets (one world holds Minimal, Dragon and Tricycle) that
    its authors measured.  ``m2oe train`` without ``--backend`` trains with the installed backend
    that declares the most for the run's device type; a type missing here is one the backend does
    not offer itself for (it can still be chosen by name)."""

    @abc.abstractmethod
    def build(self, spec: SceneSpec) -> Scene:
        """Build the scene ``spec`` describes."""

    @abc.abstractmethod
    def devices(self) -> list[str]:
        """Devices this backend can run on here, e.g. ``["cpu", "cuda:0"]``."""

    @property
    def version(self) -> str:
        return "unknown"
