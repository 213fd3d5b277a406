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

import csv
import dataclasses
import hashlib
import io
import json
import math
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Iterator

import numpy as np
import torch

from m2oe.core.learn.checkpoint import atomic_write_text, latest_checkpoint, load_checkpoint
from m2oe.core.learn.config import PolicyConfig, from_dict
from m2oe.core.learn.normalizer import ObservationNormalizer
from m2oe.core.learn.policies import ActorCritic, ActorOutput, PolicySpec, build_actor_critic, policy_spec
from m2oe.core.task.config import FixedCommand, TaskConfig

PAPER_COMMAND = FixedCommand(0.8, 0.0, 0.0)
"""``(v_x, v_y, heading)``: 0.8 m/s forward, heading along world X."""
CHECKPOINT_KEYS = ("policy_kind", "policy_config", "morph_names", "dims", "model", "normalizer")


@dataclass(frozen=True)
class EvalProtocol:
    """What one evaluation runs; the defaults are the paper's (Sec. V-B)."""

    num_envs: int = 64
    num_steps: int = 3000
    command: FixedCommand = PAPER_COMMAND
    terrain: str = "flat"
    seed: int = 0

    def __post_init__(self) -> None:
        for name in ("num_envs", "num_steps"):
            value = getattr(self, name)
            if not isinstance(value, int) or isinstance(value, bool) or value < 1:
                raise ValueError(f"evaluation {name} = {value!r} is invalid; expected a positive integer")
        if len(self.command) != 3 or not all(math.isfinite(float(c)) for c in self.command):
            raise ValueError(f"evaluation command {self.command!r} is invalid; expected finite (v_x, v_y, heading)")
        object.__setattr__(self, "command", FixedCommand(*(float(c) for c in self.command)))
        if self.terrain not in ("flat", "wave"):
            raise ValueError(f"evaluation terrain {self.terrain!r} is unknown; expected 'flat' or 'wave'")


# --- the trained policy ---------------------------------------------------------------------------
class InferenceActor(torch.nn.Module):
    """The deployed policy: raw observations in, the actor's output (its mean is the action) out.

    It normalizes the observations as training did (the actor's half of
    :class:`~m2oe.core.learn.normalizer.ObservationNormalizer`: tokens and general obs; padded tokens
    zero) and pads a JointMLP's input to the module count it was trained for (its input size is
    fixed), cutting the actions back.  Evaluation, ``m2oe play`` and the ONNX export all run this.
    """

    def __init__(self, policy: ActorCritic, normalizer: ObservationNormalizer | None, max_modules: int) -> None:
        super().__init__()
        self.actor = policy.actor
        self.normalizer = normalizer
        self.pad_to = max_modules if policy_spec(policy.kind).fixed_module_count else None

    def forward(self, tokens: torch.Tensor, general: torch.Tensor, mask: torch.Tensor) -> ActorOutput:
        num_modules = tokens.shape[1]
        if self.normalizer is not None:
            tokens = self.normalizer.tokens(tokens) * mask.unsqueeze(-1).to(tokens.dtype)
            general = self.normalizer.general(general)
        pad = 0 if self.pad_to is None else self.pad_to - num_modules
        if pad > 0:
            tokens = torch.nn.functional.pad(tokens, (0, 0, 0, pad))
            mask = torch.nn.functional.pad(mask, (0, pad), value=False)
        out = self.actor(tokens, general, mask)
        return ActorOutput(out.mean[:, :num_modules], out.gates, out.queries) if pad > 0 else out


@dataclass
class TrainedPolicy:
    """A policy restored from a checkpoint, with what is needed to rebuild its task.

    ``task`` is the task configuration of the training run (from ``config.json`` beside the
    checkpoint) or ``None`` when the checkpoint travels alone; ``train_morphs`` are the
    morphology strings it was trained on, in a form :func:`m2oe.morph.morphology_from_string` reads.
    """

    path: Path
    policy: ActorCritic
    inference: InferenceActor
    dims: dict[str, int]
    morph_names: list[str]
    train_morphs: list[str]
    task: TaskConfig | None
    iteration: int
    gravity: float | None = None  # m/s² of the training run (None: not recorded)

    @property
    def kind(self) -> str:
        return self.policy.kind

    @property
    def spec(self) -> PolicySpec:
        """What its kind can do (gates, a fixed module count, ONNX export)."""
        return policy_spec(self.kind)

    @property
    def max_modules(self) -> int:
        return int(self.dims["max_modules"])

    @torch.no_grad()
    def act(self, obs: Any) -> ActorOutput:
        """The actor's output for an env's raw observations; its mean is the deterministic action."""
        return self.inference(obs.tokens, obs.general, obs.mask)


