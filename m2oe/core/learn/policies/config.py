"""What every policy kind's config has, and the attention critic's fields that the token models share.

Each kind owns a dataclass of its hyper-parameters (the paper's sizes, about 100k actor parameters
for three modules, as the defaults), a subclass of :class:`PolicyConfig` declared beside its actor.
Its ``kind`` field names it, so a saved config (``config.json``, a checkpoint's ``policy_config``)
says which dataclass reads it back (:func:`m2oe.core.learn.policies.registry.policy_config`).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any

from m2oe.core.validation import check, positive, positive_int


def layer_sizes(owner: str, name: str, value: Any) -> tuple[int, ...]:
    """A non-empty tuple of positive layer widths (a list, as read from JSON, becomes a tuple)."""
    value = tuple(value) if isinstance(value, list) else value
    ok = (
        isinstance(value, tuple)
        and len(value) >= 1
        and all(isinstance(v, int) and not isinstance(v, bool) and v >= 1 for v in value)
    )
    check(owner, name, value, ok, "a non-empty tuple of positive integers")
    return value


def divides(owner: str, dim_name: str, dim: int, heads_name: str, heads: int) -> None:
    check(owner, dim_name, dim, dim % heads == 0, f"a multiple of {heads_name} = {heads}")


@dataclass
class PolicyConfig:
    """Every kind's fields: its name, the initial action noise std (rsl_rl's 1.0) and the widths of
    its critic's MLP head.  A subclass sets ``kind``'s default to its own name and validates its own
    fields in ``__post_init__`` after calling this one."""

    kind: str = ""
    init_noise_std: float = 1.0
    critic_hidden: tuple[int, ...] = (256, 128)

    def __post_init__(self) -> None:
        o = type(self).__name__
        own = next(f.default for f in dataclasses.fields(self) if f.name == "kind")
        check(o, "kind", self.kind, self.kind == own, f"{own!r} (another kind has another config: --policy KIND)")
        positive(o, "init_noise_std", self.init_noise_std)
        self.critic_hidden = layer_sizes(o, "critic_hidden", self.critic_hidden)


@dataclass
class AttentionCriticConfig(PolicyConfig):
    """A kind whose critic is :class:`~m2oe.core.learn.policies.blocks.AttentionCritic`: an encoder
    of ``critic_layers`` layers of width ``critic_dim`` over module tokens, a masked mean over
    modules, an MLP head of ``critic_hidden``; it handles any module count, as the token actors do."""

    critic_dim: int = 64
    critic_layers: int = 1
    critic_heads: int = 4
    critic_ff_dim: int = 128

    def __post_init__(self) -> None:
        super().__post_init__()
        o = type(self).__name__
        for name in ("critic_dim", "critic_layers", "critic_heads", "critic_ff_dim"):
            positive_int(o, name, getattr(self, name))
        divides(o, "critic_dim", self.critic_dim, "critic_heads", self.critic_heads)
