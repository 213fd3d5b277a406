"""The Body-Transformer-like baseline: an encoder over module tokens, one action head per token."""

from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import nn

from m2oe.core.learn.policies.blocks import ActorOutput, AttentionCritic, TokenEncoder
from m2oe.core.learn.policies.config import AttentionCriticConfig, divides
from m2oe.core.learn.policies.spec import PolicySpec
from m2oe.core.validation import positive_int


@dataclass
class TransformerConfig(AttentionCriticConfig):
    """An encoder of ``transformer_layers`` layers of width ``transformer_dim`` over module tokens
    and a per-token action head; about 100k actor parameters, as the paper sizes its baselines."""

    kind: str = "transformer"
    transformer_dim: int = 64
    transformer_layers: int = 3
    transformer_heads: int = 4
    transformer_ff_dim: int = 128

    def __post_init__(self) -> None:
        super().__post_init__()
        o = "TransformerConfig"
        for name in ("transformer_dim", "transformer_layers", "transformer_heads", "transformer_ff_dim"):
            positive_int(o, name, getattr(self, name))
        divides(o, "transformer_dim", self.transformer_dim, "transformer_heads", self.transformer_heads)


class TransformerActor(nn.Module):
    """Body-Transformer-like baseline: an encoder over module tokens, one action head per token.

    Attention is over all real modules (no morphology-graph mask as in Body Transformer): the
    paper calls its baseline only "similar to Body-Transformer", and modules here carry no fixed
    place in a graph because their order is randomized.
    """

    def __init__(self, module_obs_dim: int, general_obs_dim: int, action_dim: int, cfg: TransformerConfig) -> None:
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


SPEC = PolicySpec("transformer", actor=TransformerActor, critic=AttentionCritic, config=TransformerConfig)
