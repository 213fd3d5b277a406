"""What a policy kind is: its actor, its critic and what it can do, declared once beside its code."""

from __future__ import annotations

from dataclasses import dataclass

from torch import nn

from m2oe.core.learn.policies.config import PolicyConfig


@dataclass(frozen=True)
class PolicySpec:
    """One policy kind.  Every actor takes ``(module_obs_dim, general_obs_dim, action_dim, cfg)``
    and every critic ``(module_obs_dim, general_obs_dim, critic_obs_dim, cfg)``, each with
    ``max_modules`` before ``cfg`` when ``fixed_module_count``; ``cfg`` is an instance of ``config``,
    the kind's own :class:`~m2oe.core.learn.policies.config.PolicyConfig` subclass.

    * ``has_gates``: the actor's output carries gates and gate queries (the load-balancing loss,
      gate statistics, the expert heatmap and t-SNE need them);
    * ``fixed_module_count``: the networks are built for ``max_modules`` modules and cannot drive
      more (observations are padded to that count);
    * ``exportable``: the actor traces to ONNX.
    """

    kind: str
    actor: type[nn.Module]
    critic: type[nn.Module]
    config: type[PolicyConfig]
    has_gates: bool = False
    fixed_module_count: bool = False
    exportable: bool = True
