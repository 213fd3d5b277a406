"""The actor-critics of the paper: M2oE (Sec. III-B) and the JointMLP and Transformer baselines,
one file per kind and one registry, :data:`POLICIES`.

Every actor has one interface: module tokens ``[B, M, 33]``, general obs ``[B, 12]`` and the module
mask ``[B, M]`` (True = real module) in, a per-module action mean ``[B, M, 9]`` out (zeros on
padded modules).  Nothing a padded module holds can reach a real module's output: attention never
uses padded keys and the JointMLP sees padded tokens as zeros.  The token models use no positional
encoding, so they are permutation-equivariant over modules; the env randomizes module order in
training so that modules are "treated independently without fixed positional binding".

Exploration noise is one learned log-std per action dimension, shared by all modules (modules are
interchangeable, so a per-slot std would be meaningless under random module order).

A new kind is one file defining its actor (and critic, unless it reuses one of
:mod:`.blocks`) and a ``SPEC = PolicySpec(...)``, plus its line in :data:`POLICIES`.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from torch import nn

from m2oe.core.learn.policies import jointmlp, m2oe, transformer
from m2oe.core.learn.policies.actor_critic import ActorCritic, PolicyEvaluation, gate_entropy, load_balancing_loss
from m2oe.core.learn.policies.blocks import ActorOutput
from m2oe.core.learn.policies.spec import PolicySpec

if TYPE_CHECKING:
    from m2oe.core.learn.config import PolicyConfig

POLICIES: dict[str, PolicySpec] = {
    "m2oe": m2oe.SPEC,
    "jointmlp": jointmlp.SPEC,
    "transformer": transformer.SPEC,
}
"""Every policy kind by name, in the order ``--policy`` lists them."""

__all__ = [
    "POLICIES",
    "ActorCritic",
    "ActorOutput",
    "PolicyEvaluation",
    "PolicySpec",
    "build_actor_critic",
    "gate_entropy",
    "load_balancing_loss",
    "policy_spec",
]


def policy_spec(kind: str) -> PolicySpec:
    """The registered kind ``kind``; an unknown one is a ``ValueError`` listing the known ones."""
    if kind not in POLICIES:
        raise ValueError(f"policy kind {kind!r} is unknown; expected one of {list(POLICIES)}")
    return POLICIES[kind]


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
    spec = policy_spec(cfg.kind)
    fixed = (max_modules,) if spec.fixed_module_count else ()
    actor: nn.Module = spec.actor(module_obs_dim, general_obs_dim, action_dim, *fixed, cfg)
    critic: nn.Module = spec.critic(module_obs_dim, general_obs_dim, critic_obs_dim, *fixed, cfg)
    return ActorCritic(cfg.kind, actor, critic, action_dim, cfg.init_noise_std, per_block=not spec.fixed_module_count)
