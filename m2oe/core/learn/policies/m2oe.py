"""M2oE (Sec. III-B): a Transformer gate over module tokens and K shared experts."""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import torch
import torch.nn.functional as F
from torch import nn

from m2oe.core.learn.policies.blocks import ActorOutput, AttentionCritic, TokenEncoder, module_inputs
from m2oe.core.learn.policies.spec import PolicySpec

if TYPE_CHECKING:
    from m2oe.core.learn.config import PolicyConfig


class StackedExperts(nn.Module):
    """K expert MLPs (Linear → LayerNorm → ELU …) evaluated together for every module of a batch.

    Weights are stacked ``[K, in, out]`` so that one matrix product per layer computes all experts
    on all modules: no Python loop over experts or modules.  The first layer, whose input every
    expert shares, is one GEMM against the experts' weights side by side; the hidden activations
    then stay expert-major (``[K, N, width]``) so that each later layer is one fused ``baddbmm``
    and each LayerNorm's affine one ``addcmul``, with no layout copies in between.  (Measured on
    the 2-core CPU, a 1152-sample minibatch: 21 % less time forward and backward than one einsum
    per layer.)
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
        lead, flat = x.shape[:-1], x.reshape(-1, x.shape[-1])
        w0 = self.weights[0]
        num_experts, in_dim = w0.shape[0], w0.shape[1]
        side_by_side = w0.permute(1, 0, 2).reshape(in_dim, -1)  # [in, K·width]
        h = torch.addmm(self.biases[0].reshape(-1), flat, side_by_side)
        h = h.view(flat.shape[0], num_experts, -1).transpose(0, 1)  # [K, N, width]
        for layer in range(1, len(self.weights)):
            h = F.layer_norm(h, h.shape[-1:])
            h = torch.addcmul(self.norm_biases[layer - 1].unsqueeze(1), h, self.norm_weights[layer - 1].unsqueeze(1))
            h = torch.baddbmm(self.biases[layer].unsqueeze(1), F.elu(h), self.weights[layer])
        return h.transpose(0, 1).reshape(*lead, num_experts, -1)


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


SPEC = PolicySpec("m2oe", actor=M2oEActor, critic=AttentionCritic, has_gates=True)
