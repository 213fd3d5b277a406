"""``m2oe calibrate``: recover a module's physical parameters from a recorded trajectory with
gradients through the differentiable Newton simulator.

Why: a simulator's wheel friction and link masses are guesses; a real robot's logged motion is
not.  Here the "real" trajectory is itself simulated with the true parameters, so that recovery can
be checked.  The excitation makes both parameters visible in the motion: the wheels are commanded
to a speed the drive torque cannot reach without slipping, so the traction force is the friction
limit (``mu`` times the wheel load), and the limb swings, so the wheel-module body's mass changes
both the wheel load and how the body moves under the limb's reaction.  Parameters are optimized in
log space (they are positive and of different scales) by L-BFGS with a strong-Wolfe line search,
which needs nothing but the loss and its gradient and copes with the two parameters' coupling.
The loss is the mean squared distance between simulated and recorded body positions over every
control step.
"""

from __future__ import annotations

import argparse
import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
import torch

from m2oe.backends.base import WHEELS
from m2oe.morph import morphology_from_string

if TYPE_CHECKING:  # newton and warp load only when a calibration runs, not for ``m2oe --help``
    from m2oe.backends.newton.diff import DiffRollout

PARAMETERS = ("wheel_friction", "body_mass")


@dataclass(frozen=True)
class Physical:
    """The calibrated parameters: one Coulomb ``mu`` for every wheel, and the mass (kg) of one body."""

    wheel_friction: float
    body_mass: float

    def __post_init__(self) -> None:
        for name in PARAMETERS:
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f"{name} must be a positive number, got {value!r}")

    def as_array(self) -> np.ndarray:
        return np.array([self.wheel_friction, self.body_mass])


@dataclass
class CalibrationResult:
    """Every evaluated parameter set with its trajectory error (m²), in evaluation order."""

    truth: Physical
    initial: Physical
    body: str
    losses: list[float] = field(default_factory=list)
    estimates: list[Physical] = field(default_factory=list)

    @property
    def estimate(self) -> Physical:
        """The evaluated parameters with the lowest trajectory error."""
        return self.estimates[int(np.argmin(self.losses))]

    @property
    def relative_error(self) -> dict[str, float]:
        est, truth = self.estimate.as_array(), self.truth.as_array()
        return dict(zip(PARAMETERS, (np.abs(est - truth) / truth).tolist()))

    def to_json(self) -> dict:
        return {
            "body": self.body,
            "truth": vars(self.truth),
            "initial": vars(self.initial),
            "estimate": vars(self.estimate),
            "relative_error": self.relative_error,
            "losses": self.losses,
        }


def excitation(sim: DiffRollout, wheel_speed: float = 12.0, swing: float = 0.3) -> torch.Tensor:
    """Wheels commanded to ``wheel_speed`` rad/s from the first step; every module's shoulder
    (arm_joint2) swings by ``swing`` rad once over the horizon.  ``[H, M, 9]``."""
    actions = sim.default_actions()
    phase = torch.linspace(0.0, 2 * math.pi, sim.horizon)
    actions[:, :, 1] += swing * torch.sin(phase)[:, None]
    actions[:, :, WHEELS] = wheel_speed
    return actions


def settle(sim: DiffRollout, rollouts: int = 2) -> tuple[torch.Tensor, torch.Tensor]:
    """The state after holding the standing pose for ``rollouts`` horizons: the robot at rest on
    its contacts, so the recording starts from equilibrium rather than from a drop."""
    q, qd = sim.default_joint_q(), sim.default_joint_qd()
    with torch.no_grad():
        for _ in range(rollouts):
            tr = sim(joint_q0=q, joint_qd0=qd)
            q, qd = tr.joint_q[-1].clone(), tr.joint_qd[-1].clone()
    return q, qd


def _parameters(sim: DiffRollout, body_index: int, friction: torch.Tensor, mass: torch.Tensor) -> dict[str, torch.Tensor]:
    defaults = sim.default_parameters()
    stage = defaults["body_mass"]
    masses = torch.cat([stage[:body_index], mass.reshape(1), stage[body_index + 1:]])  # keeps mass on the graph
    return {"wheel_friction": friction.expand_as(defaults["wheel_friction"]), "body_mass": masses}


