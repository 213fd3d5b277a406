"""Quaternion and angle helpers in torch, for batches of ``(x, y, z, w)`` quaternions.

The backend contract (:mod:`m2oe.backends.base`) uses Newton's and Warp's ``xyzw`` order; every
function here follows it, so tensors from a scene pass through without reordering.
"""

from __future__ import annotations

import math

import torch


def wrap_to_pi(angle: torch.Tensor) -> torch.Tensor:
    """Angles wrapped to ``[-π, π)``."""
    return torch.remainder(angle + math.pi, 2.0 * math.pi) - math.pi


def yaw_from_quat(quat: torch.Tensor) -> torch.Tensor:
    """Yaw (rotation about world z, rad) of ``[..., 4]`` xyzw quaternions, ``[...]``."""
    x, y, z, w = quat.unbind(-1)
    return torch.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))


def quat_from_yaw(yaw: torch.Tensor) -> torch.Tensor:
    """xyzw quaternions of rotations by ``yaw`` (rad) about z, ``[..., 4]``."""
    half = 0.5 * yaw
    zeros = torch.zeros_like(yaw)
    return torch.stack([zeros, zeros, torch.sin(half), torch.cos(half)], dim=-1)


def quat_mul(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    """Hamilton product ``a ⊗ b`` of xyzw quaternions (rotate by ``b``, then by ``a``)."""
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
