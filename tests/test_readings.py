"""The readings both backends derive alike (m2oe/backends/readings.py): quaternion helpers,
root-frame velocities, projected gravity and the zeroing of non-finite envs."""

from __future__ import annotations

import math

import pytest
import torch

from m2oe.backends.readings import (
    quat_from_yaw,
    quat_mul,
    quat_rotate,
    quat_rotate_inverse,
    root_frame_readings,
    wrap_to_pi,
    wxyz_to_xyzw,
    xyzw_to_wxyz,
    yaw_from_quat,
    zero_where,
)


def about_x(angle: float) -> torch.Tensor:
    """The xyzw quaternion of a rotation by ``angle`` about x."""
    return torch.tensor([[math.sin(angle / 2), 0.0, 0.0, math.cos(angle / 2)]], dtype=torch.float64)


def test_quaternion_helpers_compose_yaws() -> None:
    a, b = torch.tensor([0.3, -2.0, 3.0]), torch.tensor([0.5, 1.0, 1.0])
    q = quat_mul(quat_from_yaw(a), quat_from_yaw(b))
    torch.testing.assert_close(yaw_from_quat(q), wrap_to_pi(a + b))
    assert wrap_to_pi(torch.tensor(3 * math.pi / 2)).item() == pytest.approx(-math.pi / 2)


def test_rotations_turn_vectors_and_their_inverse_turns_them_back() -> None:
    q = quat_from_yaw(torch.tensor([math.pi / 2], dtype=torch.float64))
    x = torch.tensor([[1.0, 0.0, 0.0]], dtype=torch.float64)
    torch.testing.assert_close(quat_rotate(q, x), torch.tensor([[0.0, 1.0, 0.0]], dtype=torch.float64))
    v = torch.tensor([[0.3, -1.2, 2.0]], dtype=torch.float64)
    q = quat_mul(q, about_x(0.7))
    torch.testing.assert_close(quat_rotate_inverse(q, quat_rotate(q, v)), v)
    torch.testing.assert_close(wxyz_to_xyzw(xyzw_to_wxyz(q)), q)
    assert xyzw_to_wxyz(q)[0, 0] == q[0, 3]


def test_root_frame_readings_follow_the_roots_heading_and_tilt() -> None:
    yawed = quat_from_yaw(torch.tensor([math.pi / 2], dtype=torch.float64))  # facing world +y
    along_y = torch.tensor([[0.0, 0.8, 0.0]], dtype=torch.float64)
    spin = torch.tensor([[0.0, 0.0, 0.5]], dtype=torch.float64)
    lin_b, ang_b, gravity_b = root_frame_readings(yawed, along_y, spin)
    torch.testing.assert_close(lin_b, torch.tensor([[0.8, 0.0, 0.0]], dtype=torch.float64))  # straight ahead
    torch.testing.assert_close(ang_b, spin)  # a yaw rate reads the same in a yawed frame
    torch.testing.assert_close(gravity_b, torch.tensor([[0.0, 0.0, -1.0]], dtype=torch.float64))  # level

    rolled = about_x(math.pi / 2)  # on its side, the root's y axis up: world down is its -y
    _, _, gravity_b = root_frame_readings(rolled, along_y, spin)
    torch.testing.assert_close(gravity_b, torch.tensor([[0.0, -1.0, 0.0]], dtype=torch.float64))


def test_zero_where_zeroes_only_the_bad_envs_rows() -> None:
    value = torch.arange(12.0).reshape(3, 2, 2)
    out = zero_where(torch.tensor([False, True, False]), value)
    assert out[1].eq(0).all() and torch.equal(out[[0, 2]], value[[0, 2]])
    assert torch.equal(value, torch.arange(12.0).reshape(3, 2, 2))  # a new tensor; the reading is kept
