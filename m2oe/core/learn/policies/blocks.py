"""Building blocks every policy kind shares: MLPs, the token encoder, module inputs, the actor
output and the two critics (attention over tokens, or an MLP over the padded joint observation)."""

from __future__ import annotations

from dataclasses import dataclass

import torch
import torch.nn.functional as F
from torch import nn

from m2oe.core.learn.policies.config import AttentionCriticConfig, PolicyConfig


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


def _encoder_layer(layer: nn.TransformerEncoderLayer, x: torch.Tensor, padded: torch.Tensor) -> torch.Tensor:
    """``layer``'s pre-LayerNorm forward pass (no dropout), with attention over the few module tokens
    written as broadcast products instead of PyTorch's scaled-dot-product kernel.

    That kernel is built for long sequences; over 1–8 tokens its per-call cost dominates: on the
    2-core CPU a 1152-sample minibatch of 3 tokens took 21 % less time forward and backward this way
    (the same numbers to 5e-7).  ``padded`` ``[B, L]`` masks keys.
    """
    attn = layer.self_attn
    b, length, dim = x.shape
    heads = attn.num_heads
    q, k, v = F.linear(layer.norm1(x), attn.in_proj_weight, attn.in_proj_bias).view(b, length, 3, heads, -1).unbind(2)
    scores = (q.unsqueeze(2) * k.unsqueeze(1)).sum(-1) * (dim // heads) ** -0.5  # [B, query, key, head]
    weights = scores.masked_fill(padded[:, None, :, None], float("-inf")).softmax(2)
    mixed = (weights.unsqueeze(-1) * v.unsqueeze(1)).sum(2).reshape(b, length, dim)
    x = x + attn.out_proj(mixed)
    return x + layer.linear2(F.gelu(layer.linear1(layer.norm2(x))))


class TokenEncoder(nn.Module):
    """Encoder-only Transformer over module tokens (module obs ⊕ general obs, projected).

    Pre-LayerNorm layers without dropout (dropout only adds noise to an RL loss).  Padded modules
    are masked out as attention keys; their own outputs are meaningless and callers mask them.
    The layers are PyTorch's (their parameters, their checkpoints); :func:`_encoder_layer` runs them.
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
        for layer in self.encoder.layers:
            x = _encoder_layer(layer, x, ~mask)
        return self.encoder.norm(x)


@dataclass
class ActorOutput:
    """An actor's forward pass.  ``gates`` ``[B, M, K]`` and ``queries`` ``[B, M, D]`` (the gate's
    query features h_m, for the expert heatmap and t-SNE) exist for M2oE only."""

    mean: torch.Tensor
    gates: torch.Tensor | None = None
    queries: torch.Tensor | None = None


class AttentionCritic(nn.Module):
    """Value of a state from module tokens: an encoder, a mean over real modules, an MLP head."""

    def __init__(
        self, module_obs_dim: int, general_obs_dim: int, critic_obs_dim: int, cfg: AttentionCriticConfig
    ) -> None:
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
