"""The velocity command each env is asked to track, as in Isaac Lab's uniform velocity command.

Each env holds ``(v_x, v_y, ω_z)``.  It is drawn at reset and again whenever the env's resampling
timer runs out.  Heading envs draw a heading target instead of ``ω_z`` and turn towards it with a
proportional yaw command; standing envs are commanded zero.  Morphologies named in
``CommandsConfig.morph_ranges`` draw from their own ranges.  An evaluation fixes the command
(``CommandsConfig.fixed_command``), e.g. the paper's (0.8, 0) m/s with the heading along world X,
or a turn in place at a fixed yaw rate.
"""

from __future__ import annotations

import torch

from m2oe.backends.readings import wrap_to_pi
from m2oe.core.task.config import MORPH_RANGE_FIELDS, CommandsConfig


class VelocityCommand:
    """Commands of ``num_robots`` robots, drawn from ``generator``; ``robot_morphs`` names each
    robot's morphology, for ``cfg.morph_ranges``."""

    def __init__(
        self,
        num_robots: int,
        cfg: CommandsConfig,
        device: torch.device,
        generator: torch.Generator,
        robot_morphs: list[str] | None = None,
    ) -> None:
        self.cfg = cfg
        self.device = device
        self.generator = generator
        names = [""] * num_robots if robot_morphs is None else list(robot_morphs)
        if unknown := sorted(set(cfg.morph_ranges) - set(names)):
            raise ValueError(
                f"CommandsConfig.morph_ranges names {unknown}, which are not morphologies of this "
                f"scene; expected some of {sorted(set(names) - {''})}"
            )
        self.ranges = {name: self._per_robot(name, names) for name in MORPH_RANGE_FIELDS}
        """Each range of ``MORPH_RANGE_FIELDS`` as ``(low, high)`` tensors ``[E]``."""
        self.command = torch.zeros(num_robots, 3, device=device)
        """``[E, 3]``: v_x, v_y (root frame, m/s), ω_z (rad/s)."""
        self.heading_target = torch.zeros(num_robots, device=device)
        self.is_heading = torch.zeros(num_robots, dtype=torch.bool, device=device)
        self.is_standing = torch.zeros(num_robots, dtype=torch.bool, device=device)
        self.time_left = torch.zeros(num_robots, device=device)

    def _per_robot(self, name: str, robot_morphs: list[str]) -> tuple[torch.Tensor, torch.Tensor]:
        """The range ``name`` of each robot: its morphology's own, else the config's."""
        bounds = [self.cfg.morph_ranges.get(m, {}).get(name, getattr(self.cfg, name)) for m in robot_morphs]
        low, high = torch.tensor(bounds, dtype=torch.float32, device=self.device).reshape(-1, 2).unbind(1)
        return low, high

    def _uniform(self, bounds: tuple[float, float] | tuple[torch.Tensor, torch.Tensor]) -> torch.Tensor:
        """One draw per robot, uniform in ``bounds`` (numbers, or tensors ``[E]``)."""
        low, high = bounds
        return low + (high - low) * torch.rand(self.command.shape[0], generator=self.generator, device=self.device)

    def resample(self, mask: torch.Tensor) -> None:
        """Draw new commands (and timers) for the robots ``mask`` ``[E]`` selects.  Every robot
        draws and only the selected keep their draws, so no ids are read back to the host."""
        cfg = self.cfg
        self.time_left = torch.where(mask, self._uniform(cfg.resampling_time_s), self.time_left)
        if cfg.fixed_command is not None:
            fixed = cfg.fixed_command
            is_heading, is_standing = fixed.mode == "heading", False
            v_x, v_y, yaw = (torch.full_like(self.time_left, value) for value in fixed[:3])
            new = (v_x, v_y, self.command[:, 2] if is_heading else yaw)  # heading mode: update() sets ω_z
            heading_target = yaw if is_heading else torch.zeros_like(yaw)
        else:
            new = tuple(self._uniform(self.ranges[name]) for name in MORPH_RANGE_FIELDS)
            heading_target = self._uniform(cfg.heading)
            is_heading = torch.rand(mask.shape, generator=self.generator, device=self.device) < cfg.rel_heading_envs
            is_standing = torch.rand(mask.shape, generator=self.generator, device=self.device) < cfg.rel_standing_envs
        self.command = torch.where(mask[:, None], torch.stack(new, dim=1), self.command)
        self.heading_target = torch.where(mask, heading_target, self.heading_target)
        self.is_heading = torch.where(mask, is_heading, self.is_heading)
        self.is_standing = torch.where(mask, is_standing, self.is_standing)

    def update(self, dt: float, yaw: torch.Tensor) -> None:
        """Advance timers by ``dt``, resampling those due within half a step (so rounding in the
        sum of steps does not delay a resample by one), then set heading envs' ``ω_z`` from their
        current ``yaw`` ``[E]`` (rad) and zero the standing envs."""
        self.time_left = self.time_left - dt
        self.resample(self.time_left < 0.5 * dt)
        error = wrap_to_pi(self.heading_target - yaw)
        low, high = self.ranges["ang_vel_z"]
        turn = torch.clamp(self.cfg.heading_stiffness * error, low, high)
        self.command[:, 2] = torch.where(self.is_heading, turn, self.command[:, 2])
        self.command.masked_fill_(self.is_standing[:, None], 0.0)

    def state_dict(self) -> dict[str, torch.Tensor]:
        return {
            "command": self.command.clone(),
            "heading_target": self.heading_target.clone(),
            "is_heading": self.is_heading.clone(),
            "is_standing": self.is_standing.clone(),
            "time_left": self.time_left.clone(),
        }

    def load_state_dict(self, state: dict[str, torch.Tensor]) -> None:
        for name, value in state.items():
            getattr(self, name).copy_(value)
