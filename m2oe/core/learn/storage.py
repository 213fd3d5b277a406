"""Rollout storage: one iteration's transitions of every env of every morphology, and GAE.

All morphologies share one buffer (the paper's group-based training): a Minimal env and a
Tricycle env are rows of the same ``[T, E, M_max, …]`` tensors, told apart by their module mask.
Given the env's robot blocks (consecutive robots of one morphology and their module count), the
minibatches are stratified by block and ordered by it, so that a policy can evaluate each block on
its real modules only (:meth:`RolloutStorage.mini_batches`).
Observations are stored already normalized, with the statistics they were acted on, so the
log-probabilities PPO recomputes refer to the same inputs as the stored ones.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Iterator, Sequence

import torch


def generalized_advantages(
    rewards: torch.Tensor,
    values: torch.Tensor,
    dones: torch.Tensor,
    last_values: torch.Tensor,
    gamma: float,
    lam: float,
) -> tuple[torch.Tensor, torch.Tensor]:
    """GAE(γ, λ) over ``[T, E]`` rollouts: ``(returns, advantages)``.

    ``dones[t]`` marks that the episode ended after step ``t``; the value after it is then not
    bootstrapped (timeouts are bootstrapped beforehand by folding ``γ·V`` into the reward).
    ``last_values`` ``[E]`` is the value of the observation after the last step.
    """
    advantages = torch.zeros_like(rewards)
    running = torch.zeros_like(last_values)
    next_values = last_values
    for t in reversed(range(rewards.shape[0])):
        not_done = 1.0 - dones[t].to(rewards.dtype)
        delta = rewards[t] + gamma * not_done * next_values - values[t]
        running = delta + gamma * lam * not_done * running
        advantages[t] = running
        next_values = values[t]
    return advantages + values, advantages


Blocks = tuple[tuple[int, int], ...]
"""Consecutive row blocks of a batch, ``(rows, modules)`` each: every row of a block has exactly
``modules`` real modules, in its first slots (the env keeps padding last)."""


@dataclass
class Batch:
    """A minibatch of transitions; it also serves as the observation a policy evaluates.

    ``blocks`` (from a storage that knows the env's robot blocks) says which rows share a module
    count, for :meth:`ActorCritic.evaluate`; ``None`` when the rows are in random order.
    """

    tokens: torch.Tensor
    general: torch.Tensor
    mask: torch.Tensor
    critic: torch.Tensor | None
    actions: torch.Tensor
    log_prob: torch.Tensor
    mean: torch.Tensor
    value: torch.Tensor
    returns: torch.Tensor
    advantages: torch.Tensor
    blocks: Blocks | None = None


class RolloutStorage:
    """``num_steps`` transitions of ``num_robots`` robots, filled by :meth:`add`, read by :meth:`mini_batches`.

    ``robot_blocks`` ((robots, modules), … in row order, as ``MultiMorphEnv.robot_blocks``) makes
    the minibatches stratified by block; without it they are drawn from all transitions at once.
    """

    def __init__(
        self,
        num_steps: int,
        num_robots: int,
        max_modules: int,
        module_obs_dim: int,
        general_obs_dim: int,
        action_dim: int,
        critic_obs_dim: int,
        device: torch.device | str,
        robot_blocks: Sequence[tuple[int, int]] | None = None,
    ) -> None:
        t, e, m = num_steps, num_robots, max_modules
        if robot_blocks is not None and sum(robots for robots, _ in robot_blocks) != num_robots:
            raise ValueError(f"robot_blocks {list(robot_blocks)} do not add up to num_robots = {num_robots}")

        def zeros(*shape: int, dtype: torch.dtype = torch.float32) -> torch.Tensor:
            return torch.zeros(*shape, dtype=dtype, device=device)

        self.num_steps = num_steps
        self.tokens = zeros(t, e, m, module_obs_dim)
        self.general = zeros(t, e, general_obs_dim)
        self.mask = zeros(t, e, m, dtype=torch.bool)
        self.critic = zeros(t, e, critic_obs_dim) if critic_obs_dim > 0 else None
        self.actions = zeros(t, e, m, action_dim)
        self.mean = zeros(t, e, m, action_dim)
        self.log_prob = zeros(t, e)
        self.value = zeros(t, e)
        self.rewards = zeros(t, e)
        self.dones = zeros(t, e, dtype=torch.bool)
        self.returns = zeros(t, e)
        self.advantages = zeros(t, e)
        self.step = 0
        self.robot_blocks = None if robot_blocks is None else tuple((int(r), int(c)) for r, c in robot_blocks)
        self._block_samples: list[torch.Tensor] = []  # flat [T·E] indices of each block's transitions
        first = 0
        for robots, _ in self.robot_blocks or ():
            robot = torch.arange(first, first + robots, device=device)
            self._block_samples.append((torch.arange(t, device=device)[:, None] * e + robot).flatten())
            first += robots

    def add(
        self,
        obs: Any,
        actions: torch.Tensor,
        log_prob: torch.Tensor,
        value: torch.Tensor,
        mean: torch.Tensor,
        rewards: torch.Tensor,
        dones: torch.Tensor,
    ) -> None:
        """Record one step: the (normalized) observation acted on and what followed."""
        if self.step >= self.num_steps:
            raise RuntimeError(f"rollout storage is full ({self.num_steps} steps); call clear() first")
        s = self.step
        self.tokens[s] = obs.tokens
        self.general[s] = obs.general
        self.mask[s] = obs.mask
        if self.critic is not None:
            self.critic[s] = obs.critic
        self.actions[s] = actions
        self.log_prob[s] = log_prob
        self.value[s] = value
        self.mean[s] = mean
        self.rewards[s] = rewards
        self.dones[s] = dones
        self.step += 1

    def clear(self) -> None:
        self.step = 0

    def compute_returns(self, last_values: torch.Tensor, gamma: float, lam: float) -> None:
        """GAE returns, and advantages normalized over the whole rollout (as rsl_rl does; under
        torch.distributed, over this rank's rollout)."""
        self.returns, advantages = generalized_advantages(self.rewards, self.value, self.dones, last_values, gamma, lam)
        self.advantages = (advantages - advantages.mean()) / (advantages.std() + 1e-8)

    def mini_batches(self, num_mini_batches: int, num_epochs: int) -> Iterator[Batch]:
        """``num_epochs`` passes over the rollout in ``num_mini_batches`` random minibatches each.

        With robot blocks, each minibatch holds the same share of every block's transitions
        (drawn at random within the block), block after block, and says so in ``Batch.blocks``:
        the sizes are fixed, so nothing is read back from the device.  Otherwise the minibatches
        split one random permutation of all transitions.
        """
        n = self.rewards.numel()
        sources = self._block_samples or [torch.arange(n, device=self.rewards.device)]
        sizes = [len(samples) // num_mini_batches for samples in sources]
        if min(sizes) == 0:
            raise ValueError(f"{n} transitions cannot make {num_mini_batches} minibatches; collect more steps or envs")
        blocks = None if self.robot_blocks is None else tuple(zip(sizes, (c for _, c in self.robot_blocks)))

        def flat(x: torch.Tensor | None) -> torch.Tensor | None:
            return None if x is None else x.flatten(0, 1)

        fields = {
            "tokens": flat(self.tokens),
            "general": flat(self.general),
            "mask": flat(self.mask),
            "critic": flat(self.critic),
            "actions": flat(self.actions),
            "log_prob": flat(self.log_prob),
            "mean": flat(self.mean),
            "value": flat(self.value),
            "returns": flat(self.returns),
            "advantages": flat(self.advantages),
        }
        for _ in range(num_epochs):
            orders = [samples[torch.randperm(len(samples), device=samples.device)] for samples in sources]
            for i in range(num_mini_batches):
                idx = torch.cat([order[i * size : (i + 1) * size] for order, size in zip(orders, sizes)])
                yield Batch(**{k: None if v is None else v[idx] for k, v in fields.items()}, blocks=blocks)