def _resolve_checkpoint(path: Path | str) -> Path:
    path = Path(path)
    if path.is_dir():
        return latest_checkpoint(path)
    if not path.exists():
        raise ValueError(
            f"checkpoint {str(path)!r} does not exist; expected a model_<iteration>.pt file or a run directory"
        )
    return path


def _training_record(checkpoint_path: Path) -> dict[str, Any]:
    """The ``train`` section of the run's ``config.json``, or ``{}`` when there is none."""
    config = checkpoint_path.parent / "config.json"
    if not config.exists():
        return {}
    return json.loads(config.read_text()).get("train", {})


def load_trained_policy(path: Path | str, device: str = "cpu") -> TrainedPolicy:
    """Restore the policy of a checkpoint (or of a run directory's latest one).

    Refuses, naming the file and what is wrong: a missing path, a file that is not a checkpoint
    of ``m2oe train``, and weights that do not fit the policy its own config describes.
    """
    path = _resolve_checkpoint(path)
    try:
        ckpt = load_checkpoint(path)
    except Exception as exc:  # any unpickling failure means the same thing to the user
        raise ValueError(f"checkpoint {str(path)!r} could not be read ({type(exc).__name__}: {exc})") from exc
    missing = [k for k in CHECKPOINT_KEYS if not isinstance(ckpt, dict) or k not in ckpt]
    if missing:
        raise ValueError(f"{str(path)!r} is not a checkpoint of `m2oe train`: it lacks {missing}")
    dims = dict(ckpt["dims"])
    cfg = from_dict(PolicyConfig, dict(ckpt["policy_config"]))
    if cfg.kind != ckpt["policy_kind"]:
        raise ValueError(
            f"checkpoint {str(path)!r} says policy kind {ckpt['policy_kind']!r} but its config says {cfg.kind!r}"
        )
    policy = build_actor_critic(cfg, **dims)
    try:
        policy.load_state_dict(ckpt["model"])
    except RuntimeError as exc:
        raise ValueError(
            f"checkpoint {str(path)!r}: its weights do not fit a {cfg.kind!r} policy of its config: {exc}"
        ) from exc
    normalizer = None
    if ckpt["normalizer"] is not None:
        normalizer = ObservationNormalizer(dims["module_obs_dim"], dims["general_obs_dim"], dims["critic_obs_dim"])
        normalizer.load_state_dict(ckpt["normalizer"])
        normalizer.to(device)
    record = _training_record(path)
    policy = policy.to(device).eval()
    return TrainedPolicy(
        path=path,
        policy=policy,
        inference=InferenceActor(policy, normalizer, int(dims["max_modules"])).eval(),
        dims=dims,
        morph_names=list(ckpt["morph_names"]),
        train_morphs=list(record.get("morphs", ckpt["morph_names"])),
        task=TaskConfig(**record["task"]) if "task" in record else None,
        iteration=int(ckpt.get("iteration", 0)),
        gravity=record.get("gravity"),
    )


def check_drivable(trained: TrainedPolicy, morphologies: list[Any], module_obs_dim: int, general_obs_dim: int,
                     action_dim: int) -> None:  # fmt: skip
    """Refuse morphologies the trained policy cannot drive: other observation or action sizes, or
    (kinds of a fixed module count, whose input is padded to that size) more modules than it was trained with."""
    ours = {"module_obs_dim": module_obs_dim, "general_obs_dim": general_obs_dim, "action_dim": action_dim}
    for key, value in ours.items():
        if int(trained.dims[key]) != value:
            raise ValueError(
                f"checkpoint {str(trained.path)!r} has {key} = {trained.dims[key]}, but the env has {value}"
            )
    if trained.spec.fixed_module_count:
        too_many = [f"{m.name} ({m.num_modules} modules)" for m in morphologies if m.num_modules > trained.max_modules]
        if too_many:
            raise ValueError(
                f"the {trained.kind} policy of {str(trained.path)!r} was trained for at most {trained.max_modules} modules "
                f"(its input is padded to that size); it cannot drive {', '.join(too_many)}"
            )


