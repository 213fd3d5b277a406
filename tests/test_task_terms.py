"""The task's terms as pure functions on synthetic states: each reward responds to what it
describes, observations have Table I's layout, terminations, commands, config validation."""

from __future__ import annotations

import dataclasses
import math

import pytest
import torch

from m2oe.core.task import observations as obs
from m2oe.core.task import rewards as rw
from m2oe.core.task.actions import DriveLimits, drive_targets, sanitize
from m2oe.core.task.commands import VelocityCommand
from m2oe.core.task.config import (
    ActionsConfig,
    CommandsConfig,
    FixedCommand,
    ObservationNoiseConfig,
    TaskConfig,
    TerminationsConfig,
)
from m2oe.core.task.layout import TokenLayout
from m2oe.core.task.state import MorphologyBatch, RobotState, TaskState
from m2oe.core.task.terminations import compute_terminations, default_terminations, fallen, undesired_contact
from m2oe.core.task.terms import RewardTerm, TerminationTerm

VEL = "m2oe.core.task.rewards:joint_vel"
BASE = "m2oe.core.task.terminations:base_contact"
ARM_LAYOUT = TokenLayout(("arm",), 9)


def make_state(E: int = 4, modules: tuple[int, ...] = (1, 2, 3, 3), **robot: torch.Tensor) -> TaskState:
    """A level robot of ``arm`` modules (7 limb joints, 2 wheels) at rest in its standing pose,
    modules padded to 3; ``robot`` overrides fields."""
    M = 3
    mask = torch.arange(M).expand(E, M) < torch.tensor(modules[:E]).unsqueeze(1)
    default_q = torch.linspace(-0.5, 0.5, 9).expand(E, M, 9) * mask.unsqueeze(-1)
    fields = dict(
        joint_pos=default_q.clone(),
        joint_vel=torch.zeros(E, M, 9),
        joint_torque=torch.zeros(E, M, 9),
        module_base_pos_b=torch.zeros(E, M, 3),
        ee_pos_b=torch.zeros(E, M, 3),
        root_pos_w=torch.tensor([0.0, 0.0, 0.5]).expand(E, 3).clone(),
        root_quat_w=torch.tensor([0.0, 0, 0, 1]).expand(E, 4),
        root_lin_vel_b=torch.zeros(E, 3),
        root_ang_vel_b=torch.zeros(E, 3),
        projected_gravity_b=torch.tensor([0.0, 0.0, -1.0]).expand(E, 3).clone(),
        undesired_contact_force=torch.zeros(E, 5),
        nonfinite=torch.zeros(E, dtype=torch.bool),
    )
    fields.update(robot)
    entry = torch.zeros(E, M, 9, dtype=torch.bool)
    entry[..., 0] = True  # every module hangs off the root through arm_joint1
    base = torch.zeros(E, fields["undesired_contact_force"].shape[1], dtype=torch.bool)
    base[:, 0] = True  # the first undesired-contact body is the base
    slots = torch.arange(9)
    wheels = torch.zeros(E, M, 9, 2)  # every module's wheels roll it along +x
    wheels[..., 7:, 0] = 1.0
    morph = MorphologyBatch(
        mask=mask,
        limb_joint=mask.unsqueeze(-1) & (slots < 7),
        wheel_joint=mask.unsqueeze(-1) & (slots >= 7),
        module_type=torch.zeros(E, M, 0),
        default_joint_pos=default_q,
        default_root_height=torch.full((E,), 0.5),
        wheel_radius=0.25 * mask.float(),
        entry_joint=entry,
        base_contact=base,
        wheel_direction=wheels * mask[..., None, None],
    )
    zeros = torch.zeros(E, M, 9)
    return TaskState(RobotState(**fields), morph, torch.zeros(E, 3), zeros.clone(), zeros.clone(), zeros.clone(), 0.02)


def strictly_decreasing(x: torch.Tensor) -> bool:
    return bool((x[1:] < x[:-1]).all())


def strictly_increasing(x: torch.Tensor) -> bool:
    return bool((x[1:] > x[:-1]).all())


