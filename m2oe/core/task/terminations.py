"""Why an episode ends: a base contact, a fall, an undesired contact (if configured), a non-finite
simulator state, or the time-out.  Each reason is one function of the state; :func:`compute_terminations` combines
them.  A time-out is reported only for envs that did not also terminate, since the trainer
bootstraps the value of a timed-out env and a fallen one has none to bootstrap.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch

from m2oe.core.task.config import TerminationsConfig
from m2oe.core.task.state import TaskState


@dataclass
class Terminations:
    """``[E]`` bool per reason."""

    base_contact: torch.Tensor
    fall: torch.Tensor
    undesired_contact: torch.Tensor
    nonfinite: torch.Tensor
    time_out: torch.Tensor

    @property
    def terminated(self) -> torch.Tensor:
        return self.base_contact | self.fall | self.undesired_contact | self.nonfinite

    @property
    def done(self) -> torch.Tensor:
        return self.terminated | self.time_out

    def as_dict(self) -> dict[str, torch.Tensor]:
        return {
            "base_contact": self.base_contact,
            "fall": self.fall,
            "undesired_contact": self.undesired_contact,
            "nonfinite": self.nonfinite,
            "time_out": self.time_out,
        }


def fallen(s: TaskState, cfg: TerminationsConfig) -> torch.Tensor:
    """The root tilted beyond ``max_tilt`` (the angle between its z axis and the world's z axis is
    ``acos(-g_b^z)``), or its height fell below ``min_height_fraction`` of the standing height."""
    tilted = s.robot.projected_gravity_b[:, 2] > -math.cos(cfg.max_tilt)
    low = s.robot.root_pos_w[:, 2] < cfg.min_height_fraction * s.morph.default_root_height
    return tilted | low


def base_contact(s: TaskState, cfg: TerminationsConfig) -> torch.Tensor:
    """A base body (the root, or a limb's middle links) pushes on the ground with more than
    ``base_contact_force`` N (only when ``terminate_on_base_contact``): the robot collapsed."""
    if not cfg.terminate_on_base_contact:
        return torch.zeros_like(s.robot.nonfinite)
    return ((s.robot.undesired_contact_force > cfg.base_contact_force) & s.morph.base_contact).any(dim=-1)


def undesired_contact(s: TaskState, cfg: TerminationsConfig) -> torch.Tensor:
    """A body not meant to touch the ground pushes with more than ``undesired_contact_force`` N
    (only when ``terminate_on_undesired_contact``)."""
    if not cfg.terminate_on_undesired_contact:
        return torch.zeros_like(s.robot.nonfinite)
    return (s.robot.undesired_contact_force > cfg.undesired_contact_force).any(dim=-1)


def compute_terminations(
    s: TaskState, cfg: TerminationsConfig, episode_length: torch.Tensor, max_episode_length: int
) -> Terminations:
    """All reasons for the envs at this step; ``episode_length`` ``[E]`` counts control steps."""
    nonfinite = s.robot.nonfinite
    base = base_contact(s, cfg) & ~nonfinite
    fall = fallen(s, cfg) & ~nonfinite
    contact = undesired_contact(s, cfg) & ~nonfinite
    terminated = base | fall | contact | nonfinite
    time_out = (episode_length >= max_episode_length) & ~terminated
    return Terminations(base_contact=base, fall=fall, undesired_contact=contact, nonfinite=nonfinite, time_out=time_out)
