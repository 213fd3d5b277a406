"""The shipped M2oE policy holds the speeds it was measured at: commanded 0.4, 0.8 and 1.2 m/s on
the plugin, every preset's steady v_x (the mean over the last 5 s of 2 worlds × 400 steps from
standing, deterministic actions, the evaluation protocol) stays within ``MARGIN`` of the value
measured for it, and nothing falls.  A policy, a physics or a protocol change that brings the speed
pull back fails here.  The plugin, not Newton, because its three rollouts take seconds; the
Newton numbers at the paper's size are in ``docs/results.md``."""

from pathlib import Path

import pytest
import torch

from m2oe.core.eval.evaluation import EvalProtocol, evaluation_scene
from m2oe.core.eval.inference import load_trained_policy
from m2oe.core.eval.sweep import SweepCommand, run_sweep
from m2oe.core.task.config import FixedCommand

pytestmark = [pytest.mark.slow, pytest.mark.sim]

POLICY = Path(__file__).resolve().parents[3] / "assets" / "policies" / "m2oe.pt"
# command (m/s): steady v_x of Minimal, Dragon, Tricycle, measured on the plugin at this test's size
MEASURED_STEADY_V_X = {
    0.4: {"minimal": 0.419, "dragon": 0.390, "tricycle": 0.463},
    0.8: {"minimal": 0.804, "dragon": 0.781, "tricycle": 0.864},
    1.2: {"minimal": 1.184, "dragon": 1.162, "tricycle": 1.078},
}
MARGIN = 0.05  # m/s: the target band of the speed-tracking goal


def test_the_shipped_m2oe_policy_drives_each_command_at_its_measured_steady_speed() -> None:
    torch.set_num_threads(1)
    trained = load_trained_policy(POLICY)
    protocol = EvalProtocol(num_worlds=2, num_steps=400)
    scene = evaluation_scene([trained], protocol, None, "mujoco", "cpu")
    try:
        entries = [SweepCommand(FixedCommand(v)) for v in MEASURED_STEADY_V_X]
        results = run_sweep(scene, [trained], protocol, entries)
    finally:
        scene.close()
    for run in results:
        measured = MEASURED_STEADY_V_X[run.entry.command.v_x]
        assert all(m.falls == 0 for m in run.result.morphologies), run.result.morphologies
        for speed in run.velocities:
            assert abs(speed.steady_lin_vel_x - measured[speed.name]) < MARGIN, (run.entry.spec(), speed)