# --- tracking -------------------------------------------------------------------------------------
def test_lin_vel_tracking_is_one_at_the_command_and_falls_monotonically_with_error() -> None:
    errors = torch.tensor([0.0, 0.1, 0.3, 0.6, 1.0, 2.0])
    s = make_state(E=6, modules=(1,) * 6)
    s.command[:, 0], s.command[:, 1] = 0.8, -0.2
    s.robot.root_lin_vel_b[:, 0] = 0.8 + errors  # along x
    s.robot.root_lin_vel_b[:, 1] = -0.2
    r = rw.track_lin_vel_xy(s)
    assert r[0] == pytest.approx(1.0)
    assert strictly_decreasing(r)
    torch.testing.assert_close(r, torch.exp(-(errors**2) / 0.5**2))
    s.robot.root_lin_vel_b[:, 0], s.robot.root_lin_vel_b[:, 1] = 0.8, -0.2 - errors  # same errors along y
    torch.testing.assert_close(rw.track_lin_vel_xy(s), r)
    s.robot.root_lin_vel_b[:, 2] = 5.0  # vertical velocity is not tracked
    torch.testing.assert_close(rw.track_lin_vel_xy(s), r)


def test_yaw_tracking_is_one_at_the_command_and_falls_monotonically_with_error() -> None:
    s = make_state(E=5, modules=(2,) * 5)
    s.command[:, 2] = -0.5
    s.robot.root_ang_vel_b[:, 2] = -0.5 - torch.tensor([0.0, 0.2, 0.5, 1.0, 3.0])
    r = rw.track_ang_vel_z(s)
    assert r[0] == pytest.approx(1.0) and strictly_decreasing(r)
    s.robot.root_ang_vel_b[:, :2] = 3.0  # roll and pitch rates are not its business
    torch.testing.assert_close(rw.track_ang_vel_z(s), r)


# --- pose and wheels ------------------------------------------------------------------------------
def test_initial_pose_is_one_at_the_standing_pose_and_ignores_wheels_and_padding() -> None:
    s = make_state(E=4, modules=(1, 1, 1, 1))
    offsets = torch.tensor([0.0, 0.05, 0.1, 0.3])
    signs = torch.tensor([1.0, -1, 1, -1, 1, -1, 1])  # offsets of both signs must not cancel
    s.robot.joint_pos[:, 0, :7] += offsets.unsqueeze(-1) * signs
    r = rw.initial_pose(s)
    assert r[0] == pytest.approx(1.0) and strictly_decreasing(r)
    torch.testing.assert_close(r, torch.exp(-((offsets / 0.25) ** 2)))
    s.robot.joint_pos[:, 0, 7:] += 100.0  # wheels turn freely
    s.robot.joint_pos[:, 1:] = 7.0  # padding holds garbage
    torch.testing.assert_close(rw.initial_pose(s), r)


def test_initial_pose_leaves_each_modules_entry_joint_free_unless_configured() -> None:
    s = make_state(E=2, modules=(2, 2))
    s.morph.entry_joint[1, 1] = False
    s.morph.entry_joint[1, 1, 6] = True  # a module docked by its limb end enters through arm_joint7
    s.robot.joint_pos[:, :, 0] += 0.5
    s.robot.joint_pos[1, 1, 6] += 0.5
    s.robot.joint_pos[1, 1, 0] -= 0.5
    torch.testing.assert_close(rw.initial_pose(s), torch.ones(2))
    strict = rw.initial_pose(s, frees_entry_joint=False)
    torch.testing.assert_close(strict, torch.full((2,), math.exp(-(((1.0 / 14) / 0.25) ** 2))))


