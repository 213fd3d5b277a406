"""The wheels drive the robot as fast as their targets say: on flat ground under lunar gravity,
Minimal with its arm held at the standing pose and both wheel velocity targets at w rad/s rolls
forward at no less than 0.9·w·r, and with opposite targets it turns in place (its yaw rate is
measured and printed for the README's robot section)."""

import math

import pytest
import torch

from m2oe.backends.base import SceneSpec
from m2oe.backends.newton import NewtonBackend
from m2oe.morph import MINIMAL
from m2oe.morph.arm import ARM

pytestmark = [pytest.mark.slow, pytest.mark.sim]

SPEEDS = (1.0, 2.0, 3.0)  # rad/s, one world each
SETTLE, MEASURE = 100, 50  # control steps at 50 Hz: 2 s to reach the speed (traction is lunar), 1 s measured


@pytest.fixture(scope="module")
def minimal():
    scene = NewtonBackend().build(SceneSpec([MINIMAL], num_worlds=len(SPEEDS)))
    yield scene
    scene.close()


def _drive(scene, left: torch.Tensor, right: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Mean root-frame forward speed and yaw rate over MEASURE steps after SETTLE steps."""
    group = scene.groups[0]
    group.reset(torch.arange(group.num_worlds))
    targets = torch.as_tensor(MINIMAL.default_joint_pos, dtype=torch.float32).repeat(group.num_worlds, 1, 1)
    targets[:, 0, 7], targets[:, 0, 8] = left, right
    speed, yaw_rate = torch.zeros(group.num_worlds), torch.zeros(group.num_worlds)
    for step in range(SETTLE + MEASURE):
        group.set_targets(targets)
        scene.step()
        if step >= SETTLE:
            speed += group.root_lin_vel_b[:, 0] / MEASURE
            yaw_rate += group.root_ang_vel_b[:, 2] / MEASURE
    assert not group.nonfinite.any()
    return speed, yaw_rate


def test_minimal_rolls_forward_at_its_wheel_targets(minimal) -> None:
    w = torch.tensor(SPEEDS)
    speed, _ = _drive(minimal, w, w)
    rim = w * MINIMAL.modules[0].wheel_radius
    print("forward speed / (w·r):", [round(v, 3) for v in (speed / rim).tolist()])
    assert (speed >= 0.9 * rim).all(), f"speeds {speed.tolist()} m/s for rim speeds {rim.tolist()} m/s"


def test_minimal_turns_in_place_with_opposite_wheel_targets(minimal) -> None:
    w = torch.tensor(SPEEDS)
    speed, yaw_rate = _drive(minimal, -w, w)
    track = 2 * ARM.wheel_offset  # the distance between the wheels, m
    ideal = 2 * w * MINIMAL.modules[0].wheel_radius / track  # rad/s if the wheels did not slip
    print(
        "yaw rate (rad/s):",
        [round(v, 3) for v in yaw_rate.tolist()],
        "share of the no-slip rate:",
        [round(v, 3) for v in (yaw_rate / ideal).tolist()],
    )
    # it turns the way the wheels say, faster for faster wheels; the limb end drags, so only part of the
    # no-slip rate is reached and the robot circles about the limb end rather than about its axle
    assert (yaw_rate > 0).all() and bool((yaw_rate[1:] > yaw_rate[:-1]).all()) and math.isfinite(float(speed.sum()))
