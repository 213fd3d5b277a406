"""Table II's reward terms, one small function each, in the style of Isaac Lab's MDP terms.

Every term maps a :class:`~m2oe.core.task.state.TaskState` and its keyword parameters (those Table II
leaves open, with their defaults here) to an unweighted ``[E]`` value; :func:`compute_rewards`
weights the terms of ``TaskConfig.rewards`` (:class:`~m2oe.core.task.terms.RewardTerm`) and
multiplies by the control dt, as Isaac Lab's reward manager does.  Velocities are the root body's,
in the root frame (what the policy observes, Table II's ``v_obs``); padded modules never contribute.

"Leg" joints are the limb joints of every real module (``MorphologyBatch.limb_joint``; the HERO
``arm``'s seven): the wheels must spin to drive, so their velocity, acceleration and power are not
penalized.  A term's ``leg_joints`` (joint slots), if set, narrows them to those slots; runs
recorded before module types had their own joints hold ``[0, …, 6]``, the ``arm``'s limb joints.
"""

from __future__ import annotations

from typing import Annotated, Any, Literal

import torch

from m2oe.core.task.state import TaskState
from m2oe.core.task.terms import RewardTerm
from m2oe.core.validation import check, non_negative, positive


def _joint_slots(owner: str, name: str, value: Any) -> None:
    ok = (
        isinstance(value, tuple)
        and len(value) > 0
        and len(set(value)) == len(value)
        and all(isinstance(j, int) and not isinstance(j, bool) and j >= 0 for j in value)
    )
    check(owner, name, value, ok, "a non-empty list of distinct joint slots >= 0 (or null: every limb joint)")


LegJoints = Annotated[tuple[int, ...], _joint_slots] | None
Sigma = Annotated[float, positive]


def _leg_mask(s: TaskState, leg_joints: tuple[int, ...] | None) -> torch.Tensor:
    """``[E, M, J]`` bool: the leg joints of real modules."""
    legs = s.morph.limb_joint
    if leg_joints is not None:
        slots = torch.zeros(legs.shape[-1], dtype=torch.bool, device=legs.device)
        slots[[j for j in leg_joints if j < legs.shape[-1]]] = True
        legs = legs & slots
    return legs


def _legs(x: torch.Tensor, s: TaskState, leg_joints: tuple[int, ...] | None) -> torch.Tensor:
    """``x`` ``[E, M, J]`` with everything but the leg joints of real modules zeroed."""
    return x * _leg_mask(s, leg_joints).to(x.dtype)


def track_lin_vel_xy(s: TaskState, sigma: Sigma = 0.5) -> torch.Tensor:
    """``exp(-‖v_cmd^xy − v^xy‖² / σ²)``: 1 at the commanded planar velocity, falling with the error;
    σ² = 0.25 as Isaac Lab's."""
    error = (s.command[:, :2] - s.robot.root_lin_vel_b[:, :2]).square().sum(dim=-1)
    return torch.exp(-error / sigma**2)


def track_ang_vel_z(s: TaskState, sigma: Sigma = 0.5) -> torch.Tensor:
    """``exp(-(ω_cmd^z − ω^z)² / σ²)``: 1 at the commanded yaw rate."""
    error = (s.command[:, 2] - s.robot.root_ang_vel_b[:, 2]).square()
    return torch.exp(-error / sigma**2)


def initial_pose(
    s: TaskState,
    scale: Annotated[float, positive] = 0.25,
    leg_joints: LegJoints = None,
    frees_entry_joint: bool = True,
) -> torch.Tensor:
    """``exp(-(mean|q_leg − q_leg^0| / scale)²)``: 1 in the morphology's standing pose (scale 0.25 rad,
    from Table II).

    Table II writes ``mean(q − q^0)``; a signed mean would let offsets of opposite sign cancel, so
    the mean is of absolute offsets (as the original code does).  ``q^0`` is the standing pose, not
    the noised reset pose.  With ``frees_entry_joint`` each module's entry joint — the arm joint
    nearest the robot's root — is left out, as the original code drops the first joint of each
    module's list; that joint can then steer its module freely.
    """
    mask = _leg_mask(s, leg_joints)
    if frees_entry_joint:
        mask = mask & ~s.morph.entry_joint
    offset = (s.robot.joint_pos - s.morph.default_joint_pos).abs() * mask.to(s.robot.joint_pos.dtype)
    count = mask.flatten(1).sum(dim=1).clamp_min(1).to(offset.dtype)
    return torch.exp(-(offset.sum(dim=(1, 2)) / count / scale).square())


