"""Gradients of a differentiable Minimal rollout against central finite differences, through
ground contact, on the CPU.

The rollout starts from a state settled while driving (wheels at 2 rad/s, the limb end sliding), so
every contact is in a smooth regime: rolling wheels in the viscous friction branch, the limb end in
the Coulomb branch.  Measured agreement over 0.1 s (50 Featherstone steps of 2 ms) is 0.4–3.2 %
on the pairs below; the tolerance is 5 %.  docs/differentiable.md gives longer horizons.
"""

from __future__ import annotations

import pytest
import torch

from m2oe.backends.newton.diff import DiffRollout
from m2oe.morph import MINIMAL

HORIZON = 5
RTOL = 0.05
FD_EPS = {"actions": 0.03, "joint_qd0": 0.03, "body_mass": 0.1}


@pytest.fixture(scope="module")
def setup() -> tuple[DiffRollout, dict[str, torch.Tensor]]:
    sim = DiffRollout(MINIMAL, dt=2e-3, substeps=10, horizon=HORIZON)
    actions = sim.default_actions()
    actions[:, 0, 7:] = 2.0
    q, qd = sim.default_joint_q(), sim.default_joint_qd()
    with torch.no_grad():
        for _ in range(4):  # 0.4 s: settle onto the ground and get rolling
            tr = sim(actions, q, qd)
            q, qd = tr.joint_q[-1].clone(), tr.joint_qd[-1].clone()
    return sim, {"actions": actions, "joint_q0": q, "joint_qd0": qd, "body_mass": sim.default_parameters()["body_mass"]}


def _measures(sim: DiffRollout, inputs: dict[str, torch.Tensor]) -> torch.Tensor:
    tr = sim(**inputs)
    return torch.stack([tr.ee_pos[-1, 0, 0], tr.root_pos[-1, 0] - tr.root_pos[0, 0]])


WHEEL_RIGHT_DOF = 14  # the generalized velocity of wheel_right_joint (6 root DoFs, 7 arm joints, 2 wheels)
CASES = [
    ("joint_qd0", (0,)),  # root forward velocity
    ("joint_qd0", (WHEEL_RIGHT_DOF,)),
    ("actions", (2, 0, 7)),  # a left-wheel velocity target mid-horizon
    ("actions", (0, 0, 3)),  # an elbow position target at the start
    ("body_mass", (0,)),  # the wheel-module body
    ("body_mass", (7,)),  # the limb end
]


@pytest.mark.parametrize("name,index", CASES, ids=[f"{n}{list(i)}" for n, i in CASES])
def test_gradient_matches_central_differences(setup, name: str, index: tuple[int, ...]) -> None:
    sim, base = setup
    analytic = []
    for k in range(2):  # end-effector x, root displacement x
        inputs = {n: v.clone() for n, v in base.items()}
        inputs[name].requires_grad_(True)
        _measures(sim, inputs)[k].backward()
        analytic.append(float(inputs[name].grad[index]))
    eps = FD_EPS[name]
    with torch.no_grad():
        plus = {n: v.clone() for n, v in base.items()}
        minus = {n: v.clone() for n, v in base.items()}
        plus[name][index] += eps
        minus[name][index] -= eps
        numeric = ((_measures(sim, plus) - _measures(sim, minus)) / (2 * eps)).tolist()
    for what, a, n in zip(("end-effector x", "root displacement x"), analytic, numeric):
        assert a == pytest.approx(n, rel=RTOL), f"d {what} / d {name}{list(index)}: analytic {a:.4g}, central FD {n:.4g}"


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
