"""A scene's morphologies as per-env tensors: which module and joint slots are real, of which
kind, their standing pose and drive limits, for the env's batched functions."""

from __future__ import annotations

import math
from typing import Sequence

import torch

from m2oe.backends.base import RobotGroup
from m2oe.core.task.actions import DriveLimits
from m2oe.core.task.layout import TokenLayout
from m2oe.core.task.state import MorphologyBatch
from m2oe.morph import Morphology
from m2oe.morph.modules import module_type
from m2oe.morph.rolling import wheel_directions

BASE_LINKS = (2, 3)
"""A limb's middle links (``link3``, ``link4``): with the root body, the bodies whose ground contact
ends an episode (the original's base contact; they touch only when the robot has collapsed)."""


def base_contact_bodies(morphology: Morphology) -> tuple[str, ...]:
    """The root body and every limb's middle links."""
    links = tuple(m.link_bodies[i] for m in morphology.modules for i in BASE_LINKS if i < len(m.link_bodies))
    return (morphology.root_body, *links)


def morphology_batch(
    group_rows: Sequence[tuple[RobotGroup, slice]], layout: TokenLayout, device: torch.device
) -> MorphologyBatch:
    """The batch of the groups, each group's envs at its rows; joint slots are ``layout.joints`` wide."""
    E, M, J = group_rows[-1][1].stop, max(g.num_modules for g, _ in group_rows), layout.joints
    types = layout.module_types
    mask = torch.zeros(E, M, dtype=torch.bool, device=device)
    limb, wheel, entry = (torch.zeros(E, M, J, dtype=torch.bool, device=device) for _ in range(3))
    one_hot = torch.zeros(E, M, layout.type_dim, device=device)
    default_q = torch.zeros(E, M, J, device=device)
    height = torch.zeros(E, device=device)
    radius = torch.zeros(E, M, device=device)
    rolling = torch.zeros(E, M, J, 2, device=device)
    contact_bodies = max(len(g.morphology.undesired_contact_bodies) for g, _ in group_rows)
    base = torch.zeros(E, contact_bodies, dtype=torch.bool, device=device)
    for g, rows in group_rows:
        morph, m = g.morphology, g.num_modules
        mask[rows, :m] = True
        q = torch.as_tensor(morph.default_joint_pos, dtype=torch.float32, device=device)
        default_q[rows, :m, : q.shape[1]] = q
        height[rows] = float(morph.default_root_pos[2])
        radius[rows, :m] = torch.tensor([mod.wheel_radius for mod in morph.modules], device=device)
        directions = torch.as_tensor(wheel_directions(morph), dtype=torch.float32, device=device)
        rolling[rows, :m, : directions.shape[1]] = directions
        for k, mod in enumerate(morph.modules):
            for j, kind in enumerate(mod.joint_kinds):
                (limb if kind == "limb" else wheel)[rows, k, j] = True
            if mod.entry_joint is not None:
                entry[rows, k, mod.entry_joint] = True
            if layout.type_dim:
                one_hot[rows, k, types.index(mod.type_name)] = 1.0
        bodies = list(morph.undesired_contact_bodies)
        for body in base_contact_bodies(morph):
            base[rows, bodies.index(body)] = True
    return MorphologyBatch(
        mask=mask,
        limb_joint=limb,
        wheel_joint=wheel,
        module_type=one_hot,
        default_joint_pos=default_q,
        default_root_height=height,
        wheel_radius=radius,
        entry_joint=entry,
        base_contact=base,
        wheel_direction=rolling,
    )


def drive_limits(group_rows: Sequence[tuple[RobotGroup, slice]], batch: MorphologyBatch) -> DriveLimits:
    """Each joint slot's range and velocity limit, from its module type's joints."""
    lower, upper, velocity = (torch.zeros_like(batch.default_joint_pos) for _ in range(3))
    for g, rows in group_rows:
        for k, mod in enumerate(g.morphology.modules):
            for j, joint in enumerate(module_type(mod.type_name).joints):
                limit = math.inf if joint.limit is None else joint.limit
                lower[rows, k, j], upper[rows, k, j] = -limit, limit
                velocity[rows, k, j] = joint.velocity_limit
    return DriveLimits(batch.limb_joint, batch.wheel_joint, lower, upper, velocity)
