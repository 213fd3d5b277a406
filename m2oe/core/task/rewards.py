"""Table II's reward terms, one small function each, in the style of Isaac Lab's MDP terms.

Every term maps a :class:`~m2oe.core.task.state.TaskState` (and the :class:`RewardsConfig` that
holds the parameters Table II leaves open) to an unweighted ``[E]`` value; :func:`compute_rewards`
weights them by :class:`~m2oe.core.task.config.RewardWeights` and multiplies by the control dt,
as Isaac Lab's reward manager does.  Velocities are the root body's, in the root frame (what the
policy observes, Table II's ``v_obs``); padded modules never contribute.

"Leg" joints (``cfg.leg_joints``) are the seven arm joints of every real module by default.
"""

from __future__ import annotations

import dataclasses
from typing import Callable

import torch

from m2oe.backends.base import WHEELS
from m2oe.core.task.config import RewardsConfig, RewardWeights
from m2oe.core.task.state import TaskState

RewardTerm = Callable[[TaskState, RewardsConfig], torch.Tensor]


def _legs(x: torch.Tensor, s: TaskState, cfg: RewardsConfig) -> torch.Tensor:
    """``x`` ``[E, M, 9]`` restricted to the leg joints of real modules, ``[E, M, L]`` (padding zero)."""
    return x[..., list(cfg.leg_joints)] * s.morph.mask.unsqueeze(-1).to(x.dtype)


def track_lin_vel_xy(s: TaskState, cfg: RewardsConfig) -> torch.Tensor:
    """``exp(-‖v_cmd^xy − v^xy‖² / σ²)``: 1 at the commanded planar velocity, falling with the error."""
    error = (s.command[:, :2] - s.robot.root_lin_vel_b[:, :2]).square().sum(dim=-1)
    return torch.exp(-error / cfg.lin_vel_sigma**2)


def track_ang_vel_z(s: TaskState, cfg: RewardsConfig) -> torch.Tensor:
    """``exp(-(ω_cmd^z − ω^z)² / σ²)``: 1 at the commanded yaw rate."""
    error = (s.command[:, 2] - s.robot.root_ang_vel_b[:, 2]).square()
    return torch.exp(-error / cfg.ang_vel_sigma**2)


def initial_pose(s: TaskState, cfg: RewardsConfig) -> torch.Tensor:
    """``exp(-(mean|q_leg − q_leg^0| / 0.25)²)``: 1 in the morphology's standing pose.

    Table II writes ``mean(q − q^0)``; a signed mean would let offsets of opposite sign cancel, so
    the mean is of absolute offsets (as the original code does).  ``q^0`` is the standing pose, not
    the noised reset pose.  With ``pose_frees_entry_joint`` each module's entry joint is left out.
    """
    mask = s.morph.mask.unsqueeze(-1).expand_as(s.robot.joint_pos).clone()
    mask[..., [j for j in range(mask.shape[-1]) if j not in cfg.leg_joints]] = False
    if cfg.pose_frees_entry_joint:
        mask &= ~s.morph.entry_joint
    offset = (s.robot.joint_pos - s.morph.default_joint_pos).abs() * mask.to(s.robot.joint_pos.dtype)
    count = mask.flatten(1).sum(dim=1).clamp_min(1).to(offset.dtype)
    return torch.exp(-(offset.sum(dim=(1, 2)) / count / cfg.pose_scale).square())


def wheel_rolling(s: TaskState, cfg: RewardsConfig) -> torch.Tensor:
    """Wheel rim speed against the commanded speed, over the ``N_wheel = 2M`` wheels.

    ``rolling_mode="speed"``: ``|mean_i |ω_i| r_i − ‖v_cmd^xy‖|``, a penalty ≥ 0 that is zero when
    the wheels roll as fast as the command asks.  The magnitudes are needed because a wheel's spin
    sign depends on how its module is turned (Tricycle's modules face opposite ways), and the outer
    magnitude because Table II's signed difference, with weight −1, would pay for spinning wheels
    backwards.  ``"table"``: Table II's ``mean_i ω_i r_i − ‖v_cmd^xy‖`` as printed.
    """
    rim = s.robot.joint_vel[..., WHEELS] * s.morph.wheel_radius.unsqueeze(-1)  # [E, M, 2] m/s
    if cfg.rolling_mode == "speed":
        rim = rim.abs()
    mean_rim = rim.sum(dim=(1, 2)) / (2 * s.morph.num_modules).clamp_min(1).to(rim.dtype)
    difference = mean_rim - torch.linalg.vector_norm(s.command[:, :2], dim=-1)
    return difference.abs() if cfg.rolling_mode == "speed" else difference


