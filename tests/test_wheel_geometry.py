"""Which way each wheel rolls its robot (``m2oe.morph.rolling``): driven by hand, each wheel at
the command's component along its rolling direction, robots whose modules face every way move
as commanded."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from m2oe.backends import LUNAR_GRAVITY, SceneSpec, load
from m2oe.cli import main
from m2oe.core.eval.inference import load_trained_policy
from m2oe.core.task.config import TaskConfig
from m2oe.core.task.env import MultiMorphEnv
from m2oe.morph import TRICYCLE
from m2oe.morph.rolling import wheel_directions
from m2oe.morph.tree import compose_tree

REVERSED = "hub(arm>arm>arm,arm@180)"  # every wheel module faces the root's -x
MIXED = "hub(arm>arm@180,arm>wheel>arm@180,arm@180)"  # turned modules, followers and a bare wheel module
COMMANDS = torch.tensor([[0.4, 0.0], [-0.4, 0.0]])


def test_each_wheel_rolls_along_its_modules_facing() -> None:
    tricycle = wheel_directions(TRICYCLE)
    assert tricycle.shape == (3, 9, 2) and not tricycle[:, :7].any()  # limb joints roll nothing
    np.testing.assert_allclose(tricycle[:, 7:], [[[-1, 0]] * 2, [[1, 0]] * 2, [[1, 0]] * 2], atol=1e-6)
    np.testing.assert_allclose(wheel_directions(compose_tree(REVERSED))[:, 7:, 0], -1.0, atol=1e-6)
    cart = wheel_directions(compose_tree("wheel[limb]>wheel"))  # a wheel module's two wheels, the limb's none
    np.testing.assert_allclose(cart[0, :2], [[1, 0], [1, 0]], atol=1e-6)
    assert not cart[1].any()


def hand_drive(morphologies: list, commands: torch.Tensor, seconds: float = 2.0) -> dict[str, tuple]:
    """Each morphology's mean root-frame ``(v_x, v_y)`` over the last half of ``seconds`` and its
    largest tilt (rad), one world per command, its wheels spun at the command's component along
    each one's rolling direction and its limbs held in the standing pose (MuJoCo plugin)."""
    scene = load("mujoco").build(SceneSpec(morphologies, num_worlds=len(commands), gravity=LUNAR_GRAVITY))
    targets = {}
    for g in scene.groups:
        morph, J = g.morphology, g.num_joints
        directions = torch.zeros(morph.num_modules, J, 2)
        directions[:, : morph.joints_per_module] = torch.as_tensor(wheel_directions(morph), dtype=torch.float32)
        radius = torch.tensor([m.wheel_radius for m in morph.modules]).clamp_min(1e-6).view(1, -1, 1)
        spin = (directions * commands[:, None, None, :]).sum(dim=-1) / radius  # rad/s, [E, M, J]
        pose = torch.zeros(morph.num_modules, J)
        pose[:, : morph.joints_per_module] = torch.as_tensor(morph.default_joint_pos, dtype=torch.float32)
        _, wheel = g.joint_masks()
        targets[g] = torch.where(torch.as_tensor(wheel), spin, pose)
    steps = round(seconds / scene.control_dt)
    velocity = {g: torch.zeros(len(commands), 2) for g in scene.groups}
    tilt = {g: torch.zeros(len(commands)) for g in scene.groups}
    for k in range(steps):
        for g in scene.groups:
            g.set_targets(targets[g])
        scene.step()
        for g in scene.groups:
            if k >= steps // 2:  # the second half, once up to speed
                velocity[g] += g.root_lin_vel_b[:, :2] / (steps - steps // 2)
            tilt[g] = torch.maximum(tilt[g], torch.acos((-g.projected_gravity_b[:, 2]).clamp(-1.0, 1.0)))
    driven = {g.morphology.name: (velocity[g], tilt[g]) for g in scene.groups}
    scene.close()
    return driven


@pytest.mark.sim
def test_rolling_each_wheel_along_the_command_moves_the_robot_as_commanded() -> None:
    morphologies = [compose_tree(REVERSED), TRICYCLE, compose_tree(MIXED)]
    driven = hand_drive(morphologies, COMMANDS)
    assert list(driven) == [m.name for m in morphologies]
    for name, (velocity, tilt) in driven.items():
        torch.testing.assert_close(velocity, COMMANDS, atol=0.05, rtol=0, msg=lambda m: f"{name}: {m}")
        assert (tilt < 0.1).all(), name


@pytest.mark.sim
def test_the_turned_single_module_tips_over_when_its_wheels_drive_it_in_its_standing_pose() -> None:
    """``arm@90`` of the zero-shot suite stands (its standing check) but cannot be driven by its
    wheels alone: its limb end, turned to the side, trips it at any speed, so a policy must move the
    limb to drive it (docs/results.md)."""
    ((_, tilt),) = hand_drive([compose_tree("arm@90")], COMMANDS[:1] / 2).values()
    assert tilt.item() > 1.0


@pytest.mark.sim
def test_a_policy_trained_with_the_rolling_direction_reads_it_back_in_evaluation(tmp_path) -> None:
    """A module turned by 180 degrees at a hub port sits where the unturned one does, its limb end
    too, and rolls the robot the other way: the rolling direction in its token tells them apart.
    The checkpoint records it, evaluation rebuilds those tokens, and an env given that layout
    under a task without it is refused."""
    morphs = ["hub(arm,arm,arm)", "hub(arm@180,arm,arm)", "wheel[limb]>wheel"]
    run = tmp_path / "run"
    train = ["train", "--morphs", *morphs, "--envs", "2", "--iterations", "1", "--backend", "mujoco"]
    options = ["--device", "cpu", "--threads", "1", "--out", str(run)]
    settings = ["--set", "task.observations.rolling_direction=true", "runner.num_steps_per_env=4"]
    assert main(train + options + settings) == 0
    trained = load_trained_policy(run / "model_000001.pt")
    assert trained.layout.rolling_direction and trained.dims["module_obs_dim"] == 3 * 9 + 6 + 3 + 2
    assert main(["eval", str(run), "--backend", "mujoco", "--envs", "1", "--steps", "5", "--out", str(tmp_path)]) == 0

    scene = load("mujoco").build(SceneSpec([compose_tree(m) for m in morphs], num_worlds=1))
    scene.step()
    unturned, turned, _ = scene.groups
    torch.testing.assert_close(turned.module_base_pos_b[0, 0], unturned.module_base_pos_b[0, 0], atol=1e-3, rtol=0)
    torch.testing.assert_close(turned.ee_pos_b[0, 0], unturned.ee_pos_b[0, 0], atol=1e-3, rtol=0)
    with pytest.raises(ValueError, match="rolling_direction is False, but the token layout given has"):
        MultiMorphEnv(scene, TaskConfig(), trained.layout)
    env = MultiMorphEnv(scene, trained.task, trained.layout)
    tokens = env.reset().tokens[..., -2:]
    expected = [[[-1, 0], [1, 0], [1, 0]], [[1, 0], [1, 0], [1, 0]], [[1, 0], [0, 0], [1, 0]]]  # the cart's limb: none
    torch.testing.assert_close(tokens, torch.tensor(expected, dtype=torch.float32), atol=1e-6, rtol=0)
    env.close()
