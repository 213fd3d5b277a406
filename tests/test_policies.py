"""Behaviour of the three actor-critics: sizes, masking, equivariance, Eq. 7 and Eq. 10."""

from __future__ import annotations

from dataclasses import dataclass

import pytest
import torch
import torch.nn.functional as F

from m2oe.core.learn.policies import PolicySpec, build_actor_critic, gate_entropy, load_balancing_loss, policy_config
from m2oe.core.learn.policies.blocks import AttentionCritic
from m2oe.core.learn.policies.jointmlp import JointMLPConfig
from m2oe.core.learn.policies.transformer import TransformerActor, TransformerConfig

KINDS = ("m2oe", "jointmlp", "transformer")


@pytest.fixture(autouse=True)
def single_thread():
    """Tiny tensors: intra-op threads only add synchronization, and on a busy machine they spin."""
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(threads)


@dataclass
class Obs:
    tokens: torch.Tensor
    general: torch.Tensor
    mask: torch.Tensor
    critic: torch.Tensor | None = None


def random_obs(batch: int = 5, max_modules: int = 3, critic_dim: int = 0, seed: int = 0) -> Obs:
    g = torch.Generator().manual_seed(seed)
    counts = torch.arange(batch) % max_modules + 1  # every module count from 1 to M_max
    mask = torch.arange(max_modules).unsqueeze(0) < counts.unsqueeze(1)
    return Obs(
        tokens=torch.randn(batch, max_modules, 33, generator=g),
        general=torch.randn(batch, 12, generator=g),
        mask=mask,
        critic=torch.randn(batch, critic_dim, generator=g) if critic_dim else None,
    )


@pytest.mark.parametrize("kind", KINDS)
def test_actor_sizes_match_the_papers_100k(kind: str) -> None:
    policy = build_actor_critic(policy_config(kind), max_modules=3)
    assert 90_000 <= policy.actor_parameter_count() <= 110_000


@pytest.mark.parametrize("kind", KINDS)
def test_padded_module_content_reaches_no_output(kind: str) -> None:
    torch.manual_seed(0)
    policy = build_actor_critic(policy_config(kind), max_modules=3, critic_obs_dim=4)
    obs = random_obs(critic_dim=4)
    changed = Obs(obs.tokens.clone(), obs.general, obs.mask, obs.critic)
    changed.tokens[~obs.mask] = 1e3 * torch.randn(int((~obs.mask).sum()), 33)
    a, b = policy.actor(obs.tokens, obs.general, obs.mask), policy.actor(changed.tokens, changed.general, obs.mask)
    assert torch.equal(a.mean, b.mean)
    assert torch.all(a.mean[~obs.mask] == 0)
    if a.gates is not None:
        assert torch.equal(a.gates[obs.mask], b.gates[obs.mask])
    v1 = policy.critic(obs.tokens, obs.general, obs.mask, obs.critic)
    v2 = policy.critic(changed.tokens, changed.general, obs.mask, obs.critic)
    assert torch.equal(v1, v2)
    # ... and padded actions do not change the likelihood
    actions = torch.randn(5, 3, 9)
    other = actions.clone()
    other[~obs.mask] += 5.0
    assert torch.equal(policy.log_prob(a.mean, actions, obs.mask), policy.log_prob(a.mean, other, obs.mask))


@pytest.mark.parametrize("kind", ("m2oe", "transformer"))
def test_permuting_modules_permutes_outputs(kind: str) -> None:
    torch.manual_seed(0)
    policy = build_actor_critic(policy_config(kind), max_modules=3)
    obs = random_obs()
    obs.mask[:] = True
    perm = torch.tensor([2, 0, 1])
    out = policy.actor(obs.tokens, obs.general, obs.mask)
    out_p = policy.actor(obs.tokens[:, perm], obs.general, obs.mask[:, perm])
    torch.testing.assert_close(out_p.mean, out.mean[:, perm])
    if out.gates is not None:
        torch.testing.assert_close(out_p.gates, out.gates[:, perm])
        torch.testing.assert_close(out_p.queries, out.queries[:, perm])
    value = policy.critic(obs.tokens, obs.general, obs.mask, None)
    torch.testing.assert_close(policy.critic(obs.tokens[:, perm], obs.general, obs.mask[:, perm], None), value)


def test_m2oe_mean_is_the_gate_weighted_sum_of_expert_means() -> None:
    """Eq. 7 against a plain loop: expert k is its own Linear/LayerNorm/ELU MLP."""
    torch.manual_seed(0)
    actor = build_actor_critic(policy_config("m2oe"), max_modules=3).actor
    obs = random_obs()
    out = actor(obs.tokens, obs.general, obs.mask)
    x = torch.cat([obs.tokens, obs.general.unsqueeze(1).expand(-1, 3, -1)], -1)
    e = actor.experts
    expected = torch.zeros_like(out.mean)
    for k in range(out.gates.shape[-1]):
        h = x
        for layer in range(len(e.weights)):
            h = F.linear(h, e.weights[layer][k].T, e.biases[layer][k])
            if layer < len(e.weights) - 1:
                h = F.elu(F.layer_norm(h, h.shape[-1:], e.norm_weights[layer][k], e.norm_biases[layer][k]))
        expected += out.gates[..., k : k + 1] * h
    expected *= obs.mask.unsqueeze(-1)
    torch.testing.assert_close(out.mean, expected)
    torch.testing.assert_close(out.gates.sum(-1), torch.ones(5, 3))


