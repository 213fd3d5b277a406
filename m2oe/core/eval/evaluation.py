"""The paper's evaluation protocol (Sec. V-A/B) and its metrics: Table III and the fall rate.

Protocol: 64 envs of every morphology, 3000 control steps, every env commanded (0.8, 0.0) m/s in
its root frame with the heading target along world X (so the heading controller generates the
yaw-rate command), no observation noise, deterministic actions (the policy's mean), under the
training run's gravity.  As in the original code's play configuration, randomization is off:
robots start and restart in the standing pose facing world X, without pushes.  Envs that finish
an episode restart and keep being measured, as in an Isaac Lab test run.

Metrics, per morphology (the paper's "average step error"):

* ``lin_vel_mae`` — Table III's Lin. as the original code computes it: the mean over env-steps of
  ``|v_x* - v_x|`` in the root frame, the env's ``tracking_error["lin_vel"]``;
* ``lin_vel_xy_mae`` — beside it, the mean of the planar error's norm ``‖v_xy* - v_xy‖``;
* ``ang_vel_mae`` — the mean over env-steps of ``|ω_z* - ω_z|``;
* ``fall_rate`` — the share of episodes that ended in a failure (any termination other than the
  time-out: a fall, an undesired contact if configured, a non-finite state).  Episodes still
  running at the end of the test count as episodes that did not fail.

Env-steps whose simulator state went non-finite carry no measurement (the env zeroes them) and
are left out of the errors.  The "Average" columns are the unweighted mean over morphologies, as
in Table III; several checkpoints make one table, a row each.

The evaluation is a plain loop over :func:`rollout`, which ``m2oe play`` shares; the gate values
and gate query features of an M2oE policy are gathered on the way for Fig. 6 and Fig. 7.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from typing import Any, Iterator

import numpy as np
import torch

from m2oe.core.eval.inference import TrainedPolicy, check_drivable
from m2oe.core.learn.policies import ActorOutput
from m2oe.core.task.config import FixedCommand, PushConfig, TaskConfig
from m2oe.terrains import parse as parse_terrain

PAPER_COMMAND = FixedCommand(0.8, 0.0, 0.0, "heading")
"""0.8 m/s forward, heading along world X."""


EVAL_TERRAIN_BORDER = 25.0
"""How far (m) the evaluation's terrain layers extend beyond the outermost worlds (the training
default is 10): a 20 s test episode at the protocol's 0.8 m/s covers 16 m, and with 10 m the
robots of the outer worlds drove off their layer's edge, a third of all Newton episodes counted as
falls (the plugin's unbounded plane: none).  Only evaluation gets the wider layers: on Newton a
larger terrain box made contacts slip a little more (a reversing tricycle covered 0.596 m instead
of 0.65 m in 2 s, and the plugin cross-check's yaw rate moved 0.016 rad/s)."""


@dataclass(frozen=True)
class EvalProtocol:
    """What one evaluation runs; the defaults are the paper's (Sec. V-B)."""

    num_worlds: int = 64
    num_steps: int = 3000
    command: FixedCommand = PAPER_COMMAND
    terrain: str = "flat"
    """A terrain kind of :mod:`m2oe.terrains` as text: ``flat``, ``wave``, ``rough:amplitude=0.1``, …"""
    seed: int = 0
    pushes: bool = False
    """Push the robots as in training (:class:`~m2oe.core.task.config.PushConfig`'s defaults): a
    push-recovery test; the paper's protocol has none."""

    def __post_init__(self) -> None:
        for name in ("num_worlds", "num_steps"):
            value = getattr(self, name)
            if not isinstance(value, int) or isinstance(value, bool) or value < 1:
                raise ValueError(f"evaluation {name} = {value!r} is invalid; expected a positive integer")
        try:
            object.__setattr__(self, "command", FixedCommand.of(self.command))
        except ValueError as exc:
            raise ValueError(f"evaluation command: {exc}") from exc
        if not isinstance(self.pushes, bool):
            raise ValueError(f"evaluation pushes = {self.pushes!r} is invalid; expected True or False")
        try:
            parse_terrain(self.terrain)
        except ValueError as exc:  # an unknown kind or a bad parameter: "terrain 'moon' is unknown; …"
            raise ValueError(f"evaluation {exc}") from None


# --- the trained policy ---------------------------------------------------------------------------


def evaluation_task(trained: TaskConfig | None, protocol: EvalProtocol) -> TaskConfig:
    """The training task with the protocol's changes: a fixed command, alike for every morphology
    (no ``morph_ranges``), no observation noise, no randomization (standing pose facing world X;
    no pushes, or the default pushes if the protocol asks for them), episodes starting at step 0,
    the protocol's terrain and seed."""
    base = TaskConfig() if trained is None else trained
    resets = dataclasses.replace(
        base.resets,
        random_initial_episode_length=False,
        joint_pos_noise=0.0,
        yaw_range=(0.0, 0.0),
        root_lin_vel_noise=(0.0,) * 3,
        root_ang_vel_noise=(0.0,) * 3,
    )
    return dataclasses.replace(
        base,
        commands=dataclasses.replace(base.commands, fixed_command=protocol.command, morph_ranges={}),
        observations=dataclasses.replace(base.observations, add_noise=False),
        resets=resets,
        pushes=PushConfig() if protocol.pushes else dataclasses.replace(base.pushes, enabled=False),
        randomization=None,
        terrain=protocol.terrain,
        seed=protocol.seed,
    )


def evaluation_scene(
    trained: list[TrainedPolicy],
    protocol: EvalProtocol,
    morphs: list[str] | None,
    backend: str,
    device: str,
    gravity: float | None = None,
) -> Any:
    """One scene of ``morphs`` (default: the morphologies the policies were trained on, which must
    then agree) under the protocol, on ``backend``, for every policy of ``trained`` in turn, under
    ``gravity`` (m/s²; default: the policies' training gravity, which must then agree).
    Refused before it is built if one of the policies cannot drive one of the morphologies."""
    # Imported here: the USD morphologies and the backends are heavy, and `m2oe --help` needs neither.
    from m2oe.backends import SceneSpec, TerrainSpec, load
    from m2oe.morph import morphology_from_string

    if morphs is None:
        trained_on = {tuple(t.train_morphs) for t in trained}
        if len(trained_on) > 1:
            raise ValueError(
                f"the checkpoints were trained on different morphologies {sorted(trained_on)}; "
                "name the ones to evaluate with --morphs"
            )
        morphs = trained[0].train_morphs
    morphologies = [morphology_from_string(m) for m in morphs]
    for t in trained:
        check_drivable(t, morphologies)
    spec = SceneSpec(
        morphologies,
        num_worlds=protocol.num_worlds,
        terrain=TerrainSpec(protocol.terrain, border=EVAL_TERRAIN_BORDER),
        device=device,
        seed=protocol.seed,
        gravity=evaluation_gravity(trained, gravity),
    )
    return load(backend).build(spec)


def evaluation_gravity(trained: list[TrainedPolicy], gravity: float | None = None) -> float:
    """The gravity (m/s²) to evaluate ``trained`` under: ``gravity``, else the one the policies
    were trained under (which must then agree; the moon's when none is recorded)."""
    from m2oe.backends.base import LUNAR_GRAVITY

    if gravity is not None:
        return gravity
    trained_under = {t.gravity for t in trained if t.gravity is not None}
    if len(trained_under) > 1:
        raise ValueError(
            f"the checkpoints were trained under different gravities {sorted(trained_under)} m/s²; "
            "choose one with --gravity"
        )
    return trained_under.pop() if trained_under else LUNAR_GRAVITY


def evaluation_env(scene: Any, trained: TrainedPolicy, protocol: EvalProtocol) -> Any:
    """A fresh :class:`~m2oe.core.task.env.MultiMorphEnv` on ``scene`` with the policy's training task
    under the protocol; every policy evaluated on one scene starts from the same random streams."""
    from m2oe.core.task.env import MultiMorphEnv

    if trained.task is None:
        print(f"note: no config.json beside {trained.path}; evaluating with the default task configuration")
    return MultiMorphEnv(scene, evaluation_task(trained.task, protocol), trained.layout)


def build_evaluation_env(
    trained: TrainedPolicy,
    protocol: EvalProtocol,
    morphs: list[str] | None,
    backend: str,
    device: str,
    gravity: float | None = None,
) -> Any:
    """The env to evaluate one policy on: :func:`evaluation_scene` wrapped by :func:`evaluation_env`
    (closing the env closes its scene)."""
    scene = evaluation_scene([trained], protocol, morphs, backend, device, gravity)
    return evaluation_env(scene, trained, protocol)


# --- the rollout ----------------------------------------------------------------------------------
@dataclass
class Step:
    """One control step of a rollout: what the policy saw and did, and what the env reported.

    ``module_order`` ``[E, M]`` is the token → module map the action was taken under (the env
    draws a new one for envs it resets during the step)."""

    obs: Any
    output: ActorOutput
    module_order: torch.Tensor
    dones: torch.Tensor
    extras: dict[str, Any]


def rollout(env: Any, trained: TrainedPolicy, num_steps: int) -> Iterator[Step]:
    """Reset ``env`` and run the policy's deterministic actions for ``num_steps`` control steps."""
    obs = env.reset()
    for _ in range(num_steps):
        output = trained.act(obs)
        order = env.module_order.clone()
        next_obs, _, dones, extras = env.step(output.mean)
        yield Step(obs, output, order, dones, extras)
        obs = next_obs


def to_module_order(x: torch.Tensor, module_order: torch.Tensor) -> torch.Tensor:
    """Token-order ``x`` ``[E, M, ...]`` → module order: row ``module_order[e, k]`` of the result is
    row ``k`` of ``x``."""
    index = module_order.view(*module_order.shape, *([1] * (x.dim() - 2))).expand_as(x)
    return torch.zeros_like(x).scatter_(1, index, x)


# --- metrics --------------------------------------------------------------------------------------
def measured(step: Step) -> torch.Tensor:
    """``[E]``: the envs whose state at ``step`` was finite, so that it carries a measurement."""
    finished = step.extras["finished"]
    return ~(finished["mask"] & (finished["termination/nonfinite"] > 0.5))


@dataclass
class MorphologyResult:
    """Table III's entries for one morphology, with the counts behind the fall rate."""

    name: str
    lin_vel_mae: float
    ang_vel_mae: float
    fall_rate: float
    lin_vel_xy_mae: float
    falls: int
    episodes: int
    env_steps: int


class TrackingStatistics:
    """Sums of the tracking errors and episode outcomes per morphology, step by step."""

    def __init__(self, morph_ids: torch.Tensor, morph_names: list[str]) -> None:
        self.morph_ids = morph_ids
        self.morph_names = list(morph_names)
        n, device = len(morph_names), morph_ids.device
        self.error_sums = torch.zeros(3, n, dtype=torch.float64, device=device)  # lin, ang, lin_xy
        self.valid_steps = torch.zeros(n, dtype=torch.float64, device=device)
        self.falls = torch.zeros(n, dtype=torch.float64, device=device)
        self.finished = torch.zeros(n, dtype=torch.float64, device=device)
        self.running_length = torch.zeros(morph_ids.numel(), dtype=torch.long, device=device)

    def add(
        self,
        lin_err: torch.Tensor,
        ang_err: torch.Tensor,
        valid: torch.Tensor,
        done: torch.Tensor,
        failed: torch.Tensor,
        lin_xy_err: torch.Tensor | None = None,
    ) -> None:
        """One step of every env: errors ``[E]``, ``valid`` (the env had a finite state), ``done``
        (its episode ended at this step) and ``failed`` (it ended other than by time-out)."""
        ids, w = self.morph_ids, valid.to(torch.float64)
        self.error_sums[0].index_add_(0, ids, lin_err.to(torch.float64) * w)
        self.error_sums[1].index_add_(0, ids, ang_err.to(torch.float64) * w)
        if lin_xy_err is not None:
            self.error_sums[2].index_add_(0, ids, lin_xy_err.to(torch.float64) * w)
        self.valid_steps.index_add_(0, ids, w)
        self.finished.index_add_(0, ids, done.to(torch.float64))
        self.falls.index_add_(0, ids, (failed & done).to(torch.float64))
        self.running_length = torch.where(done, 0, self.running_length + 1)

    def add_step(self, step: Step) -> None:
        """The errors and outcomes an env step reports (see :meth:`MultiMorphEnv.step`)."""
        errors, finished = step.extras["tracking_error"], step.extras["finished"]
        failed = finished["mask"] & (finished["termination/time_out"] < 0.5)
        self.add(errors["lin_vel"], errors["ang_vel"], measured(step), step.dones, failed, errors.get("lin_vel_xy"))

    def results(self) -> list[MorphologyResult]:
        running = (self.running_length > 0).to(torch.float64)
        episodes = self.finished + torch.zeros_like(self.finished).index_add_(0, self.morph_ids, running)
        mae = self.error_sums / self.valid_steps.clamp_min(1.0)
        out = []
        for i, name in enumerate(self.morph_names):
            has_steps = bool(self.valid_steps[i] > 0)
            out.append(
                MorphologyResult(
                    name=name,
                    lin_vel_mae=float(mae[0, i]) if has_steps else math.nan,
                    ang_vel_mae=float(mae[1, i]) if has_steps else math.nan,
                    lin_vel_xy_mae=float(mae[2, i]) if has_steps else math.nan,
                    fall_rate=float(self.falls[i] / episodes[i]) if episodes[i] > 0 else math.nan,
                    falls=int(self.falls[i]),
                    episodes=int(episodes[i]),
                    env_steps=int(self.valid_steps[i]),
                )
            )
        return out


@dataclass
class GateRecord:
    """M2oE's gates over a test: Fig. 6's mean gate value per (morphology, module, expert) and a
    sample of the gate query features h_m for Fig. 7.

    ``mean_gates`` ``[n_morph, M_max, K]`` is NaN for modules a morphology does not have; the
    queries ``[N, D]`` carry the morphology index and the module index (in the morphology's own
    order, whatever the token order was) of each point."""

    morph_names: list[str]
    mean_gates: np.ndarray
    queries: np.ndarray
    query_morph: np.ndarray
    query_module: np.ndarray


class GateStatistics:
    """Accumulates gate values per morphology and module, and samples query features evenly over
    the test (every ``query_stride``-th step, every env, every real module)."""

    def __init__(self, morph_ids: torch.Tensor, morph_names: list[str], query_stride: int) -> None:
        self.morph_ids = morph_ids
        self.morph_names = list(morph_names)
        self.query_stride = max(1, int(query_stride))
        self.sums: torch.Tensor | None = None
        self.counts: torch.Tensor | None = None
        self.steps = 0
        self.queries: list[np.ndarray] = []
        self.labels: list[tuple[np.ndarray, np.ndarray]] = []

    def add_step(self, step: Step) -> None:
        gates, queries = step.output.gates, step.output.queries
        if gates is None or queries is None:
            raise ValueError("gate statistics need an M2oE policy; this actor returns no gates")
        mask = to_module_order(step.obs.mask, step.module_order)
        gates = to_module_order(gates, step.module_order) * mask.unsqueeze(-1)
        n, (_, M, K) = len(self.morph_names), gates.shape
        if self.sums is None:
            self.sums = torch.zeros(n, M, K, dtype=torch.float64, device=gates.device)
            self.counts = torch.zeros(n, M, dtype=torch.float64, device=gates.device)
        self.sums.index_add_(0, self.morph_ids, gates.to(torch.float64))
        self.counts.index_add_(0, self.morph_ids, mask.to(torch.float64))
        if self.steps % self.query_stride == 0:
            q = to_module_order(queries, step.module_order)
            real = mask.nonzero(as_tuple=False)  # [N, 2]: env, module
            self.queries.append(q[real[:, 0], real[:, 1]].float().cpu().numpy())
            self.labels.append((self.morph_ids[real[:, 0]].cpu().numpy(), real[:, 1].cpu().numpy()))
        self.steps += 1

    def record(self) -> GateRecord:
        if self.sums is None or self.counts is None:
            raise ValueError("no step was recorded; gate statistics need at least one step")
        counts = self.counts.unsqueeze(-1)
        mean = torch.where(counts > 0, self.sums / counts.clamp_min(1.0), torch.nan)
        return GateRecord(
            morph_names=self.morph_names,
            mean_gates=mean.cpu().numpy(),
            queries=np.concatenate(self.queries),
            query_morph=np.concatenate([m for m, _ in self.labels]),
            query_module=np.concatenate([k for _, k in self.labels]),
        )


@dataclass
class EvalResult:
    """One policy's evaluation (a row of Table III), and its gate record if gathered (M2oE)."""

    policy_kind: str
    checkpoint: str
    protocol: EvalProtocol
    morphologies: list[MorphologyResult]
    gates: GateRecord | None = field(default=None)

    def average(self) -> dict[str, float]:
        """Table III's "Average": the unweighted mean over morphologies."""
        return {
            key: float(np.mean([getattr(m, key) for m in self.morphologies]))
            for key in ("lin_vel_mae", "ang_vel_mae", "fall_rate", "lin_vel_xy_mae")
        }


def evaluate(
    env: Any,
    trained: TrainedPolicy,
    protocol: EvalProtocol,
    gates: bool = False,
    max_query_points: int = 3000,
    progress: bool = False,
    observers: tuple[Any, ...] = (),
) -> EvalResult:
    """Run the protocol on ``env`` (built for it, e.g. by :func:`build_evaluation_env`).

    ``gates`` also gathers M2oE's gate record, sampling about ``max_query_points`` query features;
    each of ``observers`` is handed every :class:`Step` too (its ``add_step``).
    """
    if gates and not trained.spec.has_gates:
        raise ValueError(
            f"gate statistics need a policy with gates (M2oE); {str(trained.path)!r} holds a {trained.kind!r} policy"
        )
    tracking = TrackingStatistics(env.morph_ids, env.morph_names)
    points_per_step = int(env.morph.mask.sum())
    stride = math.ceil(protocol.num_steps * points_per_step / max(1, max_query_points))
    gate_stats = GateStatistics(env.morph_ids, env.morph_names, stride) if gates else None
    steps = rollout(env, trained, protocol.num_steps)
    if progress:
        from tqdm import tqdm

        steps = tqdm(steps, total=protocol.num_steps, desc="eval", unit="step")
    for step in steps:
        tracking.add_step(step)
        if gate_stats is not None:
            gate_stats.add_step(step)
        for observer in observers:
            observer.add_step(step)
    return EvalResult(
        policy_kind=trained.kind,
        checkpoint=str(trained.path),
        protocol=protocol,
        morphologies=tracking.results(),
        gates=None if gate_stats is None else gate_stats.record(),
    )


# --- Table III ------------------------------------------------------------------------------------