def calibrate(sim: DiffRollout, truth: Physical, initial: Physical, body: str,
              evaluations: int = 20) -> CalibrationResult:
    """Record with ``truth``, then fit from ``initial`` with about ``evaluations`` rollouts (torch's
    L-BFGS checks its budget between line searches, so the last search may run a few more),
    each followed by its backward pass.  ``result.losses``/``estimates`` hold every evaluation,
    line-search trials included, and ``estimate`` is the best one."""
    if body not in sim.body_labels:
        raise ValueError(f"body {body!r} is not in the model; expected one of {sim.body_labels}")
    if not isinstance(evaluations, int) or evaluations < 1:
        raise ValueError(f"evaluations must be a positive integer, got {evaluations!r}")
    index = sim.body_labels.index(body)
    q0, qd0 = settle(sim)
    actions = excitation(sim)
    with torch.no_grad():
        recorded = sim(actions, q0, qd0, **_parameters(
            sim, index, torch.tensor(truth.wheel_friction), torch.tensor(truth.body_mass))).body_q[..., :3]

    log_params = torch.tensor(np.log(initial.as_array()), dtype=torch.float32, requires_grad=True)
    optimizer = torch.optim.LBFGS([log_params], lr=1.0, max_iter=evaluations, max_eval=evaluations,
                                  tolerance_grad=1e-12, tolerance_change=1e-14, line_search_fn="strong_wolfe")
    result = CalibrationResult(truth=truth, initial=initial, body=body)

    def closure() -> torch.Tensor:
        optimizer.zero_grad()
        friction, mass = log_params.exp()
        simulated = sim(actions, q0, qd0, **_parameters(sim, index, friction, mass)).body_q[..., :3]
        loss = (simulated - recorded).square().sum(-1).mean()
        result.losses.append(loss.item())
        result.estimates.append(Physical(friction.item(), mass.item()))
        scaled = loss / result.losses[0]  # the line search's tolerances assume a loss of order one
        scaled.backward()
        return scaled

    optimizer.step(closure)
    return result


def add_parser(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        "calibrate", help="recover wheel friction and a body mass from a recorded trajectory (differentiable sim)",
        description="Recover a module's wheel friction and one body's mass from a recorded trajectory, by gradient "
                    "descent through the differentiable Newton simulator. The recorded trajectory is simulated "
                    "here with the --true-* parameters, so that the recovery can be checked; the fit starts from "
                    "the --init-* values.")  # fmt: skip
    parser.add_argument("--morphology", default="minimal", help="a preset or module list (default: minimal)")
    parser.add_argument("--body", default=None, help="the body whose mass is calibrated (default: module 0's wheel body)")
    parser.add_argument("--true-friction", type=float, default=1.0,
                        help="wheel friction coefficient of the recorded trajectory (default: 1.0)")
    parser.add_argument("--true-mass", type=float, default=None,
                        help="mass of --body in the recorded trajectory, kg (default: the stage's mass)")
    parser.add_argument("--init-friction", type=float, default=0.6,
                        help="friction coefficient the fit starts from (default: 0.6)")
    parser.add_argument("--init-mass", type=float, default=None,
                        help="mass the fit starts from, kg (default: 1.3 × the true mass)")
    parser.add_argument("--horizon", type=int, default=15,
                        help="length of the trajectory in control steps of 20 ms (default: 15)")
    parser.add_argument("--evaluations", type=int, default=20,
                        help="at most this many rollouts, each with its backward pass (default: 20)")
    parser.add_argument("--out", type=Path, default=None,
                        help="JSON file for the result (default: printed only)")
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from m2oe.backends.newton.diff import DiffRollout

    morphology = morphology_from_string(args.morphology)
    sim = DiffRollout(morphology, horizon=args.horizon)
    body = args.body or morphology.modules[0].base_body
    if body not in sim.body_labels:
        raise ValueError(f"body {body!r} is not in {morphology.name!r}; expected one of {sim.body_labels}")
    stage_mass = float(sim.default_parameters()["body_mass"][sim.body_labels.index(body)])
    true_mass = stage_mass if args.true_mass is None else args.true_mass
    truth = Physical(args.true_friction, true_mass)
    initial = Physical(args.init_friction, 1.3 * true_mass if args.init_mass is None else args.init_mass)
    result = calibrate(sim, truth, initial, body, evaluations=args.evaluations)
    for i, (loss, est) in enumerate(zip(result.losses, result.estimates)):
        print(f"eval {i:3d}  trajectory mse {loss:.3e} m²  wheel mu {est.wheel_friction:.4f}  mass {est.body_mass:.3f} kg")
    errors = ", ".join(f"{k} {v:.1%}" for k, v in result.relative_error.items())
    print(f"truth mu {truth.wheel_friction:.4f}, mass {truth.body_mass:.3f} kg; relative error: {errors}")
    if args.out is not None:
        args.out.write_text(json.dumps(result.to_json(), indent=2))
    return 0
