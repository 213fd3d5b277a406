"""PPO pieces: GAE by hand, gradient flow through M2oE, clipping, the adaptive learning rate."""

from __future__ import annotations

import pytest
import torch
from test_policies import Obs, random_obs, single_thread  # noqa: F401 (autouse fixture)

from m2oe.core.learn.config import PPOConfig
from m2oe.core.learn.normalizer import ObservationNormalizer
from m2oe.core.learn.policies import PolicyEvaluation, build_actor_critic, policy_config
from m2oe.core.learn.ppo import PPO, gaussian_kl
from m2oe.core.learn.storage import Batch, RolloutStorage, generalized_advantages


def test_gae_matches_a_hand_computed_rollout() -> None:
    # one env, three steps, the episode ends after step 1; γ = 0.9, λ = 0.8, V(s_3) = 2
    rewards = torch.tensor([[1.0], [2.0], [3.0]])
    values = torch.tensor([[0.5], [1.0], [1.5]])
    dones = torch.tensor([[False], [True], [False]])
    returns, advantages = generalized_advantages(rewards, values, dones, torch.tensor([2.0]), 0.9, 0.8)
    # δ_2 = 3 + 0.9·2 − 1.5 = 3.3;  δ_1 = 2 − 1 = 1 (terminal);  δ_0 = 1 + 0.9·1 − 0.5 = 1.4
    # A_2 = 3.3;  A_1 = 1;  A_0 = 1.4 + 0.9·0.8·1 = 2.12
    torch.testing.assert_close(advantages, torch.tensor([[2.12], [1.0], [3.3]]))
    torch.testing.assert_close(returns, torch.tensor([[2.62], [2.0], [4.8]]))


BLOCKS = ((2, 1), (3, 2), (1, 3))  # robots and module count of each block, in row order


def filled_storage(
    policy, steps: int = 4, envs: int = 6, critic_dim: int = 0, robot_blocks: tuple | None = None
) -> RolloutStorage:
    """A random rollout.  Robots cycle through 1, 2 and 3 modules, or, with ``robot_blocks``, come
    in those blocks of one module count (padding last, as the env keeps them)."""
    counts = None
    if robot_blocks is not None:
        counts = torch.cat([torch.full((robots,), modules) for robots, modules in robot_blocks])
        envs = len(counts)
    storage = RolloutStorage(steps, envs, 3, 33, 12, 9, critic_dim, "cpu", robot_blocks=robot_blocks)
    with torch.no_grad():
        for t in range(steps):
            obs = random_obs(batch=envs, critic_dim=critic_dim, seed=t)
            if counts is not None:
                obs.mask = torch.arange(3) < counts[:, None]
                obs.tokens = obs.tokens * obs.mask[..., None]
            actions, log_prob, value, mean, _ = policy.act(obs)
            storage.add(obs, actions, log_prob, value, mean, torch.randn(envs), torch.rand(envs) < 0.2)
        storage.compute_returns(torch.zeros(envs), 0.99, 0.95)
    return storage


def test_minibatches_of_robot_blocks_take_every_block_in_equal_shares() -> None:
    torch.manual_seed(0)
    storage = filled_storage(build_actor_critic(policy_config("jointmlp"), max_modules=3), robot_blocks=BLOCKS)
    for epoch in range(2):
        batches = list(storage.mini_batches(2, 1))
        # 4 steps x (2, 3, 1) robots = 8, 12, 4 transitions per block, half of each per minibatch
        assert [b.blocks for b in batches] == [((4, 1), (6, 2), (2, 3))] * 2
        for b in batches:
            counts = b.mask.sum(-1)
            assert counts.tolist() == [1] * 4 + [2] * 6 + [3] * 2
            assert torch.equal(b.mask, torch.arange(3) < counts[:, None])  # real modules first
        seen = torch.cat([b.value for b in batches]).sort().values
        assert torch.equal(seen, storage.value.flatten().sort().values), epoch  # each transition once


def test_robot_blocks_must_cover_the_robots() -> None:
    with pytest.raises(ValueError, match=r"robot_blocks \[\(2, 1\), \(3, 2\)\] do not add up to num_robots = 6"):
        RolloutStorage(4, 6, 3, 33, 12, 9, 0, "cpu", robot_blocks=[(2, 1), (3, 2)])


