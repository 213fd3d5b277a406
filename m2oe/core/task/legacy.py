"""The task config layouts of earlier m2oe versions, mapped to today's on load, so that committed
run directories and shipped policies (``config.json``, a policy file's ``train`` record) keep working.

Rewards were ``{"weights": {term: weight}, "lin_vel_sigma": …, …}``: one weight per Table II term
and the parameters in one flat section; terminations were flat too (``max_tilt``,
``terminate_on_base_contact``, …).  Each old field is now a parameter (or the switch) of the terms
that read it.
"""

from __future__ import annotations

from dataclasses import asdict
from typing import Any

from m2oe.core.task.rewards import TABLE_II
from m2oe.core.task.terminations import default_terminations

OLD_REWARD_PARAMS: dict[str, tuple[tuple[str, str], ...]] = {
    "lin_vel_sigma": (("track_lin_vel_xy", "sigma"),),
    "ang_vel_sigma": (("track_ang_vel_z", "sigma"),),
    "pose_scale": (("initial_pose", "scale"),),
    "pose_frees_entry_joint": (("initial_pose", "frees_entry_joint"),),
    "leg_joints": tuple(
        (t, "leg_joints") for t in ("initial_pose", "joint_acc", "joint_vel", "joint_power", "action_rate")
    ),
    "rolling_mode": (("wheel_rolling", "mode"),),
    "contact_threshold": (("undesired_contact", "threshold"),),
    "joint_power_abs": (("joint_power", "absolute"),),
}
"""Each field of the old flat rewards section: the ``(term, parameter)`` pairs it now sets."""
OLD_LEG_JOINTS = tuple(range(7))
"""The old default ``leg_joints``: the HERO ``arm``'s seven limb joints, which every limb joint
(today's default) is for ``arm`` modules."""


def _is_old_rewards(value: Any) -> bool:
    weights = value.get("weights") if isinstance(value, dict) else None
    return isinstance(weights, dict) and "func" not in weights


def reward_terms_from_old_layout(value: Any) -> Any:
    """``value`` as today's ``{name: term fields}`` if it is the old rewards layout (Table II's terms,
    the old weights and parameters over the defaults), else unchanged."""
    if not _is_old_rewards(value):
        return value
    known = ["weights", *OLD_REWARD_PARAMS]
    unknown = sorted(map(str, set(value) - set(known)))
    if unknown:
        raise ValueError(f"the old rewards layout has no field(s) {unknown}; it has {known}")
    weights = value["weights"]
    unknown = sorted(map(str, set(weights) - set(TABLE_II)))
    if unknown:
        raise ValueError(f"the old rewards layout has no weight(s) {unknown}; its terms are {list(TABLE_II)}")
    terms: dict[str, dict[str, Any]] = {
        name: {"func": f"m2oe.core.task.rewards:{name}", "weight": weights.get(name, weight), "params": {}}
        for name, weight in TABLE_II.items()
    }
    for old, targets in OLD_REWARD_PARAMS.items():
        if old in value:
            for term, param in targets:
                terms[term]["params"][param] = value[old]
    if list(value.get("leg_joints", ())) == list(OLD_LEG_JOINTS):  # the old default: today's (None)
        for term, param in OLD_REWARD_PARAMS["leg_joints"]:
            terms[term]["params"].pop(param)
    return terms


OLD_TERMINATIONS: dict[str, tuple[str, str]] = {
    "terminate_on_base_contact": ("base_contact", "enabled"),
    "base_contact_force": ("base_contact", "force"),
    "max_tilt": ("fall", "max_tilt"),
    "min_height_fraction": ("fall", "min_height_fraction"),
    "terminate_on_undesired_contact": ("undesired_contact", "enabled"),
    "undesired_contact_force": ("undesired_contact", "force"),
}
"""Each field of the old flat terminations section: the ``(term, parameter or 'enabled')`` it sets."""


def terminations_from_old_layout(value: Any) -> Any:
    """``value`` as today's ``{"episode_length_s", "terms"}`` if it is a dict of the old flat
    terminations layout (the old fields over the default terms), else unchanged."""
    if not isinstance(value, dict) or "terms" in value or not set(value) & set(OLD_TERMINATIONS):
        return value
    terms = {name: asdict(term) for name, term in default_terminations().items()}
    rest = {}
    for key, setting in value.items():
        if key in OLD_TERMINATIONS:
            term, name = OLD_TERMINATIONS[key]
            (terms[term] if name == "enabled" else terms[term]["params"])[name] = setting
        else:
            rest[key] = setting
    return {**rest, "terms": terms}