def test_load_balancing_loss_spans_one_to_k_and_ignores_padding() -> None:
    k = 6
    mask = torch.tensor([[True, True, False], [True, False, False]])
    uniform = torch.full((2, 3, k), 1.0 / k)
    collapsed = F.one_hot(torch.zeros(2, 3, dtype=torch.long), k).float()
    torch.testing.assert_close(load_balancing_loss(uniform, mask), torch.tensor(1.0))
    torch.testing.assert_close(load_balancing_loss(collapsed, mask), torch.tensor(float(k)))
    # real modules spread evenly over experts 0..2, padding all on expert 5: padding must not count
    spread = F.one_hot(torch.tensor([[0, 1, 5], [2, 5, 5]]), k).float()
    torch.testing.assert_close(load_balancing_loss(spread, mask), torch.tensor(k * 3 * (1 / 3) ** 2))
    torch.testing.assert_close(gate_entropy(uniform, mask), torch.full((2,), torch.log(torch.tensor(6.0)).item()))


def test_entropy_counts_only_real_modules() -> None:
    policy = build_actor_critic(policy_config("jointmlp", init_noise_std=1.0), max_modules=3)
    mask = torch.tensor([[True, False, False], [True, True, True]])
    per_module = 9 * 0.5 * (1 + torch.log(torch.tensor(2 * torch.pi)))
    torch.testing.assert_close(policy.entropy(mask), torch.stack([per_module, 3 * per_module]))


def test_bad_policy_config_names_the_field() -> None:
    with pytest.raises(ValueError, match=r"policy kind 'mlp' is unknown; expected one of \['m2oe', 'jointmlp'"):
        policy_config("mlp")
    with pytest.raises(ValueError, match=r"M2oEConfig.gate_dim = 30.*multiple of gate_heads = 4"):
        policy_config(gate_dim=30)
    with pytest.raises(ValueError, match=r"M2oEConfig.num_experts = 0"):
        policy_config(num_experts=0)
    with pytest.raises(ValueError, match=r"TransformerConfig.critic_dim = 30.*multiple of critic_heads = 4"):
        policy_config("transformer", critic_dim=30)
    fields = r"\['kind', 'init_noise_std', 'critic_hidden', 'mlp_hidden'\]"
    with pytest.raises(
        ValueError, match=rf"policy kind 'jointmlp' has no field\(s\) \['gate_dim'\]; its fields are {fields}"
    ):
        policy_config("jointmlp", gate_dim=16)
    with pytest.raises(ValueError, match=r"JointMLPConfig.kind = 'm2oe' is invalid; expected 'jointmlp'"):
        JointMLPConfig(kind="m2oe")


@dataclass
class TinyConfig(TransformerConfig):
    kind: str = "tiny"


TINY = PolicySpec("tiny", actor=TransformerActor, critic=AttentionCritic, config=TinyConfig)


def test_a_registered_kind_builds_and_declares_its_capabilities(monkeypatch):
    """Adding a kind is its config, its PolicySpec and one registry entry: config, builder and
    capabilities follow."""
    from m2oe.core.learn.policies import POLICIES, policy_spec

    assert {k: (s.has_gates, s.fixed_module_count, s.exportable) for k, s in POLICIES.items()} == {
        "m2oe": (True, False, True),
        "jointmlp": (False, True, True),
        "transformer": (False, False, True),
    }
    monkeypatch.setitem(POLICIES, "tiny", TINY)
    policy = build_actor_critic(policy_config("tiny", transformer_layers=1), max_modules=3)
    assert policy.kind == "tiny" and not policy_spec("tiny").has_gates
    with pytest.raises(ValueError, match="unknown"):
        policy_spec("nope")


def test_token_encoder_computes_what_pytorchs_encoder_computes() -> None:
    """The encoder runs PyTorch's layers with its own small-sequence attention: same outputs on real
    modules, padded keys ignored, gradients flowing to every parameter."""
    from m2oe.core.learn.policies.blocks import TokenEncoder, module_inputs

    torch.manual_seed(0)
    encoder = TokenEncoder(45, 64, 3, 4, 128)
    obs = random_obs(batch=64)
    reference = encoder.encoder(encoder.input(module_inputs(obs.tokens, obs.general)), src_key_padding_mask=~obs.mask)
    out = encoder(obs.tokens, obs.general, obs.mask)
    torch.testing.assert_close(out[obs.mask], reference[obs.mask], atol=2e-6, rtol=1e-5)
    noisy = obs.tokens.clone()
    noisy[~obs.mask] = 1e3  # whatever a padded token holds
    torch.testing.assert_close(encoder(noisy, obs.general, obs.mask)[obs.mask], out[obs.mask])
    out[obs.mask].square().sum().backward()
    assert all(p.grad is not None and p.grad.abs().sum() > 0 for p in encoder.parameters())
