"""The actor-critics of the paper: M2oE (Sec. III-B) and the JointMLP and Transformer baselines,
one file per kind, each with its own config dataclass, and one registry
(:mod:`.registry`: the built-in kinds and the entry-point group ``m2oe.policies``).

Every actor has one interface: module tokens ``[B, M, D]`` (D = the run's token width,
:mod:`m2oe.core.task.layout`; 33 for ``arm`` modules), general obs ``[B, 12]`` and the module mask
``[B, M]`` (True = real module) in, a per-module action mean ``[B, M, J]`` out (J joint slots;
zeros on padded modules, ignored on padded slots).  Nothing a padded module holds can reach a real module's output: attention never
uses padded keys and the JointMLP sees padded tokens as zeros.  The token models use no positional
encoding, so they are permutation-equivariant over modules; the env randomizes module order in
training so that modules are "treated independently without fixed positional binding".

Exploration noise is one learned log-std per action dimension, shared by all modules (modules are
interchangeable, so a per-slot std would be meaningless under random module order).

A new kind is one file defining its config (a :class:`PolicyConfig` subclass), its actor (and
critic, unless it reuses one of :mod:`.blocks`) and a ``SPEC = PolicySpec(...)``, plus its line in
:data:`POLICIES` or an entry point.
"""

from __future__ import annotations

from torch import nn

from m2oe.core.learn.policies.actor_critic import ActorCritic, PolicyEvaluation, gate_entropy, load_balancing_loss
from m2oe.core.learn.policies.blocks import ActorOutput
from m2oe.core.learn.policies.config import PolicyConfig
from m2oe.core.learn.policies.registry import (
    POLICIES,
    policy_config,
    policy_config_from_dict,
    policy_kinds,
    policy_spec,
)
from m2oe.core.learn.policies.spec import PolicySpec

__all__ = [
    "POLICIES",
    "ActorCritic",
    "ActorOutput",
    "PolicyConfig",
    "PolicyEvaluation",
    "PolicySpec",
    "build_actor_critic",
    "gate_entropy",
    "load_balancing_loss",
    "policy_config",
    "policy_config_from_dict",
    "policy_kinds",
    "policy_spec",
]


def build_actor_critic(
    cfg: PolicyConfig,
    *,
    max_modules: int,
    module_obs_dim: int = 33,
    general_obs_dim: int = 12,
    action_dim: int = 9,
    critic_obs_dim: int = 0,
) -> ActorCritic:
    """The actor-critic ``cfg.kind`` names, for observations and actions of these sizes (by
    default Table I's for ``arm`` modules)."""
    spec = policy_spec(cfg.kind)
    if not isinstance(cfg, spec.config):
        raise ValueError(f"a {cfg.kind!r} policy is built from a {spec.config.__name__}, got a {type(cfg).__name__}")
    fixed = (max_modules,) if spec.fixed_module_count else ()
    actor: nn.Module = spec.actor(module_obs_dim, general_obs_dim, action_dim, *fixed, cfg)
    critic: nn.Module = spec.critic(module_obs_dim, general_obs_dim, critic_obs_dim, *fixed, cfg)
    return ActorCritic(cfg.kind, actor, critic, action_dim, cfg.init_noise_std, per_block=not spec.fixed_module_count)
