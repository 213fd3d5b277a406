"""The three actor-critics at the batch sizes training uses.

``test_policy_act``: ``ActorCritic.act`` without gradients on one observation of every robot,
as a rollout step does (batch = 3 × worlds).  ``test_policy_update``: one PPO minibatch step
(``PPO.update`` on a one-minibatch, one-epoch rollout): forward, loss, backward, gradient
clipping, Adam; batch = steps per env × 3 × worlds / minibatches, as in an update.

Observations are random with the env's layout: a third of the rows each with 1, 2 and 3 real
modules, padding zeroed, in blocks of one module count (which the update evaluates block by block,
as training does).
"""

from __future__ import annotations

import pytest
import torch

from m2oe.core.learn.config import PPOConfig, RunnerConfig
from m2oe.core.learn.policies import POLICIES, build_actor_critic, policy_config
from m2oe.core.learn.ppo import PPO
from m2oe.core.learn.storage import RolloutStorage
from m2oe.core.task.env import Observations
from m2oe.core.task.layout import token_layout
from m2oe.core.task.observations import GENERAL_OBS_DIM
from m2oe.morph import PRESETS

ROUNDS = 20
COUNTS = [m.num_modules for m in PRESETS.values()]  # modules of each preset: 1, 2, 3
LAYOUT = token_layout(list(PRESETS.values()))  # 33-value tokens, 9 joint slots
MODULES = max(COUNTS)


def robot_blocks(batch: int) -> tuple[tuple[int, int], ...]:
    """The rows of :func:`observations` in blocks of one module count, ``(rows, modules)``."""
    per = -(-batch // len(COUNTS))
    return tuple((min(per, batch - i * per), c) for i, c in enumerate(COUNTS) if batch > i * per)


def observations(batch: int, device: str) -> Observations:
    generator = torch.Generator(device=device).manual_seed(0)
    modules = torch.cat([torch.full((rows,), c, device=device) for rows, c in robot_blocks(batch)])
    mask = torch.arange(MODULES, device=device) < modules[:, None]
    tokens = torch.randn(batch, MODULES, LAYOUT.module_obs_dim, generator=generator, device=device) * mask[..., None]
    general = torch.randn(batch, GENERAL_OBS_DIM, generator=generator, device=device)
    return Observations(tokens=tokens, general=general, mask=mask, critic=None)


def policy(kind: str, device: str):
    return build_actor_critic(policy_config(kind), max_modules=MODULES).to(device)


@pytest.mark.parametrize("kind", list(POLICIES))
def test_policy_act(benchmark, measure, kind, worlds, device) -> None:
    batch = len(COUNTS) * worlds
    model, obs = policy(kind, device), observations(batch, device)
    with torch.no_grad():
        measure(lambda: model.act(obs), ROUNDS, samples=batch)
    benchmark.extra_info.update(policy=kind, worlds=worlds, batch=batch)


@pytest.mark.parametrize("kind", list(POLICIES))
def test_policy_update(benchmark, measure, kind, worlds, device) -> None:
    batch = RunnerConfig().num_steps_per_env * len(COUNTS) * worlds // PPOConfig().num_mini_batches
    model, obs = policy(kind, device), observations(batch, device)
    storage = RolloutStorage(
        1, batch, MODULES, LAYOUT.module_obs_dim, GENERAL_OBS_DIM, LAYOUT.joints, 0, device, robot_blocks(batch)
    )
    with torch.no_grad():
        actions, log_prob, value, mean, _ = model.act(obs)
        rewards = torch.randn(batch, device=device)
        storage.add(obs, actions, log_prob, value, mean, rewards, torch.zeros(batch, dtype=torch.bool, device=device))
        storage.compute_returns(value, PPOConfig().gamma, PPOConfig().lam)
    ppo = PPO(model, PPOConfig(num_learning_epochs=1, num_mini_batches=1))
    measure(lambda: ppo.update(storage), ROUNDS, samples=batch)
    benchmark.extra_info.update(policy=kind, worlds=worlds, batch=batch)
