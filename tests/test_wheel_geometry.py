"""Which way each wheel rolls its robot (``m2oe.morph.rolling``): driven by hand, each wheel at
the command's component along its rolling direction, robots whose modules face every way move
as commanded."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from m2oe.backends import LUNAR_GRAVITY, SceneSpec, load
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


@pytest.mark.sim
def test_rolling_each_wheel_along_the_command_moves_the_robot_as_commanded() -> None:
    morphologies = [compose_tree(REVERSED), TRICYCLE, compose_tree(MIXED)]
    scene = load("mujoco").build(SceneSpec(morphologies, num_worlds=len(COMMANDS), gravity=LUNAR_GRAVITY))
    targets = {}
    for g in scene.groups:
        morph, J = g.morphology, g.num_joints
        directions = torch.zeros(morph.num_modules, J, 2)
        directions[:, : morph.joints_per_module] = torch.as_tensor(wheel_directions(morph), dtype=torch.float32)
        radius = torch.tensor([m.wheel_radius for m in morph.modules]).clamp_min(1e-6).view(1, -1, 1)
        spin = (directions * COMMANDS[:, None, None, :]).sum(dim=-1) / radius  # rad/s, [E, M, J]
        pose = torch.zeros(morph.num_modules, J)
        pose[:, : morph.joints_per_module] = torch.as_tensor(morph.default_joint_pos, dtype=torch.float32)
        wheel = directions.any(dim=-1)
        targets[g] = torch.where(wheel, spin, pose)
    steps = round(2.0 / scene.control_dt)
    velocity = {g: torch.zeros(len(COMMANDS), 2) for g in scene.groups}
    for k in range(steps):
        for g in scene.groups:
            g.set_targets(targets[g])
        scene.step()
        for g in scene.groups:
            if k >= steps // 2:  # the last second, once up to speed
                velocity[g] += g.root_lin_vel_b[:, :2] / (steps - steps // 2)
    scene.close()
    for g, v in velocity.items():
        torch.testing.assert_close(v, COMMANDS, atol=0.05, rtol=0, msg=lambda m: f"{g.morphology.name}: {m}")