def projected_gravity(s: TaskState, cfg: RewardsConfig) -> torch.Tensor:
    """``‖g_b^xy‖²``: zero when the root is level, growing with tilt."""
    return s.robot.projected_gravity_b[:, :2].square().sum(dim=-1)


def undesired_contact(s: TaskState, cfg: RewardsConfig) -> torch.Tensor:
    """``Σ_c 1(‖f_c‖ > τ)`` over the bodies that are not meant to touch the ground."""
    return (s.robot.undesired_contact_force > cfg.contact_threshold).sum(dim=-1).to(s.command.dtype)


def lin_vel_z(s: TaskState, cfg: RewardsConfig) -> torch.Tensor:
    """``(v^z)²``: bouncing."""
    return s.robot.root_lin_vel_b[:, 2].square()


def ang_vel_xy(s: TaskState, cfg: RewardsConfig) -> torch.Tensor:
    """``‖ω^xy‖²``: rolling and pitching."""
    return s.robot.root_ang_vel_b[:, :2].square().sum(dim=-1)


def joint_acc(s: TaskState, cfg: RewardsConfig) -> torch.Tensor:
    """``‖q̈_leg‖²``, ``q̈`` as the change of joint velocity over the control step."""
    acc = (s.robot.joint_vel - s.last_joint_vel) / s.dt
    return _legs(acc, s, cfg).square().sum(dim=(1, 2))


def joint_vel(s: TaskState, cfg: RewardsConfig) -> torch.Tensor:
    """``‖q̇_leg‖²``."""
    return _legs(s.robot.joint_vel, s, cfg).square().sum(dim=(1, 2))


def joint_power(s: TaskState, cfg: RewardsConfig) -> torch.Tensor:
    """``Σ_j |q̇_j τ_j|`` over leg joints (``joint_power_abs``; else the signed ``Σ q̇ τ`` as
    printed, which would pay for braking)."""
    power = s.robot.joint_vel * s.robot.joint_torque
    if cfg.joint_power_abs:
        power = power.abs()
    return _legs(power, s, cfg).sum(dim=(1, 2))


def action_rate(s: TaskState, cfg: RewardsConfig) -> torch.Tensor:
    """``Σ_j (a_{j,t} − a_{j,t−1})²`` over leg joints, on the raw policy actions."""
    return _legs(s.action - s.last_action, s, cfg).square().sum(dim=(1, 2))


REWARD_TERMS: dict[str, RewardTerm] = {
    "track_lin_vel_xy": track_lin_vel_xy,
    "track_ang_vel_z": track_ang_vel_z,
    "initial_pose": initial_pose,
    "wheel_rolling": wheel_rolling,
    "projected_gravity": projected_gravity,
    "undesired_contact": undesired_contact,
    "lin_vel_z": lin_vel_z,
    "ang_vel_xy": ang_vel_xy,
    "joint_acc": joint_acc,
    "joint_vel": joint_vel,
    "joint_power": joint_power,
    "action_rate": action_rate,
}
"""Table II, in its order; the keys are the fields of :class:`RewardWeights`."""

if list(REWARD_TERMS) != [f.name for f in dataclasses.fields(RewardWeights)]:
    raise RuntimeError(f"REWARD_TERMS {list(REWARD_TERMS)} and the fields of RewardWeights differ")


def compute_rewards(s: TaskState, cfg: RewardsConfig) -> dict[str, torch.Tensor]:
    """Each term with a non-zero weight, as ``weight · term · dt``, ``[E]`` each."""
    weights = dataclasses.asdict(cfg.weights)
    return {name: term(s, cfg) * (weights[name] * s.dt) for name, term in REWARD_TERMS.items() if weights[name] != 0.0}
