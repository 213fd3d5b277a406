"""The Gaussian actor-critic wrapped around any registered actor and critic, and the gate losses."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import torch
import torch.nn.functional as F
from torch import nn

from m2oe.core.learn.policies.blocks import ActorOutput, masked_mean
from m2oe.core.learn.storage import Blocks


def load_balancing_loss(gates: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
    """Eq. 10: ``K · Σ_k (mean over samples and real modules of g_k)²``.

    1 when experts are used equally, K when every module picks the same expert.  Padded modules
    do not count: their gates are meaningless.
    """
    w = mask.to(gates.dtype).unsqueeze(-1)
    usage = (gates * w).sum((0, 1)) / w.sum().clamp_min(1.0)
    return gates.shape[-1] * (usage**2).sum()


def gate_entropy(gates: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
    """Per-sample mean over real modules of the gate's entropy ``-Σ_k g_k log g_k``, ``[B]``."""
    entropy = -(gates * gates.clamp_min(1e-12).log()).sum(-1)
    return masked_mean(entropy.unsqueeze(-1), mask).squeeze(-1)


@dataclass
class PolicyEvaluation:
    """Everything PPO needs from one pass over a batch of observations and actions."""

    log_prob: torch.Tensor  # [B], summed over real modules' action dims
    entropy: torch.Tensor  # [B], likewise
    value: torch.Tensor  # [B]
    mean: torch.Tensor  # [B, M, A]
    gates: torch.Tensor | None  # [B, M, K]


class ActorCritic(nn.Module):
    """An actor, a critic and a learned log-std: a Gaussian policy over the real modules' actions.

    ``per_block`` says that actor and critic take any number of module slots (the token models),
    so that :meth:`evaluate` can run them on each block of a batch without its padding.
    """

    def __init__(
        self,
        kind: str,
        actor: nn.Module,
        critic: nn.Module,
        action_dim: int,
        init_noise_std: float,
        per_block: bool = False,
    ) -> None:
        super().__init__()
        self.kind = kind
        self.per_block = per_block
        self.actor = actor
        self.critic = critic
        self.log_std = nn.Parameter(torch.full((action_dim,), math.log(init_noise_std)))

    @property
    def std(self) -> torch.Tensor:
        return self.log_std.exp()

    def actor_parameter_count(self) -> int:
        """Parameters of the policy proper (actor and its log-std), the figure the paper matches."""
        return sum(p.numel() for p in self.actor.parameters()) + self.log_std.numel()

    def critic_parameter_count(self) -> int:
        return sum(p.numel() for p in self.critic.parameters())

    def log_prob(self, mean: torch.Tensor, actions: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
        """log π(a|o) (Eq. 3): Gaussian log-density summed over the real modules' action dims."""
        per_dim = -0.5 * ((actions - mean) / self.std) ** 2 - self.log_std - 0.5 * math.log(2 * math.pi)
        return (per_dim.sum(-1) * mask.to(mean.dtype)).sum(-1)

    def entropy(self, mask: torch.Tensor) -> torch.Tensor:
        """Entropy of π(·|o) over the real modules' action dims, ``[B]``."""
        per_module = (0.5 + 0.5 * math.log(2 * math.pi) + self.log_std).sum()
        return mask.to(per_module.dtype).sum(-1) * per_module

    def act(self, obs: Any) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor, ActorOutput]:
        """Sample actions for a rollout: ``(actions, log_prob, value, mean, actor output)``.

        Padded modules' actions are zero; the env ignores them anyway.
        """
        out = self.actor(obs.tokens, obs.general, obs.mask)
        m = obs.mask.unsqueeze(-1).to(out.mean.dtype)
        actions = (out.mean + self.std * torch.randn_like(out.mean)) * m
        value = self.critic(obs.tokens, obs.general, obs.mask, obs.critic)
        return actions, self.log_prob(out.mean, actions, obs.mask), value, out.mean, out

    def evaluate(self, obs: Any, actions: torch.Tensor, blocks: Blocks | None = None) -> PolicyEvaluation:
        """Everything PPO needs of ``obs`` and ``actions``.

        ``blocks`` (``Batch.blocks``): rows come in blocks of one module count, real modules
        first.  A per-block policy then runs on each block's real module slots only: the same
        numbers (attention never reads padded keys; padded outputs are zeros), and for the three
        presets of 1, 2 and 3 modules a third less work than over three slots for every row.
        """
        if blocks is None or not self.per_block:
            out = self.actor(obs.tokens, obs.general, obs.mask)
            mean, gates = out.mean, out.gates
            value = self.critic(obs.tokens, obs.general, obs.mask, obs.critic)
        else:
            mean, gates, value = self._evaluate_blocks(obs, blocks)
        return PolicyEvaluation(
            log_prob=self.log_prob(mean, actions, obs.mask),
            entropy=self.entropy(obs.mask),
            value=value,
            mean=mean,
            gates=gates,
        )

    def _evaluate_blocks(self, obs: Any, blocks: Blocks) -> tuple[torch.Tensor, torch.Tensor | None, torch.Tensor]:
        """Actor means, gates (zeros on padding) and values, block by block, padded back to ``M_max``."""
        max_modules = obs.mask.shape[1]
        means, gates, values = [], [], []
        first = 0
        for rows, modules in blocks:
            r = slice(first, first + rows)
            first += rows
            tokens, general, mask = obs.tokens[r, :modules], obs.general[r], obs.mask[r, :modules]
            out = self.actor(tokens, general, mask)
            pad = (0, 0, 0, max_modules - modules)
            means.append(F.pad(out.mean, pad))
            if out.gates is not None:
                gates.append(F.pad(out.gates, pad))
            values.append(self.critic(tokens, general, mask, None if obs.critic is None else obs.critic[r]))
        return torch.cat(means), torch.cat(gates) if gates else None, torch.cat(values)
