"""The trajectory-optimization example drives Minimal towards a target displacement.

Measured (horizon 15 × 20 ms, target 0.2 m ahead and 0.05 m left, 12 Adam steps of 0.1): the loss
falls from 4.1e-2 to 9.3e-4 m² and the root stops 1.4 cm from the target; the test asks for
a tenfold fall of the loss and a 5 cm miss.
"""

from __future__ import annotations

import importlib.util
from pathlib import Path

import pytest
import torch

from m2oe.backends.newton.diff import DiffRollout
from m2oe.morph import MINIMAL

pytestmark = [pytest.mark.slow, pytest.mark.sim]

EXAMPLE = Path(__file__).resolve().parents[1] / "examples" / "trajectory_optimization.py"


def _example():
    spec = importlib.util.spec_from_file_location("trajectory_optimization", EXAMPLE)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_optimized_commands_reach_the_target() -> None:
    example = _example()
    sim = DiffRollout(MINIMAL, horizon=15)
    target = torch.tensor([0.2, 0.05])
    losses, actions = example.optimize(sim, target, iterations=12, lr=0.1)
    assert min(losses) < 0.1 * losses[0], f"loss only fell {losses[0]:.3g} -> {min(losses):.3g}"
    q0, qd0 = example.settle(sim)
    with torch.no_grad():
        tr = sim(actions, q0, qd0)
    miss = float((tr.root_pos[-1, :2] - tr.root_pos[0, :2] - target).norm())
    assert miss < 0.05, f"the root ended {miss:.3f} m from the target"
