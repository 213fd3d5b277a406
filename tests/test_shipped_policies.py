"""The policies shipped in ``assets/policies/`` work on a fresh clone with no training: each loads as
its kind with its task and morphologies, and the M2oE policy drives every preset forward near the
paper's evaluation command on Newton (``docs/results.md`` has how they were trained)."""

from __future__ import annotations

from pathlib import Path

import pytest
import torch

from m2oe.core.eval.evaluation import EvalProtocol, build_evaluation_env, evaluate
from m2oe.core.eval.inference import load_trained_policy
from m2oe.morph.distribution import HELD_OUT
from m2oe.morph.tree import canonical, parse

pytestmark = [pytest.mark.slow, pytest.mark.sim]

POLICIES = Path(__file__).resolve().parents[1] / "assets" / "policies"
PRESETS = ["minimal", "dragon", "tricycle"]
# Mean |v_x − 0.8| over 2 worlds × 300 steps (6 s from standing, the start-up included) measured
# for the shipped M2oE policy on Newton, and the margin this test allows above it.
MEASURED_LIN = {"minimal": 0.125, "dragon": 0.083, "tricycle": 0.125}
MARGIN = 0.05  # the target band of the speed-tracking goal


@pytest.mark.parametrize("kind", ["m2oe", "transformer", "jointmlp"])
def test_a_preset_trained_policy_loads_as_its_kind_with_its_task(kind: str) -> None:
    trained = load_trained_policy(POLICIES / f"{kind}.pt")
    assert trained.kind == kind and trained.morph_names == PRESETS and trained.iteration == 1900
    assert trained.task is not None and trained.task.randomization is not None  # trained with it on
    assert all(torch.isfinite(p).all() for p in trained.policy.parameters())


def test_the_shipped_m2oe_policy_drives_every_preset_forward_near_the_command() -> None:
    torch.set_num_threads(1)
    trained = load_trained_policy(POLICIES / "m2oe.pt")
    protocol = EvalProtocol(num_worlds=2, num_steps=300)
    env = build_evaluation_env(trained, protocol, None, "newton", "cpu")
    try:
        result = evaluate(env, trained, protocol)
    finally:
        env.close()
    for morph in result.morphologies:
        assert morph.falls == 0, morph
        assert morph.lin_vel_mae < MEASURED_LIN[morph.name] + MARGIN, morph


# Held-out trees of the zero-shot suite, mean |v_x − 0.8| over 2 worlds × 300 steps measured for
# the shipped procedural M2oE on the MuJoCo plugin (Newton: 0.096 and 0.093).
HELD_OUT_LIN = {"hub(arm,arm,arm>wheel[limb@180])": 0.113, "hub(arm,arm,arm,arm)": 0.095}


def test_the_procedural_m2oe_policy_records_its_distribution_and_never_trained_on_the_suite() -> None:
    trained = load_trained_policy(POLICIES / "m2oe-any.pt")
    assert trained.kind == "m2oe" and trained.iteration == 1900 and len(trained.train_morphs) == 24
    assert trained.layout.module_types == ("arm", "wheel", "limb") and trained.layout.rolling_direction
    assert trained.task.rewards["wheel_rolling"].params["mode"] == "velocity"
    assert trained.task.observations.rolling_direction
    assert not {canonical(parse(t)) for t in trained.train_morphs} & HELD_OUT


def test_the_procedural_m2oe_policy_drives_held_out_trees_forward_near_the_command() -> None:
    torch.set_num_threads(1)
    trained = load_trained_policy(POLICIES / "m2oe-any.pt")
    protocol = EvalProtocol(num_worlds=2, num_steps=300)
    env = build_evaluation_env(trained, protocol, list(HELD_OUT_LIN), "mujoco", "cpu")
    try:
        result = evaluate(env, trained, protocol)
    finally:
        env.close()
    for morph, measured in zip(result.morphologies, HELD_OUT_LIN.values()):
        assert morph.falls == 0, morph
        assert morph.lin_vel_mae < measured + MARGIN, morph