@pytest.mark.parametrize("kind", ("m2oe", "jointmlp", "transformer"))
def test_evaluating_block_by_block_gives_the_numbers_and_gradients_of_the_padded_batch(kind: str) -> None:
    torch.manual_seed(0)
    policy = build_actor_critic(policy_config(kind), max_modules=3, critic_obs_dim=4)
    assert policy.per_block == (kind != "jointmlp")  # the JointMLP reads a fixed M_max of slots
    batch = next(filled_storage(policy, critic_dim=4, robot_blocks=BLOCKS).mini_batches(2, 1))
    padded = policy.evaluate(batch, batch.actions)
    policy.zero_grad()
    (padded.log_prob.sum() + padded.value.sum()).backward()
    padded_grads = [p.grad.clone() for p in policy.parameters()]
    policy.zero_grad()
    blockwise = policy.evaluate(batch, batch.actions, batch.blocks)
    (blockwise.log_prob.sum() + blockwise.value.sum()).backward()
    for name in ("log_prob", "entropy", "value", "mean"):
        torch.testing.assert_close(getattr(blockwise, name), getattr(padded, name), msg=name)
    for (name, p), grad in zip(policy.named_parameters(), padded_grads):
        torch.testing.assert_close(p.grad, grad, msg=name)
    if kind == "m2oe":
        torch.testing.assert_close(blockwise.gates[batch.mask], padded.gates[batch.mask])
        assert torch.all(blockwise.gates[~batch.mask] == 0)  # padding was never evaluated


def test_ppo_loss_gradients_reach_keys_gate_and_every_expert() -> None:
    torch.manual_seed(0)
    policy = build_actor_critic(policy_config("m2oe", gate_learn_temperature=True), max_modules=3)
    ppo = PPO(policy, PPOConfig())
    batch = next(filled_storage(policy).mini_batches(1, 1))
    terms = ppo.losses(batch, policy.evaluate(batch, batch.actions))
    assert set(terms) == {"surrogate", "value", "entropy", "load_balance"}
    ppo.total_loss(terms).backward()
    actor = policy.actor
    assert actor.expert_keys.grad.abs().sum(-1).min() > 0  # every key
    assert actor.log_gate_scale.grad.abs() > 0
    for name, p in actor.gate_encoder.named_parameters():
        assert p.grad is not None and p.grad.abs().sum() > 0, name
    for layer, w in enumerate(actor.experts.weights):
        per_expert = w.grad.abs().flatten(1).sum(-1)
        assert torch.all(per_expert > 0), f"layer {layer}: {per_expert}"
    assert policy.log_std.grad.abs().sum() > 0


def test_update_improves_the_surrogate_and_changes_every_actor_kind() -> None:
    for kind in ("m2oe", "jointmlp", "transformer"):
        torch.manual_seed(0)
        policy = build_actor_critic(policy_config(kind), max_modules=3)
        storage = filled_storage(policy)
        ppo = PPO(policy, PPOConfig(num_mini_batches=2, num_learning_epochs=2))
        before = [p.detach().clone() for p in policy.parameters()]
        stats = ppo.update(storage)
        assert {"surrogate", "value", "entropy", "kl", "learning_rate", "action_std"} <= set(stats)
        assert ("load_balance" in stats) == (kind == "m2oe")
        assert all(torch.isfinite(torch.tensor(v)) for v in stats.values())
        assert any(not torch.equal(a, b) for a, b in zip(before, policy.parameters()))
        # the rollout's own advantages are now more likely (surrogate below its value at ratio 1)
        batch = next(storage.mini_batches(1, 1))
        with torch.no_grad():
            after = ppo.losses(batch, policy.evaluate(batch, batch.actions))["surrogate"]
        assert after < -batch.advantages.mean() + 1e-6


def test_clipped_surrogate_stops_pushing_past_the_clip() -> None:
    ppo = PPO(build_actor_critic(policy_config("jointmlp"), max_modules=1), PPOConfig(clip_param=0.2))
    zeros = torch.zeros(2)
    batch = Batch(
        tokens=torch.zeros(2, 1, 33),
        general=torch.zeros(2, 12),
        mask=torch.ones(2, 1, dtype=torch.bool),
        critic=None,
        actions=torch.zeros(2, 1, 9),
        log_prob=zeros,
        mean=torch.zeros(2, 1, 9),
        value=zeros,
        returns=zeros,
        advantages=torch.tensor([1.0, 1.0]),
    )
    new_log_prob = torch.log(torch.tensor([1.5, 1.1])).requires_grad_()  # ratios 1.5 (clipped), 1.1
    ev = PolicyEvaluation(new_log_prob, torch.zeros(2), zeros, torch.zeros(2, 1, 9), None)
    ppo.losses(batch, ev)["surrogate"].backward()
    assert new_log_prob.grad[0] == 0 and new_log_prob.grad[1] < 0


def test_adaptive_learning_rate_follows_rsl_rl_rule() -> None:
    policy = build_actor_critic(policy_config("jointmlp"), max_modules=1)
    ppo = PPO(policy, PPOConfig(learning_rate=1e-3, desired_kl=0.01))
    ppo.adapt_learning_rate(torch.tensor(0.05))
    assert ppo.learning_rate == pytest.approx(1e-3 / 1.5)
    ppo.adapt_learning_rate(torch.tensor(0.01))  # inside [desired/2, 2·desired]: unchanged
    assert ppo.learning_rate == pytest.approx(1e-3 / 1.5)
    ppo.adapt_learning_rate(torch.tensor(0.001))
    assert ppo.learning_rate == pytest.approx(1e-3)
    assert float(ppo.optimizer.param_groups[0]["lr"]) == pytest.approx(1e-3)
    for _ in range(50):
        ppo.adapt_learning_rate(torch.tensor(1.0))
    assert ppo.learning_rate == pytest.approx(1e-5)  # floor


