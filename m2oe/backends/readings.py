"""The readings every backend derives the same way from its simulator's state, and the quaternion
helpers they and the task use, in torch.

Quaternions are ``(x, y, z, w)``, the order of the backend contract (:mod:`m2oe.backends.base`),
Newton's and Warp's; MuJoCo's ``(w, x, y, z)`` converts with :func:`wxyz_to_xyzw`.  A backend
that reads its state in numpy passes it through ``torch.from_numpy`` (no copy) and keeps its
float64 until the readings are cast.
"""

from __future__ import annotations

import math

import torch


def wxyz_to_xyzw(quat: torch.Tensor) -> torch.Tensor:
    return quat[..., [1, 2, 3, 0]]


def xyzw_to_wxyz(quat: torch.Tensor) -> torch.Tensor:
    return quat[..., [3, 0, 1, 2]]


def quat_rotate(quat: torch.Tensor, v: torch.Tensor) -> torch.Tensor:
    """``v [..., 3]`` rotated by unit quaternions ``quat [..., 4]``: a body-frame vector in the world frame."""
    u, w = quat[..., :3], quat[..., 3:4]
    t = 2.0 * torch.linalg.cross(u, v, dim=-1)
    return v + w * t + torch.linalg.cross(u, t, dim=-1)


def quat_rotate_inverse(quat: torch.Tensor, v: torch.Tensor) -> torch.Tensor:
    """``v [..., 3]`` rotated by the inverse of unit quaternions ``quat [..., 4]``: a world-frame
    vector in the body frame."""
    return quat_rotate(torch.cat([-quat[..., :3], quat[..., 3:4]], dim=-1), v)


def quat_mul(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    """Hamilton product ``a ⊗ b`` (rotate by ``b``, then by ``a``)."""
    ax, ay, az, aw = a.unbind(-1)
    bx, by, bz, bw = b.unbind(-1)
    return torch.stack(
        [
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw,
            aw * bw - ax * bx - ay * by - az * bz,
        ],
        dim=-1,
    )


def quat_from_yaw(yaw: torch.Tensor) -> torch.Tensor:
    """Quaternions ``[..., 4]`` of rotations by ``yaw`` (rad) about z."""
    half = 0.5 * yaw
    zeros = torch.zeros_like(yaw)
    return torch.stack([zeros, zeros, torch.sin(half), torch.cos(half)], dim=-1)


def yaw_from_quat(quat: torch.Tensor) -> torch.Tensor:
    """Yaw (rotation about world z, rad) of quaternions ``[..., 4]``, ``[...]``."""
    x, y, z, w = quat.unbind(-1)
    return torch.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))


def wrap_to_pi(angle: torch.Tensor) -> torch.Tensor:
    """Angles wrapped to ``[-π, π)``."""
    return torch.remainder(angle + math.pi, 2.0 * math.pi) - math.pi


def root_frame_readings(
    root_quat: torch.Tensor, lin_vel_w: torch.Tensor, ang_vel_w: torch.Tensor
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """The root's linear and angular velocity in its own frame and the unit gravity direction in
    it (``(0, 0, -1)`` when level), each ``[E, 3]``, from its orientation ``[E, 4]`` and its
    world-frame velocities ``[E, 3]``."""
    down = torch.zeros_like(lin_vel_w)
    down[..., 2] = -1.0
    return (
        quat_rotate_inverse(root_quat, lin_vel_w),
        quat_rotate_inverse(root_quat, ang_vel_w),
        quat_rotate_inverse(root_quat, down),
    )


def zero_where(bad: torch.Tensor, value: torch.Tensor) -> torch.Tensor:
    """``value`` ``[E, ...]`` with the rows of the envs ``bad`` ``[E]`` (non-finite) zeroed, so that
    a broken env never poisons a batch."""
    return torch.where(bad.view(-1, *([1] * (value.dim() - 1))), 0.0, value)
