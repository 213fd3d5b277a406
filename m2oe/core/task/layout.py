"""The token layout of a run: how many joint slots each module token has and which module types
its type feature names.

Every module of a run is padded to the widest module type among its morphologies (``joints``);
a module lacking a slot has it masked out of observations, actions and rewards.  The type feature
is a one-hot over the run's module types in order of first appearance; a run of one module type
has none (a one-hot over one type is a constant), so runs of ``arm`` modules keep Table I's
33-value tokens.  With ``rolling_direction`` each token also holds the direction its module's
wheels roll the robot (2 values).  The layout is recorded in checkpoints (``dims``), so a trained
policy's inputs never depend on which module types are installed where it is loaded.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Sequence

from m2oe.morph import Morphology

LAYOUT_VERSION = 2
"""The checkpoint layout written now: ``dims`` names the module types (version 1, from before
module types had their own joints, holds ``arm`` modules of 9 joints and no type feature)."""
LEGACY_MODULE_TYPES = ("arm",)


@dataclass(frozen=True)
class TokenLayout:
    module_types: tuple[str, ...]
    joints: int  # joint slots per module (the widest module type)
    rolling_direction: bool = False  # the token holds the module's rolling direction

    @property
    def type_dim(self) -> int:
        return len(self.module_types) if len(self.module_types) > 1 else 0

    @property
    def module_obs_dim(self) -> int:
        """Joint positions, velocities and last actions per slot, base and end-effector positions,
        the type feature and, if on, the rolling direction."""
        return 3 * self.joints + 6 + self.type_dim + (2 if self.rolling_direction else 0)

    def dims(self) -> dict[str, Any]:
        """What a checkpoint records of the layout, beside its other ``dims``."""
        return {
            "layout_version": LAYOUT_VERSION,
            "module_types": list(self.module_types),
            "rolling_direction": self.rolling_direction,
        }

    def check_drives(self, morphologies: Sequence[Morphology]) -> None:
        """Refuse morphologies of module types outside the layout, or of wider modules."""
        for m in morphologies:
            unknown = sorted(set(m.module_types) - set(self.module_types))
            if unknown:
                raise ValueError(
                    f"morphology {m.name!r} has module types {unknown}; the policy knows {list(self.module_types)}"
                )
            if m.joints_per_module > self.joints:
                raise ValueError(
                    f"morphology {m.name!r} has modules of {m.joints_per_module} joints; the policy drives {self.joints}"
                )


def token_layout(morphologies: Sequence[Morphology], rolling_direction: bool = False) -> TokenLayout:
    """The layout of a run of ``morphologies``."""
    types = tuple(dict.fromkeys(t for m in morphologies for t in m.module_types))
    return TokenLayout(types, max(m.joints_per_module for m in morphologies), rolling_direction)


def layout_from_dims(dims: dict[str, Any]) -> TokenLayout:
    """The layout a checkpoint's ``dims`` record, version 1 (no ``layout_version``) mapped to its
    ``arm`` modules; refused if the recorded token width disagrees."""
    version = dims.get("layout_version", 1)
    if version == 1:
        layout = TokenLayout(LEGACY_MODULE_TYPES, int(dims["action_dim"]))
    elif version == LAYOUT_VERSION:
        types = dims.get("module_types")
        if not (isinstance(types, list) and types and all(isinstance(t, str) for t in types)):
            raise ValueError(f"checkpoint dims name module types {types!r}; expected a non-empty list of names")
        rolling = dims.get("rolling_direction", False)
        if not isinstance(rolling, bool):
            raise ValueError(f"checkpoint dims give rolling_direction = {rolling!r}; expected true or false")
        layout = TokenLayout(tuple(types), int(dims["action_dim"]), rolling)
    else:
        raise ValueError(f"checkpoint layout version {version!r} is newer than this m2oe's ({LAYOUT_VERSION})")
    if layout.module_obs_dim != int(dims["module_obs_dim"]):
        raise ValueError(
            f"checkpoint dims give tokens of {dims['module_obs_dim']} values, but module types "
            f"{list(layout.module_types)} of {layout.joints} joints"
            f"{' with the rolling direction' if layout.rolling_direction else ''} make {layout.module_obs_dim}"
        )
    return layout
