"""The Body-Transformer-like baseline: an encoder over module tokens, one action head per token."""

from __future__ import annotations

from typing import TYPE_CHECKING

import torch
from torch import nn

from m2oe.core.learn.policies.blocks import ActorOutput, AttentionCritic, TokenEncoder
from m2oe.core.learn.policies.spec import PolicySpec

if TYPE_CHECKING:
    from m2oe.core.learn.config import PolicyConfig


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


SPEC = PolicySpec("transformer", actor=TransformerActor, critic=AttentionCritic)
