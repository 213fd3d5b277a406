"""Gradients of a differentiable Minimal rollout against central finite differences, through
ground contact, on the CPU.

The rollout starts from a state settled while driving (wheels at 2 rad/s, the limb end sliding), so
every contact is in a smooth regime: rolling wheels in the viscous friction branch, the limb end in
the Coulomb branch.  Measured agreement over 0.1 s (50 Featherstone steps of 2 ms) is 0.0–1.5 %
on the pairs below; the tolerance is 3 %.  docs/differentiable.md gives longer horizons.
"""

from __future__ import annotations

from typing import Callable

import pytest
import torch

from m2oe.backends.base import EARTH_GRAVITY, SceneSpec, TerrainSpec
from m2oe.backends.newton.diff import DiffRollout
from m2oe.morph import MINIMAL

pytestmark = [pytest.mark.slow, pytest.mark.sim]

HORIZON = 5
RTOL = 0.03
# joint_damping: a step of 5 on the wheels' 100 N·m·s/rad, so that the end-effector's change stands
# well above float32 resolution
FD_EPS = {"actions": 0.03, "joint_qd0": 0.03, "body_mass": 0.1, "joint_damping": 5.0, "wheel_friction": 0.02}


@pytest.fixture(scope="module")
def setup() -> tuple[DiffRollout, dict[str, torch.Tensor]]:
    # Earth gravity: six times the wheel load makes every gradient, the drive damping's among them,
    # stand well above the finite differences' noise over this short horizon
    sim = DiffRollout(MINIMAL, dt=2e-3, substeps=10, horizon=HORIZON, gravity=EARTH_GRAVITY)
    actions = sim.default_actions()
    actions[:, 0, 7:] = 2.0
    q, qd = sim.default_joint_q(), sim.default_joint_qd()
    with torch.no_grad():
        for _ in range(4):  # 0.4 s: settle onto the ground and get rolling
            tr = sim(actions, q, qd)
            q, qd = tr.joint_q[-1].clone(), tr.joint_qd[-1].clone()
    params = sim.default_parameters()
    return sim, {
        "actions": actions,
        "joint_q0": q,
        "joint_qd0": qd,
        "body_mass": params["body_mass"],
        "joint_damping": params["joint_damping"],
        "wheel_friction": params["wheel_friction"],
    }


def _central_difference(
    sim: DiffRollout, base: dict[str, torch.Tensor], name: str, index: tuple[int, ...]
) -> list[float]:
    eps = FD_EPS[name]
    with torch.no_grad():
        plus = {n: v.clone() for n, v in base.items()}
        minus = {n: v.clone() for n, v in base.items()}
        plus[name][index] += eps
        minus[name][index] -= eps
        return ((_measures(sim, plus) - _measures(sim, minus)) / (2 * eps)).tolist()


def _analytic(sim: DiffRollout, base: dict[str, torch.Tensor], name: str, index: tuple[int, ...]) -> list[float]:
    grads = []
    for k in range(2):
        inputs = {n: v.clone() for n, v in base.items()}
        inputs[name].requires_grad_(True)
        _measures(sim, inputs)[k].backward()
        grads.append(float(inputs[name].grad[index]))
    return grads


def _assert_close(analytic: list[float], numeric: list[float], name: str, index: tuple[int, ...]) -> None:
    for what, a, n in zip(("end-effector x", "root displacement x"), analytic, numeric):
        assert a == pytest.approx(n, rel=RTOL), (
            f"d {what} / d {name}{list(index)}: analytic {a:.4g}, central FD {n:.4g}"
        )


def _measures(sim: DiffRollout, inputs: dict[str, torch.Tensor]) -> torch.Tensor:
    tr = sim(**inputs)
    return torch.stack([tr.ee_pos[-1, 0, 0], tr.root_pos[-1, 0] - tr.root_pos[0, 0]])


def _body(sim: DiffRollout, path: str) -> int:
    return sim.body_labels.index(path)


# id: (input, its index given the rollout); indices are looked up by label, not hard-coded
CASES: dict[str, tuple[str, Callable[[DiffRollout], tuple[int, ...]]]] = {
    "root forward velocity": ("joint_qd0", lambda sim: (int(sim.root_dofs[0]),)),
    "right wheel speed": ("joint_qd0", lambda sim: (int(sim.joint_dofs[0, 8]),)),
    "left wheel target mid-horizon": ("actions", lambda sim: (HORIZON // 2, 0, 7)),
    "elbow target at the start": ("actions", lambda sim: (0, 0, 3)),
    "wheel-module body mass": ("body_mass", lambda sim: (_body(sim, MINIMAL.modules[0].base_body),)),
    "limb end mass": ("body_mass", lambda sim: (_body(sim, MINIMAL.modules[0].ee_body),)),
    "left wheel drive damping": ("joint_damping", lambda sim: (0, 7)),
}


@pytest.mark.parametrize("case", CASES)
def test_gradient_matches_central_differences(setup, case: str) -> None:
    sim, base = setup
    name, index_of = CASES[case]
    index = index_of(sim)
    _assert_close(_analytic(sim, base, name, index), _central_difference(sim, base, name, index), name, index)


def test_wheel_friction_gradient_while_slipping(setup) -> None:
    """Rolling wheels sit in the viscous friction branch, where ``mu`` has no effect; commanded far
    faster than they can follow, they slip and the traction force is ``mu`` times the load (the
    rollout crosses from rolling into slip; measured agreement 0.3 % and 0.0 %)."""
    sim, rolling = setup
    actions = rolling["actions"].clone()
    actions[:, 0, 7:] = 12.0
    base = {**rolling, "actions": actions}
    _assert_close(
        _analytic(sim, base, "wheel_friction", (0, 0)),
        _central_difference(sim, base, "wheel_friction", (0, 0)),
        "wheel_friction",
        (0, 0),
    )


def test_stale_backward_raises(setup) -> None:
    sim, base = setup
    x = base["joint_qd0"].clone().requires_grad_(True)
    first = sim(base["actions"], base["joint_q0"], x).root_pos[-1, 0]
    sim(base["actions"], base["joint_q0"], base["joint_qd0"])
    with pytest.raises(RuntimeError, match="reused its states"):
        first.backward()


def test_bad_shape_names_the_input(setup) -> None:
    sim, _ = setup
    with pytest.raises(ValueError, match=r"actions has shape \(3, 1, 9\); expected \(5, 1, 9\)"):
        sim(torch.zeros(3, 1, 9))


def test_from_spec_builds_the_described_scene() -> None:
    spec = SceneSpec([MINIMAL], dt=2e-3, decimation=5, terrain=TerrainSpec(friction=0.8))
    sim = DiffRollout.from_spec(spec, horizon=2)
    assert (sim.dt, sim.substeps, sim.horizon) == (2e-3, 5, 2)
    assert float(sim.model.shape_material_mu.numpy()[-1]) == pytest.approx(0.8)
    assert sim().body_q.shape == (3, sim.model.body_count, 7)


def test_from_spec_names_what_does_not_fit() -> None:
    spec = SceneSpec([MINIMAL], num_worlds=4, terrain=TerrainSpec("wave"))
    with pytest.raises(ValueError, match=r"num_worlds 4 \(expected 1\); terrain kind 'wave' \(expected 'flat'\)"):
        DiffRollout.from_spec(spec, horizon=2)
