"""Empirical observation normalization: running per-feature mean and variance.

Module tokens are normalized per feature over *real* modules only (padding would drag every
statistic towards zero and make them depend on the morphology mix); padded tokens come out as
zeros.  The statistics are buffers, so they travel in checkpoints with the policy.  Under
torch.distributed every rank merges its own batches during a rollout, and at its end the ranks
merge the sum of every rank's batch statistics into the statistics they started it with, so that
they leave every rollout with the same statistics, after one collective instead of one a step
(:meth:`m2oe.core.learn.runner.Runner.collect`).
"""

from __future__ import annotations

import dataclasses
from typing import Any

import torch
from torch import nn


class RunningMeanStd(nn.Module):
    """Mean and variance of every feature over all rows ever seen, merged batch by batch."""

    def __init__(self, dim: int, eps: float = 1e-8) -> None:
        super().__init__()
        self.eps = eps
        # float64: the count reaches 1e9 in a long run; float32 would stop moving the mean.
        self.register_buffer("mean", torch.zeros(dim, dtype=torch.float64))
        self.register_buffer("var", torch.ones(dim, dtype=torch.float64))
        self.register_buffer("count", torch.zeros((), dtype=torch.float64))

    @torch.no_grad()
    def batch_stats(self, x: torch.Tensor, rows: torch.Tensor | None = None) -> torch.Tensor:
        """``[count, Σx, Σx²]`` of the rows of ``x`` ``[N, dim]`` (only those where the bool ``rows``
        ``[N]`` is set, if given), in float64: what :meth:`merge` takes, summable over ranks."""
        x = x.to(torch.float64)
        if rows is not None:
            x = torch.where(rows[:, None], x, 0.0)
            weight = rows.to(torch.float64)
        else:
            weight = x.new_ones(x.shape[0])
        return torch.cat([weight.sum().reshape(1), x.sum(0), (x * x).sum(0)])

    @torch.no_grad()
    def merge(self, stats: torch.Tensor) -> None:
        """Merge a batch's :meth:`batch_stats`.  Branch-free, so that a rollout step never waits for
        the device: a batch without rows leaves the statistics as they are."""
        dim = self.mean.shape[0]
        n, total, total_sq = stats[0], stats[1 : 1 + dim], stats[1 + dim :]
        batch_mean = total / n.clamp_min(1.0)
        batch_var = (total_sq / n.clamp_min(1.0) - batch_mean**2).clamp_min(0.0)
        new_count = self.count + n
        divisor = new_count.clamp_min(1.0)  # zero only when nothing was ever seen
        delta = batch_mean - self.mean
        # Chan et al.: combine two (count, mean, M2) summaries.
        m2 = self.var * self.count + batch_var * n + delta**2 * self.count * n / divisor
        self.mean += delta * n / divisor
        self.var.copy_(torch.where(n > 0, m2 / divisor, self.var))
        self.count.copy_(new_count)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        mean = self.mean.to(x.dtype)
        std = torch.sqrt(self.var + self.eps).to(x.dtype)
        return (x - mean) / std


class ObservationNormalizer(nn.Module):
    """Normalizes an env's observations: module tokens, general obs and the optional critic obs."""

    def __init__(self, module_obs_dim: int, general_obs_dim: int, critic_obs_dim: int = 0) -> None:
        super().__init__()
        self.tokens = RunningMeanStd(module_obs_dim)
        self.general = RunningMeanStd(general_obs_dim)
        self.critic = RunningMeanStd(critic_obs_dim) if critic_obs_dim > 0 else None

    def _parts(self) -> list[RunningMeanStd]:
        return [self.tokens, self.general] + ([self.critic] if self.critic is not None else [])

    @torch.no_grad()
    def batch_stats(self, obs: Any) -> torch.Tensor:
        """The statistics of a batch of observations (any dataclass with ``tokens``/``general``/
        ``mask``/``critic``), of all parts in one tensor: what :meth:`merge` takes, summable over ranks."""
        parts = [self.tokens.batch_stats(obs.tokens.flatten(0, 1), rows=obs.mask.flatten())]
        parts.append(self.general.batch_stats(obs.general))
        if self.critic is not None:
            parts.append(self.critic.batch_stats(obs.critic))
        return torch.cat(parts)

    @torch.no_grad()
    def merge(self, stats: torch.Tensor) -> None:
        """Merge the :meth:`batch_stats` of one batch, or the sum of several batches' (over ranks)."""
        sizes = [1 + 2 * part.mean.shape[0] for part in self._parts()]
        for part, part_stats in zip(self._parts(), stats.split(sizes)):
            part.merge(part_stats)

    def update(self, obs: Any) -> None:
        """Add a batch of observations."""
        self.merge(self.batch_stats(obs))

    def forward(self, obs: Any) -> Any:
        """The same observations, normalized, with padded tokens set to zero."""
        tokens = self.tokens(obs.tokens) * obs.mask.unsqueeze(-1).to(obs.tokens.dtype)
        critic = self.critic(obs.critic) if self.critic is not None else obs.critic
        return dataclasses.replace(obs, tokens=tokens, general=self.general(obs.general), critic=critic)
