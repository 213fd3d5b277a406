"""The padding-based baseline: MLPs over the joint observation padded to ``M_max`` modules, so a
trained JointMLP drives at most the module count it was built for."""

from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import nn

from m2oe.core.learn.policies.blocks import ActorOutput, MLPCritic, joint_observation, mlp
from m2oe.core.learn.policies.config import PolicyConfig, layer_sizes
from m2oe.core.learn.policies.spec import PolicySpec


@dataclass
class JointMLPConfig(PolicyConfig):
    """An MLP of ``mlp_hidden`` over the padded joint observation (about 100k actor parameters for
    three modules); its critic is an MLP of ``critic_hidden`` over the same input."""

    kind: str = "jointmlp"
    mlp_hidden: tuple[int, ...] = (256, 256)

    def __post_init__(self) -> None:
        super().__post_init__()
        self.mlp_hidden = layer_sizes("JointMLPConfig", "mlp_hidden", self.mlp_hidden)


class JointMLPActor(nn.Module):
    """Padding-based baseline: an MLP from the padded joint observation to padded actions."""

    def __init__(
        self, module_obs_dim: int, general_obs_dim: int, action_dim: int, max_modules: int, cfg: JointMLPConfig
    ) -> None:
        super().__init__()
        self.max_modules = max_modules
        self.action_dim = action_dim
        self.net = mlp(general_obs_dim + module_obs_dim * max_modules, cfg.mlp_hidden, action_dim * max_modules)

    def forward(self, tokens: torch.Tensor, general: torch.Tensor, mask: torch.Tensor) -> ActorOutput:
        mean = self.net(joint_observation(tokens, general, mask)).view(-1, self.max_modules, self.action_dim)
        return ActorOutput(mean * mask.unsqueeze(-1).to(mean.dtype))


SPEC = PolicySpec("jointmlp", actor=JointMLPActor, critic=MLPCritic, config=JointMLPConfig, fixed_module_count=True)