def wheel_rolling(s: TaskState, mode: Literal["speed", "table", "velocity"] = "speed") -> torch.Tensor:
    """Wheel rim speed against the commanded speed, over the ``N_wheel`` wheel joints (``2M`` for
    ``arm`` modules), each at its module's wheel radius.

    ``mode="speed"``: ``|mean_i |ω_i| r_i − ‖v_cmd^xy‖|``, a penalty ≥ 0 that is zero when
    the wheels roll as fast as the command asks.  The magnitudes are needed because a wheel's spin
    sign depends on how its module is turned (Tricycle's modules face opposite ways), and the outer
    magnitude because Table II's signed difference, with weight −1, would pay for spinning wheels
    backwards; so it pays as well for driving backwards at the commanded speed.  ``"table"``: Table
    II's ``mean_i ω_i r_i − ‖v_cmd^xy‖`` as printed.  ``"velocity"``: ``‖mean_i ω_i r_i d_i −
    v_cmd^xy‖`` with ``d_i`` the direction in the root frame in which wheel ``i`` rolls the robot
    (:func:`m2oe.morph.rolling.wheel_directions`), so that the wheels' mean rolling velocity, sign
    and direction included, is held to the command; wheels turning the robot in place cancel.
    """
    wheels = s.morph.wheel_joint
    count = wheels.flatten(1).sum(dim=1).clamp_min(1).to(s.robot.joint_vel.dtype)
    rim = s.robot.joint_vel * s.morph.wheel_radius.unsqueeze(-1) * wheels.to(s.robot.joint_vel.dtype)  # m/s
    if mode == "velocity":
        rolling = (rim.unsqueeze(-1) * s.morph.wheel_direction).sum(dim=(1, 2)) / count.unsqueeze(-1)
        return torch.linalg.vector_norm(rolling - s.command[:, :2], dim=-1)
    if mode == "speed":
        rim = rim.abs()
    difference = rim.sum(dim=(1, 2)) / count - torch.linalg.vector_norm(s.command[:, :2], dim=-1)
    return difference.abs() if mode == "speed" else difference


def projected_gravity(s: TaskState) -> torch.Tensor:
    """``‖g_b^xy‖²``: zero when the root is level, growing with tilt."""
    return s.robot.projected_gravity_b[:, :2].square().sum(dim=-1)


def undesired_contact(s: TaskState, threshold: Annotated[float, non_negative] = 1.0) -> torch.Tensor:
    """``Σ_c 1(‖f_c‖ > τ)`` over the bodies that are not meant to touch the ground; τ = 1 N, Isaac Lab's."""
    return (s.robot.undesired_contact_force > threshold).sum(dim=-1).to(s.command.dtype)


def lin_vel_z(s: TaskState) -> torch.Tensor:
    """``(v^z)²``: bouncing."""
    return s.robot.root_lin_vel_b[:, 2].square()


def ang_vel_xy(s: TaskState) -> torch.Tensor:
    """``‖ω^xy‖²``: rolling and pitching."""
    return s.robot.root_ang_vel_b[:, :2].square().sum(dim=-1)


def joint_acc(s: TaskState, leg_joints: LegJoints = None) -> torch.Tensor:
    """``‖q̈_leg‖²``, ``q̈`` as the change of joint velocity over the control step."""
    acc = (s.robot.joint_vel - s.last_joint_vel) / s.dt
    return _legs(acc, s, leg_joints).square().sum(dim=(1, 2))


def joint_vel(s: TaskState, leg_joints: LegJoints = None) -> torch.Tensor:
    """``‖q̇_leg‖²``."""
    return _legs(s.robot.joint_vel, s, leg_joints).square().sum(dim=(1, 2))


def joint_power(s: TaskState, leg_joints: LegJoints = None, absolute: bool = True) -> torch.Tensor:
    """``Σ_j |q̇_j τ_j|`` over leg joints (``absolute``: braking costs energy as driving does; else the signed ``Σ q̇ τ`` as
    printed, which would pay for braking)."""
    power = s.robot.joint_vel * s.robot.joint_torque
    if absolute:
        power = power.abs()
    return _legs(power, s, leg_joints).sum(dim=(1, 2))


def action_rate(s: TaskState, leg_joints: LegJoints = None) -> torch.Tensor:
    """``Σ_j (a_{j,t} − a_{j,t−1})²`` over leg joints, on the raw policy actions."""
    return _legs(s.action - s.last_action, s, leg_joints).square().sum(dim=(1, 2))


TABLE_II: dict[str, float] = {
    "track_lin_vel_xy": 6.0,
    "track_ang_vel_z": 3.0,
    "initial_pose": 5.0,
    "wheel_rolling": -1.0,
    "projected_gravity": -5.0,
    "undesired_contact": -0.5,
    "lin_vel_z": -2.0,
    "ang_vel_xy": -0.1,
    "joint_acc": -2e-5,
    "joint_vel": -0.02,
    "joint_power": -5e-4,
    "action_rate": -0.01,
}
"""Table II's weights, in its order; each term is the function of this module of the same name."""


def table_ii() -> dict[str, RewardTerm]:
    """Table II's twelve terms with their weights and this module's default parameters."""
    return {name: RewardTerm(f"{__name__}:{name}", weight) for name, weight in TABLE_II.items()}


def compute_rewards(s: TaskState, terms: dict[str, RewardTerm]) -> dict[str, torch.Tensor]:
    """Each term with a non-zero weight, as ``weight · term · dt``, ``[E]`` each."""
    return {name: term(s) * (term.weight * s.dt) for name, term in terms.items() if term.weight != 0.0}