def test_wheel_rolling_is_zero_when_rim_speed_matches_the_commanded_speed() -> None:
    s = make_state(E=4, modules=(3,) * 4)
    s.command[:, 0], s.command[:, 1] = 0.6, 0.8  # speed 1.0 m/s
    omega = torch.tensor([4.0, -4.0, 6.0, 0.0])  # rad/s, r = 0.25 → rim 1.0, 1.0 (backwards), 1.5, 0
    s.robot.joint_vel[..., 7:] = omega.view(-1, 1, 1)
    r = rw.wheel_rolling(s)
    torch.testing.assert_close(r, torch.tensor([0.0, 0.0, 0.5, 1.0]))
    table = rw.wheel_rolling(s, mode="table")
    torch.testing.assert_close(table, torch.tensor([0.0, -2.0, 0.5, -1.0]))


def test_wheel_rolling_averages_over_real_wheels_only() -> None:
    s = make_state(E=2, modules=(1, 2))
    s.robot.joint_vel[0, 0, 7:] = 4.0
    s.robot.joint_vel[1, 0, 7:] = 4.0  # second env: module 1's wheels still → mean rim 0.5
    torch.testing.assert_close(rw.wheel_rolling(s), torch.tensor([1.0, 0.5]))


def test_velocity_wheel_rolling_pays_only_for_rolling_the_commanded_way() -> None:
    s = make_state(E=4, modules=(1, 1, 2, 1))
    s.command[:, 0] = 0.5
    s.robot.joint_vel[..., 7:] = torch.tensor([2.0, -2.0, 2.0, 0.0]).view(-1, 1, 1)  # rim ±0.5 m/s
    s.morph.wheel_direction[2, 1, 7:] = torch.tensor([-1.0, 0.0])  # env 2's second module faces backwards
    s.robot.joint_vel[3, 0, 7:] = torch.tensor([-2.0, 2.0])  # env 3 turns in place
    torch.testing.assert_close(rw.wheel_rolling(s, mode="velocity"), torch.tensor([0.0, 1.0, 0.5, 0.5]))
    torch.testing.assert_close(rw.wheel_rolling(s)[:3], torch.zeros(3))  # "speed" cannot tell the three apart
    s.command[:, :2] = torch.tensor([0.0, 0.5])  # sideways: no wheel here rolls that way
    torch.testing.assert_close(rw.wheel_rolling(s, mode="velocity")[0], torch.tensor(0.5**0.5))


# --- body motion ----------------------------------------------------------------------------------
def test_projected_gravity_penalty_grows_with_tilt_and_is_zero_level() -> None:
    tilt = torch.tensor([0.0, 0.1, 0.3, 0.7, 1.2])
    g = torch.stack([torch.sin(tilt), torch.zeros(5), -torch.cos(tilt)], dim=-1)
    r = rw.projected_gravity(make_state(E=5, modules=(1,) * 5, projected_gravity_b=g))
    assert r[0] == 0.0 and strictly_increasing(r)


def test_undesired_contact_counts_bodies_above_the_threshold() -> None:
    force = torch.tensor([[0.0, 0, 0, 0, 0], [0.5, 0, 0, 0, 0], [2.0, 0, 0, 30, 0], [5.0, 5, 5, 5, 5]])
    r = rw.undesired_contact(make_state(undesired_contact_force=force))
    torch.testing.assert_close(r, torch.tensor([0.0, 0.0, 2.0, 5.0]))


def test_lin_vel_z_and_ang_vel_xy_see_only_their_components() -> None:
    s = make_state(E=2, modules=(1, 1))
    s.robot.root_lin_vel_b[:] = torch.tensor([[3.0, 3.0, 0.0], [0.0, 0.0, 0.5]])
    s.robot.root_ang_vel_b[:] = torch.tensor([[0.0, 0.0, 3.0], [0.3, 0.4, 0.0]])
    torch.testing.assert_close(rw.lin_vel_z(s), torch.tensor([0.0, 0.25]))
    torch.testing.assert_close(rw.ang_vel_xy(s), torch.tensor([0.0, 0.25]))


