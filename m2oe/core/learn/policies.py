"""The three actor-critics of the paper: M2oE (Sec. III-B) and the JointMLP and Transformer baselines.

Every actor has one interface: module tokens ``[B, M, 33]``, general obs ``[B, 12]`` and the module
mask ``[B, M]`` (True = real module) in, a per-module action mean ``[B, M, 9]`` out (zeros on
padded modules).  Nothing a padded module holds can reach a real module's output: attention never
uses padded keys and the JointMLP sees padded tokens as zeros.  The token models use no positional
encoding, so they are permutation-equivariant over modules; the env randomizes module order in
training so that modules are "treated independently without fixed positional binding".

Exploration noise is one learned log-std per action dimension, shared by all modules (modules are
interchangeable, so a per-slot std would be meaningless under random module order).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import torch
import torch.nn.functional as F
from torch import nn

from m2oe.core.learn.config import PolicyConfig


def mlp(in_dim: int, hidden: tuple[int, ...], out_dim: int) -> nn.Sequential:
    """Linear → LayerNorm → ELU per hidden layer, then a linear output (the paper's MLP style)."""
    layers: list[nn.Module] = []
    for width in hidden:
        layers += [nn.Linear(in_dim, width), nn.LayerNorm(width), nn.ELU()]
        in_dim = width
    layers.append(nn.Linear(in_dim, out_dim))
    return nn.Sequential(*layers)


def module_inputs(tokens: torch.Tensor, general: torch.Tensor) -> torch.Tensor:
    """Each module's observation concatenated with the general observation, ``[B, M, 33 + 12]``."""
    return torch.cat([tokens, general.unsqueeze(1).expand(-1, tokens.shape[1], -1)], dim=-1)


def joint_observation(tokens: torch.Tensor, general: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
    """Eq. 1 padded to ``M_max`` modules: ``[general, module_1, …, module_M]``, padding as zeros."""
    padded = tokens * mask.unsqueeze(-1).to(tokens.dtype)
    return torch.cat([general, padded.flatten(1)], dim=-1)


def masked_mean(x: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
    """Mean of ``x`` ``[B, M, D]`` over real modules, ``[B, D]``."""
    w = mask.unsqueeze(-1).to(x.dtype)
    return (x * w).sum(1) / w.sum(1).clamp_min(1.0)


class TokenEncoder(nn.Module):
    """Encoder-only Transformer over module tokens (module obs ⊕ general obs, projected).

    Pre-LayerNorm layers without dropout (dropout only adds noise to an RL loss).  Padded modules
    are masked out as attention keys; their own outputs are meaningless and callers mask them.
    """

    def __init__(self, in_dim: int, dim: int, layers: int, heads: int, ff_dim: int) -> None:
        super().__init__()
        self.input = nn.Linear(in_dim, dim)
        layer = nn.TransformerEncoderLayer(
            dim, heads, ff_dim, dropout=0.0, activation="gelu", batch_first=True, norm_first=True
        )
        self.encoder = nn.TransformerEncoder(layer, layers, norm=nn.LayerNorm(dim), enable_nested_tensor=False)

    def forward(self, tokens: torch.Tensor, general: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
        x = self.input(module_inputs(tokens, general))
        return self.encoder(x, src_key_padding_mask=~mask)


class StackedExperts(nn.Module):
    """K expert MLPs (Linear → LayerNorm → ELU …) evaluated together for every module of a batch.

    Weights are stacked ``[K, in, out]`` so that one einsum per layer computes all experts on all
    modules: no Python loop over experts or modules.
    """

    def __init__(self, num_experts: int, in_dim: int, hidden: tuple[int, ...], out_dim: int) -> None:
        super().__init__()
        dims = (in_dim, *hidden, out_dim)
        self.weights = nn.ParameterList()
        self.biases = nn.ParameterList()
        for d_in, d_out in zip(dims[:-1], dims[1:]):
            bound = 1.0 / math.sqrt(d_in)  # nn.Linear's default initialization, per expert
            self.weights.append(nn.Parameter(torch.empty(num_experts, d_in, d_out).uniform_(-bound, bound)))
            self.biases.append(nn.Parameter(torch.empty(num_experts, d_out).uniform_(-bound, bound)))
        self.norm_weights = nn.ParameterList([nn.Parameter(torch.ones(num_experts, w)) for w in hidden])
        self.norm_biases = nn.ParameterList([nn.Parameter(torch.zeros(num_experts, w)) for w in hidden])

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """``x`` ``[..., in]`` → every expert's output ``[..., K, out]``."""
        h = torch.einsum("...i,kio->...ko", x, self.weights[0]) + self.biases[0]
        for layer in range(1, len(self.weights)):
            h = F.layer_norm(h, h.shape[-1:]) * self.norm_weights[layer - 1] + self.norm_biases[layer - 1]
            h = F.elu(h)
            h = torch.einsum("...ki,kio->...ko", h, self.weights[layer]) + self.biases[layer]
        return h


@dataclass
class ActorOutput:
    """An actor's forward pass.  ``gates`` ``[B, M, K]`` and ``queries`` ``[B, M, D]`` (the gate's
    query features h_m, for the expert heatmap and t-SNE) exist for M2oE only."""

    mean: torch.Tensor
    gates: torch.Tensor | None = None
    queries: torch.Tensor | None = None


class M2oEActor(nn.Module):
    """Modular Mixture of Experts (Eq. 4–7).

    A Transformer gate gives each module a context-aware feature h_m; the cosine similarity of h_m
    with K learnable expert keys, divided by a temperature, softmaxed over experts, gives the gate
    g_m (Eq. 5–6).  Eq. 6 has no temperature and the paper's code fixes it at 1
    (``gate_temperature``), which keeps gates soft (logits in [−1, 1]); ``gate_learn_temperature``
    learns it instead, starting from ``gate_temperature``.  K shared experts map (o_module, o_general) to an action mean
    and the module's mean is their gate-weighted sum (Eq. 7).
    """

    def __init__(self, module_obs_dim: int, general_obs_dim: int, action_dim: int, cfg: PolicyConfig) -> None:
        super().__init__()
        in_dim = module_obs_dim + general_obs_dim
        self.gate_encoder = TokenEncoder(in_dim, cfg.gate_dim, cfg.gate_layers, cfg.gate_heads, cfg.gate_ff_dim)
        self.expert_keys = nn.Parameter(torch.randn(cfg.num_experts, cfg.gate_dim))
        log_scale = torch.tensor(math.log(1.0 / cfg.gate_temperature))
        if cfg.gate_learn_temperature:
            self.log_gate_scale = nn.Parameter(log_scale)
        else:
            self.register_buffer("log_gate_scale", log_scale)
        self.experts = StackedExperts(cfg.num_experts, in_dim, cfg.expert_hidden, action_dim)

    def gate_scale(self) -> torch.Tensor:
        """Inverse softmax temperature; capped at 100 (as CLIP does) so logits cannot blow up."""
        return self.log_gate_scale.exp().clamp(max=100.0)

    def forward(self, tokens: torch.Tensor, general: torch.Tensor, mask: torch.Tensor) -> ActorOutput:
        queries = self.gate_encoder(tokens, general, mask)
        similarity = F.normalize(queries, dim=-1) @ F.normalize(self.expert_keys, dim=-1).T
        gates = torch.softmax(self.gate_scale() * similarity, dim=-1)
        expert_means = self.experts(module_inputs(tokens, general))  # [B, M, K, A]
        mean = torch.einsum("bmk,bmka->bma", gates, expert_means)
        return ActorOutput(mean * mask.unsqueeze(-1).to(mean.dtype), gates, queries)


class TransformerActor(nn.Module):
    """Body-Transformer-like baseline: an encoder over module tokens, one action head per token.

    Attention is over all real modules (no morphology-graph mask as in Body Transformer): the
    paper calls its baseline only "similar to Body-Transformer", and modules here carry no fixed
    place in a graph because their order is randomized.
    """

    def __init__(self, module_obs_dim: int, general_obs_dim: int, action_dim: int, cfg: PolicyConfig) -> None:
        super().__init__()
        self.encoder = TokenEncoder(
            module_obs_dim + general_obs_dim,
            cfg.transformer_dim,
            cfg.transformer_layers,
            cfg.transformer_heads,
            cfg.transformer_ff_dim,
        )
        self.head = nn.Linear(cfg.transformer_dim, action_dim)

    def forward(self, tokens: torch.Tensor, general: torch.Tensor, mask: torch.Tensor) -> ActorOutput:
        mean = self.head(self.encoder(tokens, general, mask))
        return ActorOutput(mean * mask.unsqueeze(-1).to(mean.dtype))


class JointMLPActor(nn.Module):
    """Padding-based baseline: an MLP from the padded joint observation to padded actions."""

    def __init__(
        self, module_obs_dim: int, general_obs_dim: int, action_dim: int, max_modules: int, cfg: PolicyConfig
    ) -> None:
        super().__init__()
        self.max_modules = max_modules
        self.action_dim = action_dim
        self.net = mlp(general_obs_dim + module_obs_dim * max_modules, cfg.mlp_hidden, action_dim * max_modules)

    def forward(self, tokens: torch.Tensor, general: torch.Tensor, mask: torch.Tensor) -> ActorOutput:
        mean = self.net(joint_observation(tokens, general, mask)).view(-1, self.max_modules, self.action_dim)
        return ActorOutput(mean * mask.unsqueeze(-1).to(mean.dtype))


class AttentionCritic(nn.Module):
    """Value of a state from module tokens: an encoder, a mean over real modules, an MLP head."""

    def __init__(self, module_obs_dim: int, general_obs_dim: int, critic_obs_dim: int, cfg: PolicyConfig) -> None:
        super().__init__()
        self.encoder = TokenEncoder(
            module_obs_dim + general_obs_dim, cfg.critic_dim, cfg.critic_layers, cfg.critic_heads, cfg.critic_ff_dim
        )
        self.head = mlp(cfg.critic_dim + general_obs_dim + critic_obs_dim, cfg.critic_hidden, 1)

    def forward(
        self, tokens: torch.Tensor, general: torch.Tensor, mask: torch.Tensor, critic_obs: torch.Tensor | None
    ) -> torch.Tensor:
        pooled = masked_mean(self.encoder(tokens, general, mask), mask)
        extra = [critic_obs] if critic_obs is not None else []
        return self.head(torch.cat([pooled, general, *extra], dim=-1)).squeeze(-1)


class MLPCritic(nn.Module):
    """Value of a state from the padded joint observation (and the privileged critic obs, if any)."""

    def __init__(
        self, module_obs_dim: int, general_obs_dim: int, critic_obs_dim: int, max_modules: int, cfg: PolicyConfig
    ) -> None:
        super().__init__()
        self.net = mlp(general_obs_dim + module_obs_dim * max_modules + critic_obs_dim, cfg.critic_hidden, 1)

    def forward(
        self, tokens: torch.Tensor, general: torch.Tensor, mask: torch.Tensor, critic_obs: torch.Tensor | None
    ) -> torch.Tensor:
        extra = [critic_obs] if critic_obs is not None else []
        return self.net(torch.cat([joint_observation(tokens, general, mask), *extra], dim=-1)).squeeze(-1)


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
    """An actor, a critic and a learned log-std: a Gaussian policy over the real modules' actions."""

    def __init__(self, kind: str, actor: nn.Module, critic: nn.Module, action_dim: int, init_noise_std: float) -> None:
        super().__init__()
        self.kind = kind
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

    def act_inference(self, obs: Any) -> torch.Tensor:
        """Deterministic actions (the mean), for evaluation and deployment."""
        return self.actor(obs.tokens, obs.general, obs.mask).mean

    def evaluate(self, obs: Any, actions: torch.Tensor) -> PolicyEvaluation:
        out = self.actor(obs.tokens, obs.general, obs.mask)
        return PolicyEvaluation(
            log_prob=self.log_prob(out.mean, actions, obs.mask),
            entropy=self.entropy(obs.mask),
            value=self.critic(obs.tokens, obs.general, obs.mask, obs.critic),
            mean=out.mean,
            gates=out.gates,
        )


def build_actor_critic(
    cfg: PolicyConfig,
    *,
    max_modules: int,
    module_obs_dim: int = 33,
    general_obs_dim: int = 12,
    action_dim: int = 9,
    critic_obs_dim: int = 0,
) -> ActorCritic:
    """The actor-critic ``cfg.kind`` names, for observations and actions of these sizes."""
    dims = (module_obs_dim, general_obs_dim)
    actor: nn.Module
    critic: nn.Module
    if cfg.kind == "m2oe":
        actor = M2oEActor(*dims, action_dim, cfg)
        critic = AttentionCritic(*dims, critic_obs_dim, cfg)
    elif cfg.kind == "transformer":
        actor = TransformerActor(*dims, action_dim, cfg)
        critic = AttentionCritic(*dims, critic_obs_dim, cfg)
    elif cfg.kind == "jointmlp":
        actor = JointMLPActor(*dims, action_dim, max_modules, cfg)
        critic = MLPCritic(*dims, critic_obs_dim, max_modules, cfg)
    else:  # PolicyConfig validates kind; this guards hand-built configs
        raise ValueError(f"policy kind {cfg.kind!r} is unknown; expected 'm2oe', 'jointmlp' or 'transformer'")
    return ActorCritic(cfg.kind, actor, critic, action_dim, cfg.init_noise_std)