def evaluation_task(trained: TaskConfig | None, protocol: EvalProtocol) -> TaskConfig:
    """The training task with the protocol's changes: a fixed command, no observation noise, no
    randomization (standing pose facing world X, no pushes), episodes starting at step 0, the
    protocol's seed."""
    base = TaskConfig() if trained is None else trained
    resets = dataclasses.replace(base.resets, random_initial_episode_length=False, joint_pos_noise=0.0,
                                 yaw_range=(0.0, 0.0), root_lin_vel_noise=(0.0,) * 3, root_ang_vel_noise=(0.0,) * 3)
    return dataclasses.replace(
        base,
        commands=dataclasses.replace(base.commands, fixed_command=protocol.command),
        observations=dataclasses.replace(base.observations, add_noise=False),
        resets=resets,
        pushes=dataclasses.replace(base.pushes, enabled=False),
        randomization=None,
        seed=protocol.seed,
    )


def evaluation_scene(
    trained: list[TrainedPolicy], protocol: EvalProtocol, morphs: list[str] | None, backend: str, device: str,
    gravity: float | None = None,
) -> Any:
    """One scene of ``morphs`` (default: the morphologies the policies were trained on, which must
    then agree) under the protocol, on ``backend``, for every policy of ``trained`` in turn, under
    ``gravity`` (m/s²; default: the policies' training gravity, which must then agree).
    Refused before it is built if one of the policies cannot drive one of the morphologies."""
    # Imported here: the USD morphologies and the backends are heavy, and `m2oe --help` needs neither.
    from m2oe.backends import LUNAR_GRAVITY, SceneSpec, TerrainSpec, load
    from m2oe.core.task.observations import GENERAL_OBS_DIM, MODULE_OBS_DIM
    from m2oe.morph import JOINTS_PER_MODULE, morphology_from_string

    if morphs is None:
        trained_on = {tuple(t.train_morphs) for t in trained}
        if len(trained_on) > 1:
            raise ValueError(f"the checkpoints were trained on different morphologies {sorted(trained_on)}; "
                             "name the ones to evaluate with --morphs")  # fmt: skip
        morphs = trained[0].train_morphs
    morphologies = [morphology_from_string(m) for m in morphs]
    for t in trained:
        check_drivable(t, morphologies, MODULE_OBS_DIM, GENERAL_OBS_DIM, JOINTS_PER_MODULE)
    if gravity is None:
        trained_under = {t.gravity for t in trained if t.gravity is not None}
        if len(trained_under) > 1:
            raise ValueError(f"the checkpoints were trained under different gravities {sorted(trained_under)} m/s²; "
                             "choose one with --gravity")  # fmt: skip
        gravity = trained_under.pop() if trained_under else LUNAR_GRAVITY
    spec = SceneSpec(morphologies, num_envs=protocol.num_envs, terrain=TerrainSpec(kind=protocol.terrain),
                     device=device, seed=protocol.seed, gravity=gravity)  # fmt: skip
    return load(backend).build(spec)


def evaluation_env(scene: Any, trained: TrainedPolicy, protocol: EvalProtocol) -> Any:
    """A fresh :class:`~m2oe.core.task.env.MultiMorphEnv` on ``scene`` with the policy's training task
    under the protocol; every policy evaluated on one scene starts from the same random streams."""
    from m2oe.core.task.env import MultiMorphEnv

    if trained.task is None:
        print(f"note: no config.json beside {trained.path}; evaluating with the default task configuration")
    return MultiMorphEnv(scene, evaluation_task(trained.task, protocol))