# --- joints and actions ---------------------------------------------------------------------------
def test_joint_velocity_and_acceleration_penalize_leg_joints_only() -> None:
    s = make_state(E=3, modules=(2, 2, 2))
    s.robot.joint_vel[0, :, 7:] = 20.0  # spinning wheels: free
    s.last_joint_vel[0, :, 7:] = 0.0
    s.robot.joint_vel[1, 1, 3] = 2.0  # a steady leg joint: velocity, no acceleration
    s.last_joint_vel[1, 1, 3] = 2.0
    s.robot.joint_vel[2, 0, 0] = 1.0  # a leg joint speeding up by 1 rad/s in one step
    torch.testing.assert_close(rw.joint_vel(s), torch.tensor([0.0, 4.0, 1.0]))
    torch.testing.assert_close(rw.joint_acc(s), torch.tensor([0.0, 0.0, (1.0 / 0.02) ** 2]))


def test_joint_power_is_the_absolute_mechanical_power_of_leg_joints() -> None:
    s = make_state(E=4, modules=(1,) * 4)
    s.robot.joint_vel[:, 0, 1] = torch.tensor([0.0, 2.0, 2.0, 0.0])
    s.robot.joint_torque[:, 0, 1] = torch.tensor([50.0, 3.0, -3.0, 0.0])  # driving and braking
    s.robot.joint_vel[3, 0, 7], s.robot.joint_torque[3, 0, 7] = 10.0, 100.0  # wheel power is free
    torch.testing.assert_close(rw.joint_power(s), torch.tensor([0.0, 6.0, 6.0, 0.0]))
    torch.testing.assert_close(rw.joint_power(s, absolute=False), torch.tensor([0.0, 6.0, -6.0, 0.0]))


def test_action_rate_responds_only_to_action_change() -> None:
    s = make_state(E=3, modules=(3,) * 3)
    s.action[0] = s.last_action[0] = 0.9  # large but constant
    s.action[1, 2, 4], s.last_action[1, 2, 4] = 0.5, 0.2
    s.action[2, 0, 8] = 1.0  # a wheel action changes: not a leg joint
    s.robot.joint_vel[:] = 3.0  # motion is not action change
    torch.testing.assert_close(rw.action_rate(s), torch.tensor([0.0, 0.09, 0.0]))


# --- the weighted sum -----------------------------------------------------------------------------
def test_default_weights_are_table_ii() -> None:
    table_ii = (6.0, 3.0, 5.0, -1.0, -5.0, -0.5, -2.0, -0.1, -2e-5, -0.02, -5e-4, -0.01)
    terms = TaskConfig().rewards
    assert tuple(t.weight for t in terms.values()) == table_ii
    assert [t.func for t in terms.values()] == [f"m2oe.core.task.rewards:{name}" for name in terms]


def test_compute_rewards_weights_each_term_by_its_weight_and_the_control_dt() -> None:
    s = make_state()
    s.robot.projected_gravity_b[:, 0] = 0.3
    terms = rw.table_ii()
    terms["joint_acc"] = dataclasses.replace(terms["joint_acc"], weight=0.0)
    out = rw.compute_rewards(s, terms)
    assert "joint_acc" not in out and len(out) == len(rw.TABLE_II) - 1
    torch.testing.assert_close(out["projected_gravity"], torch.full((4,), -5.0 * 0.09 * 0.02))
    torch.testing.assert_close(out["track_lin_vel_xy"], torch.full((4,), 6.0 * 0.02))


