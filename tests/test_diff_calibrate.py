"""Calibration through the differentiable simulator recovers wheel friction and a body mass.

Measured (horizon 10 × 20 ms, from mu 0.6 / +30 % mass, and from mu 1.4 / -25 % mass): the error
falls by about ten orders of magnitude within 12 rollouts and both parameters come back within
0.001 %; the tolerance is 0.5 %.
"""

from __future__ import annotations

import json

import pytest

from m2oe.backends.newton.calibration import Physical, calibrate
from m2oe.backends.newton.diff import DiffRollout
from m2oe.cli import main
from m2oe.morph import MINIMAL

pytestmark = [pytest.mark.slow, pytest.mark.sim]

RTOL = 0.005
BODY = MINIMAL.modules[0].base_body


@pytest.fixture(scope="module")
def sim() -> DiffRollout:
    return DiffRollout(MINIMAL, horizon=10)


@pytest.mark.parametrize("initial", [Physical(0.6, 13.78), Physical(1.4, 7.95)], ids=["low-mu-heavy", "high-mu-light"])
def test_recovers_friction_and_mass(sim: DiffRollout, initial: Physical) -> None:
    truth = Physical(1.0, 10.6)
    result = calibrate(sim, truth, initial, BODY, evaluations=12)
    assert min(result.losses) < 1e-3 * result.losses[0], (
        f"trajectory error only fell {result.losses[0]:.3g} -> {min(result.losses):.3g}"
    )
    for name, error in result.relative_error.items():
        assert error < RTOL, f"{name}: recovered {getattr(result.estimate, name):.4f}, truth {getattr(truth, name):.4f}"


def test_unknown_body_names_the_choices(sim: DiffRollout) -> None:
    with pytest.raises(ValueError, match="body '/Minimal/nope' is not in the model"):
        calibrate(sim, Physical(1.0, 10.6), Physical(0.6, 13.78), "/Minimal/nope")


def test_bad_parameter_is_named() -> None:
    with pytest.raises(ValueError, match=r"wheel_friction -1.0: expected a number in \(0, 10\]"):
        Physical(-1.0, 10.0)


def test_cli_writes_the_result(tmp_path, capsys) -> None:
    out = tmp_path / "calibration.json"
    assert main(["calibrate", "--horizon", "3", "--evaluations", "2", "--out", str(out)]) == 0
    result = json.loads(out.read_text())
    # L-BFGS's strong-Wolfe line search may overrun its evaluation budget by its last search
    assert result["body"] == BODY and 2 <= len(result["losses"]) <= 4
    said = capsys.readouterr()
    assert "relative error" in said.out
    # the silent phases say what they do, on stderr, as eval and play do
    assert "m2oe: building the differentiable scene; compiling simulator kernels" in said.err
    assert f"m2oe: fitting wheel friction and the mass of {BODY}: about 2 rollouts" in said.err
