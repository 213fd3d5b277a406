"""A reward term: a function of the task state and its keyword parameters, ``[E]`` out."""

from __future__ import annotations

import torch

from m2oe.core.task.state import TaskState


def upright(s: TaskState, min_cos: float = 0.9) -> torch.Tensor:
    """1 while the root's up axis is within ``acos(min_cos)`` of the world's, else 0."""
    return (-s.robot.projected_gravity_b[:, 2] > min_cos).float()