# --- observations ---------------------------------------------------------------------------------
def test_observation_layout_is_table_i_and_padding_is_zero() -> None:
    s = make_state(E=2, modules=(1, 3))
    s.robot.joint_vel[:] = torch.arange(9.0)
    s.robot.ee_pos_b[:] = torch.tensor([1.0, 2.0, 3.0])
    s.action[:] = 0.5
    s.command[:] = torch.tensor([0.8, 0.0, 0.1])
    tokens, general = obs.module_observation(s, ARM_LAYOUT), obs.general_observation(s)
    assert tokens.shape == (2, 3, 33) and general.shape == (2, 12)
    names = ["joint_pos", "joint_vel", "module_base_pos", "ee_pos", "last_action", "module_type"]
    assert [t.name for t in obs.module_terms(ARM_LAYOUT)] == names
    general_names = ["base_lin_vel", "base_ang_vel", "velocity_command", "projected_gravity"]
    assert [t.name for t in obs.GENERAL_TERMS] == general_names
    torch.testing.assert_close(tokens[1, 2, 9:18], torch.arange(9.0))
    torch.testing.assert_close(tokens[1, 2, 21:24], torch.tensor([1.0, 2.0, 3.0]))
    torch.testing.assert_close(tokens[1, 2, 24:], torch.full((9,), 0.5))
    assert tokens[1, :, :9].abs().max() == 0  # standing pose: zero joint offsets
    assert (tokens[0, 1:] == 0).all()  # padding
    torch.testing.assert_close(general[0, 6:9], torch.tensor([0.8, 0.0, 0.1]))
    torch.testing.assert_close(general[0, 9:], torch.tensor([0.0, 0.0, -1.0]))


def test_the_rolling_direction_ends_each_token_when_the_layout_has_it() -> None:
    """A turned module's wheels roll the robot the other way; a module without wheels and the
    padding read zero."""
    s = make_state(E=1, modules=(3,))
    s.morph.wheel_direction[0, 1] *= -1.0  # turned by 180 degrees
    s.morph.wheel_direction[0, 2, 7:] = torch.tensor([0.6, 0.8])  # both wheels: one unit direction
    s.morph.wheel_direction[0, 2, 8] *= 3.0
    layout = dataclasses.replace(ARM_LAYOUT, rolling_direction=True)
    assert layout.module_obs_dim == 35 and obs.module_terms(layout)[-1].name == "rolling_direction"
    tokens = obs.module_observation(s, layout)
    torch.testing.assert_close(tokens[0, :, 33:], torch.tensor([[1.0, 0.0], [-1.0, 0.0], [0.6, 0.8]]))
    torch.testing.assert_close(tokens[..., :33], obs.module_observation(s, ARM_LAYOUT))
    s.morph.wheel_direction[0, 0] = 0.0  # no wheels
    s.morph.mask[0, 2] = False
    torch.testing.assert_close(obs.module_observation(s, layout)[0, [0, 2], 33:], torch.zeros(2, 2))


def test_wheel_angles_are_wrapped_in_the_joint_position_observation() -> None:
    s = make_state(E=1, modules=(1,))
    s.robot.joint_pos[0, 0, 7] = s.morph.default_joint_pos[0, 0, 7] + 4 * math.pi + 0.3
    assert obs.joint_pos(s)[0, 0, 7].item() == pytest.approx(0.3, abs=1e-5)


def test_noise_touches_sensor_terms_but_not_command_or_last_action() -> None:
    s = make_state()
    s.command[:] = 0.7
    s.action[:] = 0.2 * s.morph.mask.unsqueeze(-1)
    g = torch.Generator().manual_seed(0)
    noise = ObservationNoiseConfig()
    noisy_t, noisy_g = obs.module_observation(s, ARM_LAYOUT, noise, g), obs.general_observation(s, noise, g)
    clean_t, clean_g = obs.module_observation(s, ARM_LAYOUT), obs.general_observation(s)
    assert not torch.equal(noisy_t[..., :24], clean_t[..., :24])
    torch.testing.assert_close(noisy_t[..., 24:], clean_t[..., 24:])
    torch.testing.assert_close(noisy_g[:, 6:9], clean_g[:, 6:9])
    assert (noisy_t[..., 9:18] - clean_t[..., 9:18]).abs().max() <= 1.5
    assert (noisy_t[~s.morph.mask] == 0).all()


def test_privileged_critic_observation_is_exact_general_plus_height() -> None:
    s = make_state()
    s.robot.root_pos_w[:, 2] = torch.tensor([0.5, 0.4, 0.6, 0.5])
    critic = obs.critic_observation(s)
    assert critic.shape == (4, obs.CRITIC_OBS_DIM)
    torch.testing.assert_close(critic[:, :12], obs.general_observation(s))
    torch.testing.assert_close(critic[:, 12], torch.tensor([0.0, -0.1, 0.1, 0.0]))


