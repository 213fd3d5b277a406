"""Policy actions → drive targets, kept inside the drives' limits.

The original code maps an arm (limb) action to the position target ``q0 + 0.1·a`` and a wheel
action to the velocity target ``10·a`` and leaves the limits to PhysX, which caps joint velocities.  MuJoCo
(Newton's training solver and the plugin) does not enforce velocity limits, so here the targets
themselves obey them: a limb target stays inside its joint range and moves at most
``velocity_limit · dt`` per control step, a wheel target stays within ``±velocity_limit``.  A
non-finite action entry is taken as zero first, so no backend ever sees NaN or inf.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch

from m2oe.core.task.config import ActionsConfig

__all__ = ["DriveLimits", "drive_targets", "sanitize"]


@dataclass
class DriveLimits:
    """Per env, module and joint slot, the kind of its drive and its limits (padding: neither
    kind, zero limits)."""

    limb: torch.Tensor  # [E, M, J] bool: a position-driven limb joint
    wheel: torch.Tensor  # [E, M, J] bool: a velocity-driven wheel joint
    lower: torch.Tensor  # [E, M, J] rad (limb joints)
    upper: torch.Tensor  # [E, M, J] rad (limb joints)
    velocity: torch.Tensor  # [E, M, J] rad/s


def sanitize(actions: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Actions with non-finite entries replaced by zero, and ``[E]`` counts of such entries."""
    finite = torch.isfinite(actions)
    return torch.where(finite, actions, torch.zeros_like(actions)), (~finite).flatten(1).sum(dim=1)


def drive_targets(
    action: torch.Tensor,
    default_joint_pos: torch.Tensor,
    previous_target: torch.Tensor,
    limits: DriveLimits,
    cfg: ActionsConfig,
    dt: float,
) -> tuple[torch.Tensor, torch.Tensor]:
    """``[E, M, J]`` targets for the finite, module-ordered ``action``: limb position targets
    (rad) around the standing pose, wheel velocity targets (rad/s), zero on padding; and ``[E]``
    counts of the targets the limits changed.  With ``cfg.limit_targets`` the limb targets move
    from ``previous_target`` at most at the joints' velocity limits and stay in their ranges, and
    the wheel targets are clipped to the wheels' velocity limits."""
    zero = torch.zeros_like(action)
    limb_asked = default_joint_pos + cfg.arm_scale * action
    asked = torch.where(limits.limb, limb_asked, torch.where(limits.wheel, cfg.wheel_scale * action, zero))
    if not cfg.limit_targets:
        return asked, torch.zeros(asked.shape[0], dtype=torch.long, device=asked.device)
    step = limits.velocity * dt
    limb = torch.minimum(torch.maximum(asked, previous_target - step), previous_target + step)
    limb = torch.minimum(torch.maximum(limb, limits.lower), limits.upper)
    wheels = torch.minimum(torch.maximum(asked, -limits.velocity), limits.velocity)
    targets = torch.where(limits.limb, limb, torch.where(limits.wheel, wheels, zero))
    return targets, (targets != asked).flatten(1).sum(dim=1)
