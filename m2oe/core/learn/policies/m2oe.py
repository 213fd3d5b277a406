"""M2oE (Sec. III-B): a Transformer gate over module tokens and K shared experts."""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch
import torch.nn.functional as F
from torch import nn

from m2oe.core.learn.policies.blocks import ActorOutput, AttentionCritic, TokenEncoder, module_inputs
from m2oe.core.learn.policies.config import AttentionCriticConfig, divides, layer_sizes
from m2oe.core.learn.policies.spec import PolicySpec
from m2oe.core.validation import check, positive, positive_int


@dataclass
class M2oEConfig(AttentionCriticConfig):
    """M2oE (Sec. III-B): a ``gate_layers``-layer Transformer gate of width ``gate_dim`` and
    ``num_experts`` shared expert MLPs of ``expert_hidden``; K = 6 as the paper, about 100k actor
    parameters for three modules.  The gate's softmax temperature is ``gate_temperature`` (the
    paper's code: 1); ``gate_learn_temperature`` learns it from there: Eq. 6 softmaxes cosine
    similarities in [-1, 1] unscaled, so no gate can exceed e² times another, and a learned scale
    (as in CLIP) lets the gate sharpen when that helps."""

    kind: str = "m2oe"
    num_experts: int = 6
    expert_hidden: tuple[int, ...] = (64, 64)
    gate_dim: int = 64
    gate_layers: int = 1
    gate_heads: int = 4
    gate_ff_dim: int = 256
    gate_temperature: float = 1.0
    gate_learn_temperature: bool = False

    def __post_init__(self) -> None:
        super().__post_init__()
        o = "M2oEConfig"
        self.expert_hidden = layer_sizes(o, "expert_hidden", self.expert_hidden)
        for name in ("num_experts", "gate_dim", "gate_layers", "gate_heads", "gate_ff_dim"):
            positive_int(o, name, getattr(self, name))
        divides(o, "gate_dim", self.gate_dim, "gate_heads", self.gate_heads)
        positive(o, "gate_temperature", self.gate_temperature)
        learn = self.gate_learn_temperature
        check(o, "gate_learn_temperature", learn, isinstance(learn, bool), "True or False")


class StackedExperts(nn.Module):
    """K expert MLPs (Linear → LayerNorm → ELU …) and their gate-weighted sum (Eq. 7).

    Weights are stacked ``[K, in, out]`` (one parameter per layer for all experts).  The forward
    pass runs one expert at a time and adds its gated output to the sum: each expert's
    activations (``[N, width]``, under a megabyte for a CPU minibatch) stay in the cache, each
    LayerNorm applies its own affine in the same kernel, and the ``[N, K, out]`` tensor of every
    expert's output is never built.  Measured on the 2-core CPU, a 1152-sample minibatch of three
    module slots, forward and backward: 25 % less time than all experts at once in an
    expert-major layout (one GEMM, then ``baddbmm`` and ``addcmul`` on ``[K, N, width]``), which
    spends its time moving activations six times the cache's size through memory.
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

    def expert(self, k: int, x: torch.Tensor) -> torch.Tensor:
        """Expert ``k``'s output for ``x`` ``[N, in]``, ``[N, out]``."""
        h = torch.addmm(self.biases[0][k], x, self.weights[0][k])
        for layer in range(1, len(self.weights)):
            norm = F.layer_norm(h, h.shape[-1:], self.norm_weights[layer - 1][k], self.norm_biases[layer - 1][k])
            h = torch.addmm(self.biases[layer][k], F.elu(norm), self.weights[layer][k])
        return h

    def forward(self, x: torch.Tensor, gates: torch.Tensor) -> torch.Tensor:
        """``Σ_k gates[..., k] · expert_k(x)`` for ``x`` ``[..., in]`` and ``gates`` ``[..., K]``: ``[..., out]``."""
        lead, flat, flat_gates = x.shape[:-1], x.reshape(-1, x.shape[-1]), gates.reshape(-1, gates.shape[-1])
        mixture = sum(flat_gates[:, k : k + 1] * self.expert(k, flat) for k in range(flat_gates.shape[-1]))
        return mixture.view(*lead, -1)


class M2oEActor(nn.Module):
    """Modular Mixture of Experts (Eq. 4–7).

    A Transformer gate gives each module a context-aware feature h_m; the cosine similarity of h_m
    with K learnable expert keys, divided by a temperature, softmaxed over experts, gives the gate
    g_m (Eq. 5–6).  Eq. 6 has no temperature and the paper's code fixes it at 1
    (``gate_temperature``), which keeps gates soft (logits in [−1, 1]); ``gate_learn_temperature``
    learns it instead, starting from ``gate_temperature``.  K shared experts map (o_module, o_general) to an action mean
    and the module's mean is their gate-weighted sum (Eq. 7).
    """

    def __init__(self, module_obs_dim: int, general_obs_dim: int, action_dim: int, cfg: M2oEConfig) -> None:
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
        mean = self.experts(module_inputs(tokens, general), gates)  # [B, M, A]
        return ActorOutput(mean * mask.unsqueeze(-1).to(mean.dtype), gates, queries)


SPEC = PolicySpec("m2oe", actor=M2oEActor, critic=AttentionCritic, config=M2oEConfig, has_gates=True)