# --- terminations ---------------------------------------------------------------------------------
def test_falls_by_tilt_or_height_and_time_outs_exclude_terminated_envs() -> None:
    tilt = torch.tensor([0.0, 0.9, 1.1, 0.0, 0.0, 0.0])
    g = torch.stack([torch.zeros(6), torch.sin(tilt), -torch.cos(tilt)], dim=-1)
    s = make_state(E=6, modules=(1,) * 6, projected_gravity_b=g)
    s.robot.root_pos_w[3, 2] = 0.2  # below half the standing height 0.5
    s.robot.nonfinite[4] = True
    length = torch.tensor([1000, 5, 1000, 5, 1000, 1000])
    t = compute_terminations(s, default_terminations(), length, 1000)
    assert t.reasons["fall"].tolist() == [False, False, True, True, False, False]
    assert t.nonfinite.tolist() == [False, False, False, False, True, False]
    assert t.time_out.tolist() == [True, False, False, False, False, True]
    assert t.done.tolist() == [True, False, True, True, True, True]
    assert not t.reasons["undesired_contact"].any()
    assert list(t.as_dict()) == ["base_contact", "fall", "undesired_contact", "nonfinite", "time_out"]


def test_base_contact_terminates_only_on_base_bodies_above_the_threshold() -> None:
    force = torch.zeros(4, 5)
    force[0, 0], force[1, 0], force[2, 3] = 0.5, 2.0, 50.0  # below the threshold, base, a limb link
    s = make_state(undesired_contact_force=force)
    length = torch.zeros(4, dtype=torch.long)
    t = compute_terminations(s, default_terminations(), length, 10)
    assert t.reasons["base_contact"].tolist() == [False, True, False, False] and t.done.tolist() == [
        False,
        True,
        False,
        False,
    ]
    off = TaskConfig(terminations={"terms": {"base_contact": {"func": BASE, "enabled": False}}}).terminations
    assert not compute_terminations(s, off.terms, length, 10).terminated.any()


def test_undesired_contact_terminates_only_when_configured() -> None:
    force = torch.zeros(4, 5)
    force[2, 1] = 10.0
    s = make_state(undesired_contact_force=force)
    length = torch.zeros(4, dtype=torch.long)
    assert not compute_terminations(s, default_terminations(), length, 10).terminated.any()
    on = {"contact": TerminationTerm(undesired_contact, params={"force": 5.0})}
    assert compute_terminations(s, on, length, 10).reasons["contact"].tolist() == [False, False, True, False]


# --- commands -------------------------------------------------------------------------------------
def test_commands_stay_in_their_ranges_with_a_share_of_standing_envs() -> None:
    cfg = CommandsConfig(lin_vel_x=(-1.0, 1.0), lin_vel_y=(-0.3, 0.3), rel_heading_envs=0.0, rel_standing_envs=0.25)
    c = VelocityCommand(4000, cfg, torch.device("cpu"), torch.Generator().manual_seed(1))
    c.resample(torch.ones(4000, dtype=torch.bool))
    c.update(0.02, torch.zeros(4000))
    standing = (c.command == 0).all(dim=1)
    assert 0.2 < standing.float().mean() < 0.3
    moving = c.command[~standing]
    assert moving[:, 0].min() >= -1 and moving[:, 0].max() <= 1 and moving[:, 0].std() > 0.5
    assert moving[:, 1].abs().max() <= 0.3 and moving[:, 2].abs().max() <= math.pi / 3


def test_heading_mode_turns_towards_the_heading_within_the_yaw_range() -> None:
    cfg = CommandsConfig(fixed_command=(0.8, 0.0, 0.0), heading_stiffness=0.5, ang_vel_z=(-1.0, 1.0))
    c = VelocityCommand(4, cfg, torch.device("cpu"), torch.Generator().manual_seed(0))
    c.resample(torch.ones(4, dtype=torch.bool))
    yaw = torch.tensor([0.0, 0.4, -1.0, 3.0])
    c.update(0.02, yaw)
    torch.testing.assert_close(c.command[:, 0], torch.full((4,), 0.8))
    torch.testing.assert_close(c.command[:, 2], torch.tensor([0.0, -0.2, 0.5, -1.0]))