@pytest.mark.slow
def test_update_raises_the_learning_rate_when_the_policy_changes_little() -> None:
    """From the floor, an update whose steps barely move the policy (KL far below the target)
    raises the rate by 1.5, and repeated updates keep raising it: the rate follows the KL up, not
    only down (per minibatch, the KL measured after a few steps was the trough of every update)."""
    torch.manual_seed(0)
    policy = build_actor_critic(policy_config("m2oe", init_noise_std=0.3), max_modules=3)
    ppo = PPO(policy, PPOConfig(learning_rate=1e-5, desired_kl=0.01))
    rates = []
    for _ in range(3):
        stats = ppo.update(filled_storage(policy, steps=8, envs=16))
        assert 0 < stats["kl"] < 0.005  # the update moved the policy little
        rates.append(stats["learning_rate"])
    assert rates == pytest.approx([1.5e-5, 2.25e-5, 3.375e-5])


def test_update_lowers_the_learning_rate_once_when_the_policy_moves_too_far() -> None:
    """An update that overshoots the target lowers the rate by 1.5, once: not to the floor."""
    torch.manual_seed(0)
    policy = build_actor_critic(policy_config("m2oe", init_noise_std=0.3), max_modules=3)
    ppo = PPO(policy, PPOConfig(learning_rate=1e-2, max_learning_rate=1e-2, desired_kl=0.01))
    stats = ppo.update(filled_storage(policy, steps=8, envs=16))
    assert stats["kl"] > 0.02 and stats["learning_rate"] == pytest.approx(1e-2 / 1.5)


def test_a_nonfinite_loss_skips_its_step_and_is_counted() -> None:
    torch.manual_seed(0)
    policy = build_actor_critic(policy_config("m2oe"), max_modules=3)
    storage = filled_storage(policy)
    storage.advantages[0, 0] = float("nan")  # poisons every minibatch that holds this sample
    ppo = PPO(policy, PPOConfig(num_mini_batches=2, num_learning_epochs=2))
    stats = ppo.update(storage)
    assert stats["nonfinite_steps"] == 2  # one minibatch of each epoch holds it
    assert all(torch.isfinite(p).all() for p in policy.parameters())
    assert all(torch.isfinite(torch.tensor(v)) for v in stats.values())
    storage.advantages[0, 0] = 0.0
    before = [p.detach().clone() for p in policy.parameters()]
    assert ppo.update(storage)["nonfinite_steps"] == 0
    assert any(not torch.equal(a, b) for a, b in zip(before, policy.parameters()))


def test_normalizer_counts_real_modules_only_and_merges_batches_exactly() -> None:
    obs = random_obs(batch=40)
    obs.tokens[~obs.mask] = 1e6  # padding must not move the statistics
    normalizer = ObservationNormalizer(33, 12)
    for i in range(0, 40, 10):  # four batches of ten
        normalizer.update(Obs(obs.tokens[i : i + 10], obs.general[i : i + 10], obs.mask[i : i + 10]))
    real = obs.tokens[obs.mask].double()
    torch.testing.assert_close(normalizer.tokens.mean, real.mean(0))
    torch.testing.assert_close(normalizer.tokens.var, real.var(0, unbiased=False))
    torch.testing.assert_close(normalizer.general.mean, obs.general.double().mean(0))
    out = normalizer(obs)
    assert torch.all(out.tokens[~obs.mask] == 0)
    torch.testing.assert_close(out.tokens[obs.mask].mean(0), torch.zeros(33), atol=1e-5, rtol=0)
    torch.testing.assert_close(out.tokens[obs.mask].std(0, unbiased=False), torch.ones(33), atol=1e-4, rtol=0)


def test_gaussian_kl_ignores_padded_modules() -> None:
    mean = torch.zeros(1, 2, 9)
    moved = mean.clone()
    moved[0, 1] = 3.0
    std = torch.ones(9)
    mask = torch.tensor([[True, False]])
    assert gaussian_kl(mean, std, moved, std, mask) == 0
    torch.testing.assert_close(gaussian_kl(mean, std, moved, std, ~mask), torch.tensor([9 * 4.5]))


def test_bad_ppo_config_names_field_value_and_expectation() -> None:
    with pytest.raises(ValueError, match=r"PPOConfig.gamma = 1.5 is invalid; expected a number in \[0, 1\]"):
        PPOConfig(gamma=1.5)
    with pytest.raises(ValueError, match=r"PPOConfig.schedule = 'cosine'"):
        PPOConfig(schedule="cosine")
    with pytest.raises(ValueError, match=r"PPOConfig.num_mini_batches = 0"):
        PPOConfig(num_mini_batches=0)
