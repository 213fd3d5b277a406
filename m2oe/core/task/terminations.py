"""Why an episode ends: the named termination terms of ``TaskConfig.terminations.terms`` (a base
contact, a fall, an undesired contact if enabled; :class:`~m2oe.core.task.terms.TerminationTerm`),
a non-finite simulator state, or the time-out.  Each reason is one function of the state and its
parameters; :func:`compute_terminations` combines them.  A time-out is reported only for envs that
did not also terminate, since the trainer bootstraps the value of a timed-out env and a fallen one
has none to bootstrap.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Annotated, Any

import torch

from m2oe.core.task.state import TaskState
from m2oe.core.task.terms import TerminationTerm
from m2oe.core.validation import check, non_negative, unit_interval


def _tilt(owner: str, name: str, value: Any) -> None:
    check(owner, name, value, 0 < value <= math.pi, "a number in (0, π] rad")


Force = Annotated[float, non_negative]


@dataclass
class Terminations:
    """``[E]`` bool per reason: each configured term's (never set where disabled), then the
    non-finite state and the time-out."""

    reasons: dict[str, torch.Tensor]
    nonfinite: torch.Tensor
    time_out: torch.Tensor

    @property
    def terminated(self) -> torch.Tensor:
        out = self.nonfinite.clone()
        for fired in self.reasons.values():
            out |= fired
        return out

    @property
    def done(self) -> torch.Tensor:
        return self.terminated | self.time_out

    def as_dict(self) -> dict[str, torch.Tensor]:
        return {**self.reasons, "nonfinite": self.nonfinite, "time_out": self.time_out}


def fallen(
    s: TaskState, max_tilt: Annotated[float, _tilt] = 1.0, min_height_fraction: Annotated[float, unit_interval] = 0.5
) -> torch.Tensor:
    """The root tilted beyond ``max_tilt`` (the angle between its z axis and the world's z axis is
    ``acos(-g_b^z)``), or its height (relative to the env origin) fell below ``min_height_fraction``
    of the standing height (not in the original; a fallen robot usually ends by base contact first)."""
    tilted = s.robot.projected_gravity_b[:, 2] > -math.cos(max_tilt)
    low = s.robot.root_pos_w[:, 2] < min_height_fraction * s.morph.default_root_height
    return tilted | low


def base_contact(s: TaskState, force: Force = 1.0) -> torch.Tensor:
    """A base body (the root, or a limb's middle links ``link3``, ``link4``) pushes on the ground
    with more than ``force`` N (the original's ``illegal_contact``, 1 N): the robot collapsed."""
    return ((s.robot.undesired_contact_force > force) & s.morph.base_contact).any(dim=-1)


def undesired_contact(s: TaskState, force: Force = 1.0) -> torch.Tensor:
    """A body not meant to touch the ground pushes with more than ``force`` N (off by default:
    Table II penalizes it instead)."""
    return (s.robot.undesired_contact_force > force).any(dim=-1)


def default_terminations() -> dict[str, TerminationTerm]:
    """The original's terminations: base contact and a fall end an episode, an undesired contact
    does not (switch it on with ``task.terminations.terms.undesired_contact.enabled=true``)."""
    return {
        "base_contact": TerminationTerm(f"{__name__}:base_contact"),
        "fall": TerminationTerm(f"{__name__}:fallen"),
        "undesired_contact": TerminationTerm(f"{__name__}:undesired_contact", enabled=False),
    }


def compute_terminations(
    s: TaskState, terms: dict[str, TerminationTerm], episode_length: torch.Tensor, max_episode_length: int
) -> Terminations:
    """All reasons for the envs at this step; ``episode_length`` ``[E]`` counts control steps.  A
    non-finite state ends its env for that reason alone."""
    nonfinite = s.robot.nonfinite
    never = torch.zeros_like(nonfinite)
    reasons = {name: term(s) & ~nonfinite if term.enabled else never for name, term in terms.items()}
    terminations = Terminations(reasons, nonfinite, never)
    terminations.time_out = (episode_length >= max_episode_length) & ~terminations.terminated
    return terminations