def test_a_morphology_with_its_own_ranges_draws_from_them_in_both_command_modes() -> None:
    """``morph_ranges``: Tricycle, asked never to turn, gets ω_z* = 0 in yaw-rate and heading envs
    alike (the heading's turn is clipped to its range) and its own v_x; Minimal keeps the config's."""
    cfg = CommandsConfig(
        rel_heading_envs=0.5,
        rel_standing_envs=0.0,
        morph_ranges={"tricycle": {"ang_vel_z": [0, 0], "lin_vel_x": (0.5, 0.6)}},
    )
    robots = ["minimal"] * 2000 + ["tricycle"] * 2000
    c = VelocityCommand(4000, cfg, torch.device("cpu"), torch.Generator().manual_seed(0), robots)
    c.resample(torch.ones(4000, dtype=torch.bool))
    c.update(0.02, torch.full((4000,), 2.0))  # heading envs face away from most targets
    minimal, tricycle = c.command[:2000], c.command[2000:]
    assert c.is_heading[2000:].any() and torch.equal(tricycle[:, 2], torch.zeros(2000))
    assert tricycle[:, 0].min() >= 0.5 and tricycle[:, 0].max() <= 0.6
    assert minimal[:, 2].abs().max() <= math.pi / 3 and minimal[:, 2].std() > 0.3
    assert minimal[:, 0].min() < -1.0 and minimal[:, 0].max() > 1.0


def test_morph_ranges_are_checked_by_field_and_by_morphology() -> None:
    with pytest.raises(ValueError, match=r"morph_ranges\['tricycle'\] key = 'heading' is invalid; expected one of"):
        CommandsConfig(morph_ranges={"tricycle": {"heading": (0, 0)}})
    with pytest.raises(ValueError, match=r"morph_ranges\['tricycle'\]\['ang_vel_z'\] = \(1, 0\) is invalid"):
        CommandsConfig(morph_ranges={"tricycle": {"ang_vel_z": (1, 0)}})
    cfg = CommandsConfig(morph_ranges={"tricycel": {"ang_vel_z": (0, 0)}})
    with pytest.raises(
        ValueError,
        match=r"names \['tricycel'\], which are not morphologies of this scene; expected some of \['minimal', 'tricycle'\]",
    ):
        VelocityCommand(2, cfg, torch.device("cpu"), torch.Generator(), ["minimal", "tricycle"])


def test_commands_are_resampled_when_their_timer_runs_out() -> None:
    cfg = CommandsConfig(resampling_time_s=(1.0, 1.0), rel_heading_envs=0.0, rel_standing_envs=0.0)
    c = VelocityCommand(3, cfg, torch.device("cpu"), torch.Generator().manual_seed(0))
    c.resample(torch.ones(3, dtype=torch.bool))
    first = c.command.clone()
    for _ in range(49):
        c.update(0.02, torch.zeros(3))
    assert torch.equal(c.command, first)
    c.update(0.02, torch.zeros(3))
    assert not torch.equal(c.command, first)


def test_a_fixed_command_fixes_every_env() -> None:
    cfg = CommandsConfig(fixed_command=FixedCommand(0.8))
    assert (
        cfg.fixed_command == (0.8, 0.0, 0.0, "heading")
        and CommandsConfig(fixed_command=[0.8, 0, 0]).fixed_command == cfg.fixed_command
    )
    c = VelocityCommand(5, cfg, torch.device("cpu"), torch.Generator().manual_seed(0))
    c.resample(torch.ones(5, dtype=torch.bool))
    c.update(0.02, torch.zeros(5))
    torch.testing.assert_close(c.command, torch.tensor([[0.8, 0.0, 0.0]]).expand(5, 3))


