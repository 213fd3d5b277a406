"""A policy kind: one MLP shared by every module, from its own token and the general observation
to its actions, with the attention critic the token models use."""

from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import nn

from m2oe.core.learn.policies import ActorOutput, PolicySpec
from m2oe.core.learn.policies.blocks import AttentionCritic, mlp, module_inputs
from m2oe.core.learn.policies.config import AttentionCriticConfig, layer_sizes


@dataclass
class PerModuleConfig(AttentionCriticConfig):
    """The per-module MLP's widths; the attention critic's fields come with the base class."""

    kind: str = "permodule"
    hidden: tuple[int, ...] = (128, 128)

    def __post_init__(self) -> None:
        super().__post_init__()
        self.hidden = layer_sizes("PerModuleConfig", "hidden", self.hidden)


class PerModuleActor(nn.Module):
    """Each module's action mean from its token and the general observation alone, zero on padding."""

    def __init__(self, module_obs_dim: int, general_obs_dim: int, action_dim: int, cfg: PerModuleConfig) -> None:
        super().__init__()
        self.net = mlp(module_obs_dim + general_obs_dim, cfg.hidden, action_dim)

    def forward(self, tokens: torch.Tensor, general: torch.Tensor, mask: torch.Tensor) -> ActorOutput:
        mean = self.net(module_inputs(tokens, general))
        return ActorOutput(mean * mask.unsqueeze(-1).to(mean.dtype))


SPEC = PolicySpec("permodule", actor=PerModuleActor, critic=AttentionCritic, config=PerModuleConfig)