def build_evaluation_env(
    trained: TrainedPolicy, protocol: EvalProtocol, morphs: list[str] | None, backend: str, device: str,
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

    def add(self, lin_err: torch.Tensor, ang_err: torch.Tensor, valid: torch.Tensor, done: torch.Tensor,
            failed: torch.Tensor, lin_xy_err: torch.Tensor | None = None) -> None:  # fmt: skip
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
        failed = torch.zeros_like(step.dones)
        nonfinite = torch.zeros_like(step.dones)
        ids = finished["env_ids"]
        if ids.numel() > 0:
            failed[ids] = finished["termination/time_out"] < 0.5
            nonfinite[ids] = finished["termination/nonfinite"] > 0.5
        self.add(errors["lin_vel"], errors["ang_vel"], ~nonfinite, step.dones, failed, errors.get("lin_vel_xy"))

    def results(self) -> list[MorphologyResult]:
        running = (self.running_length > 0).to(torch.float64)
        episodes = self.finished + torch.zeros_like(self.finished).index_add_(0, self.morph_ids, running)
        mae = self.error_sums / self.valid_steps.clamp_min(1.0)
        out = []
        for i, name in enumerate(self.morph_names):
            has_steps = bool(self.valid_steps[i] > 0)
            out.append(MorphologyResult(
                name=name,
                lin_vel_mae=float(mae[0, i]) if has_steps else math.nan,
                ang_vel_mae=float(mae[1, i]) if has_steps else math.nan,
                lin_vel_xy_mae=float(mae[2, i]) if has_steps else math.nan,
                fall_rate=float(self.falls[i] / episodes[i]) if episodes[i] > 0 else math.nan,
                falls=int(self.falls[i]), episodes=int(episodes[i]), env_steps=int(self.valid_steps[i]),
            ))  # fmt: skip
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
        return {key: float(np.mean([getattr(m, key) for m in self.morphologies]))
                for key in ("lin_vel_mae", "ang_vel_mae", "fall_rate", "lin_vel_xy_mae")}  # fmt: skip


def evaluate(
    env: Any, trained: TrainedPolicy, protocol: EvalProtocol, gates: bool = False, max_query_points: int = 3000,
    progress: bool = False,
) -> EvalResult:  # fmt: skip
    """Run the protocol on ``env`` (built for it, e.g. by :func:`build_evaluation_env`).

    ``gates`` also gathers M2oE's gate record, sampling about ``max_query_points`` query features.
    """
    if gates and not trained.spec.has_gates:
        raise ValueError(f"gate statistics need a policy with gates (M2oE); {str(trained.path)!r} holds a {trained.kind!r} policy")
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
    return EvalResult(
        policy_kind=trained.kind,
        checkpoint=str(trained.path),
        protocol=protocol,
        morphologies=tracking.results(),
        gates=None if gate_stats is None else gate_stats.record(),
    )


# --- Table III ------------------------------------------------------------------------------------
def _title(name: str) -> str:
    return name.replace("_", " ").title()


def model_labels(results: list[EvalResult]) -> list[str]:
    """Each result's row label: its policy kind, with its run directory where kinds repeat."""
    kinds = [r.policy_kind for r in results]
    return [k if kinds.count(k) == 1 else f"{k} ({Path(r.checkpoint).parent.name})" for k, r in zip(kinds, results)]


def _check_comparable(results: list[EvalResult]) -> None:
    if not results:
        raise ValueError("a table needs at least one evaluation result")
    names = [[m.name for m in r.morphologies] for r in results]
    protocols = {r.protocol for r in results}
    if any(n != names[0] for n in names) or len(protocols) > 1:
        raise ValueError(f"results to tabulate together need the same morphologies and protocol; got {names} "
                         f"under {len(protocols)} protocols")  # fmt: skip


def table_markdown(results: list[EvalResult]) -> str:
    """Table III's layout (one row per model, Lin./Ang. per morphology and their average), then
    the fall rates with the episode counts behind them."""
    _check_comparable(results)
    p, morphs = results[0].protocol, [m.name for m in results[0].morphologies]
    head = ["Model"] + [f"{_title(m)} {c}" for m in morphs for c in ("Lin.", "Ang.")] + ["Average Lin.", "Average Ang."]
    fall_head = ["Model"] + [f"{_title(m)} fall rate (falls/episodes)" for m in morphs] + ["Average fall rate"]
    lines = [
        "# Evaluation",
        "",
        f"{p.num_envs} envs per morphology, {p.num_steps} control steps, command "
        f"(v_x, v_y) = ({p.command[0]:g}, {p.command[1]:g}) m/s, heading {p.command[2]:g} rad, {p.terrain} terrain.",
        "",
        "Average step error, Table III's metric as the paper's code computes it: Lin. = mean |v_x* − v_x| (m/s, "
        "root frame), Ang. = mean |ω_z* − ω_z| (rad/s); the planar error's norm mean ‖v_xy* − v_xy‖ is in the CSV "
        "(lin_vel_xy_mae):",
        "",
        "| " + " | ".join(head) + " |",
        "|" + "---|" * len(head),
    ]
    labels = model_labels(results)
    for label, r in zip(labels, results):
        avg = r.average()
        cells = [f"{v:.4f}" for m in r.morphologies for v in (m.lin_vel_mae, m.ang_vel_mae)]
        cells += [f"{avg['lin_vel_mae']:.4f}", f"{avg['ang_vel_mae']:.4f}"]
        lines.append("| " + " | ".join([label, *cells]) + " |")
    lines += ["", "| " + " | ".join(fall_head) + " |", "|" + "---|" * len(fall_head)]
    for label, r in zip(labels, results):
        cells = [f"{m.fall_rate:.4f} ({m.falls}/{m.episodes})" for m in r.morphologies]
        lines.append("| " + " | ".join([label, *cells, f"{r.average()['fall_rate']:.4f}"]) + " |")
    lines += ["", "Checkpoints:", ""] + [f"- {label}: `{r.checkpoint}`" for label, r in zip(labels, results)]
    return "\n".join(lines) + "\n"


CSV_COLUMNS = ("model", "checkpoint", "morphology", "terrain", "lin_vel_mae", "ang_vel_mae", "fall_rate",
               "lin_vel_xy_mae", "falls", "episodes", "env_steps")  # fmt: skip
"""``lin_vel_mae`` is mean |v_x* − v_x| (Table III's Lin.), ``lin_vel_xy_mae`` mean ‖v_xy* − v_xy‖."""


def table_csv(results: list[EvalResult]) -> str:
    """Per model, one row per morphology and an ``average`` row (counts summed)."""
    _check_comparable(results)
    buffer = io.StringIO()
    writer = csv.DictWriter(buffer, CSV_COLUMNS)
    writer.writeheader()
    for label, r in zip(model_labels(results), results):
        common = {"model": label, "checkpoint": r.checkpoint, "terrain": r.protocol.terrain}
        for m in r.morphologies:
            writer.writerow({**common, "morphology": m.name, **{k: getattr(m, k) for k in CSV_COLUMNS[4:]}})
        counts = {k: sum(getattr(m, k) for m in r.morphologies) for k in ("falls", "episodes", "env_steps")}
        writer.writerow({**common, "morphology": "average", **r.average(), **counts})
    return buffer.getvalue()


def name_part(items: list[str], noun: str, limit: int = 60) -> str:
    """``items`` joined by ``+`` for a file name, file-name-safe; past ``limit`` characters their
    count and a digest instead (still one name per distinct list)."""
    joined = "+".join(re.sub(r"[^A-Za-z0-9._-]+", "-", item) for item in items)
    if len(joined) <= limit:
        return joined
    return f"{len(items)}{noun}-{hashlib.sha1(joined.encode()).hexdigest()[:10]}"


def output_stem(prefix: str, checkpoints: list[str], morph_names: list[str], protocol: EvalProtocol) -> str:
    """``<prefix>_<terrain>_<morphologies>_<checkpoints>_<envs>x<steps>[_seed<N>]``: one file name per
    distinct evaluation, so that evaluations of another terrain, morphology set, checkpoint or size
    written into one directory never overwrite each other (the same evaluation again replaces its
    own files).  A single checkpoint is named by its file (``model_000060``), several by their run
    directories and files."""
    paths = [Path(c) for c in checkpoints]
    names = [paths[0].stem] if len(paths) == 1 else [f"{p.parent.name}.{p.stem}" for p in paths]
    stem = (f"{prefix}_{protocol.terrain}_{name_part(morph_names, 'morphs')}_{name_part(names, 'checkpoints')}"
            f"_{protocol.num_envs}x{protocol.num_steps}")  # fmt: skip
    return stem if protocol.seed == 0 else f"{stem}_seed{protocol.seed}"


def write_tables(results: list[EvalResult], out_dir: Path | str) -> tuple[Path, Path]:
    """The Markdown and CSV tables in ``out_dir``, named by :func:`output_stem`, each written atomically."""
    _check_comparable(results)
    stem = output_stem("eval", [r.checkpoint for r in results], [m.name for m in results[0].morphologies],
                       results[0].protocol)  # fmt: skip
    md, csv_path = Path(out_dir) / f"{stem}.md", Path(out_dir) / f"{stem}.csv"
    atomic_write_text(md, table_markdown(results))
    atomic_write_text(csv_path, table_csv(results))
    return md, csv_path