# --- config and math ------------------------------------------------------------------------------
@pytest.mark.parametrize(
    "build, fragment",
    [
        (lambda: CommandsConfig(lin_vel_x=(1.0, -1.0)), "CommandsConfig.lin_vel_x"),
        (lambda: CommandsConfig(rel_standing_envs=1.5), "rel_standing_envs"),
        (lambda: TaskConfig(rewards={"v": {"func": VEL, "params": {"leg_joints": (0, 0)}}}), r"v: .*leg_joints"),
        (lambda: RewardTerm(rw.wheel_rolling, params={"mode": "signed"}), r"params.mode = 'signed'.*'speed'"),
        (lambda: RewardTerm(VEL, weight=float("nan")), "weight = nan"),
        (lambda: RewardTerm(VEL, params={"legs": (0,)}), r"no parameter\(s\) \['legs'\].*\['leg_joints'\]"),
        (lambda: RewardTerm("m2oe.core.task.rewards:nothing"), "cannot be imported"),
        (lambda: RewardTerm(lambda s: s.command[:, 0]), "importable"),
        (lambda: TaskConfig(rewards={"lin_vel_zz": {"weight": 1.0}}), r"lin_vel_zz names no func"),
        (lambda: TerminationTerm(fallen, params={"max_tilt": 4.0}), r"params.max_tilt = 4.0 .*\(0, π\]"),
        (lambda: TerminationsConfig(terms={"fall": {"func": BASE, "enabled": 1}}), r"fall: .*enabled = 1"),
        (lambda: TaskConfig(rewards={"lin_vel_sigma": -1.0}), "lin_vel_sigma"),
    ],
)
def test_bad_config_values_are_named(build, fragment: str) -> None:
    with pytest.raises(ValueError, match=fragment):
        build()


def test_task_config_round_trips_through_a_dict() -> None:
    cfg = TaskConfig(commands=CommandsConfig(fixed_command=(0.8, 0.0, 0.0)), seed=3)
    as_json = dataclasses.asdict(cfg)
    assert TaskConfig(**as_json) == cfg


# --- actions ----------------------------------------------------------------------------------------
def test_drive_targets_scale_actions_and_stay_within_the_drive_limits() -> None:
    E, M = 2, 1
    limb = (torch.arange(9) < 7).expand(E, M, 9)
    limits = DriveLimits(
        limb=limb,
        wheel=~limb,
        lower=torch.full((E, M, 9), -0.5),
        upper=torch.full((E, M, 9), 0.5),
        velocity=torch.where(limb, 1.0, 5.0),
    )
    default = torch.zeros(E, M, 9)
    default[1, :, :7] = 0.45
    action = torch.tensor([0.1, -0.1, 0.5, 1.0, 20.0, -20.0, 0.0, 0.3, -2.0]).expand(E, M, 9)
    free, untouched = drive_targets(action, default, default, limits, ActionsConfig(limit_targets=False), 0.02)
    assert untouched.tolist() == [0, 0]
    torch.testing.assert_close(free[0, 0], torch.tensor([0.01, -0.01, 0.05, 0.1, 2.0, -2.0, 0.0, 3.0, -20.0]))
    held, limited = drive_targets(action, default, default, limits, ActionsConfig(), 0.02)
    assert limited[0] == 5  # four arm targets moved too fast, one wheel target too fast
    # the arm target moves at most 1 rad/s · 0.02 s from the last one and stays in its range; wheels clip at 5 rad/s
    torch.testing.assert_close(held[0, 0], torch.tensor([0.01, -0.01, 0.02, 0.02, 0.02, -0.02, 0.0, 3.0, -5.0]))
    assert held[1, 0, :7].max() <= 0.5 and held[1, 0, 4] == pytest.approx(0.47)


def test_sanitize_replaces_and_counts_non_finite_actions() -> None:
    actions = torch.tensor([[1.0, float("nan")], [float("inf"), -float("inf")], [1e38, 0.0]])
    clean, count = sanitize(actions)
    assert torch.isfinite(clean).all() and count.tolist() == [1, 2, 0]
    assert clean[2, 0] == 1e38  # finite, and the drive limits bound what it becomes
