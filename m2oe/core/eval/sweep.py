"""Command sweeps: the evaluation protocol under a list of commands instead of Table III's one.

The paper measures only (0.8, 0) m/s with the heading along world X; a policy that is deployed is
also asked to drive slower, faster, backwards, to turn in place and to follow arcs, and to recover
from pushes.  A sweep runs :func:`~m2oe.core.eval.evaluation.evaluate` once per
:class:`SweepCommand` (same sizes, terrain and seed, one scene for all) and measures, beside Lin.,
Ang. and the fall rate, the mean v_x and ω_z each morphology actually drove at: over the whole
test and over its last :data:`STEADY_STATE_S` seconds, where the start from rest is long past.

Commands are written ``V_X[,V_Y[,hHEADING|wRATE]][,push]``: v in m/s (root frame), ``h`` a
heading target (world yaw, rad; the default ``h0`` is along world X, so ``-0.8`` drives backwards
facing world X), ``w`` a fixed yaw rate ω_z (rad/s), ``push`` pushes on as in training.
"""

from __future__ import annotations

import csv
import dataclasses
import io
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any, NamedTuple

import torch

from m2oe.core.eval.evaluation import EvalProtocol, EvalResult, Step, evaluate, evaluation_env, measured
from m2oe.core.eval.inference import TrainedPolicy
from m2oe.core.eval.tables import model_labels, name_part, output_stem
from m2oe.core.io import atomic_write_text
from m2oe.core.task.config import FixedCommand

STEADY_STATE_S = 5.0
"""The end of the test (s) whose mean speeds are the steady state."""

COMMAND_FORM = "V_X[,V_Y[,hHEADING|wRATE]][,push]"
COMMAND_SYNTAX = f"{COMMAND_FORM}, e.g. 0.8, -0.8, 0,0,w0.5, 0.6,0,w0.3 or 0.8,push"


class SweepCommand(NamedTuple):
    """One entry of a sweep: the command every env holds, and whether pushes are on."""

    command: FixedCommand
    pushes: bool = False

    def spec(self) -> str:
        """The command as :func:`parse_command` reads it (``0.6,0,w0.3``)."""
        c = self.command
        turn = f"{'h' if c.mode == 'heading' else 'w'}{c.yaw:g}"
        return f"{c.v_x:g},{c.v_y:g},{turn}" + (",push" if self.pushes else "")


def _yaw_rate(v_x: float, rate: float) -> SweepCommand:
    return SweepCommand(FixedCommand(v_x, 0.0, rate, "yaw_rate"))


DEFAULT_SWEEP: tuple[SweepCommand, ...] = (
    SweepCommand(FixedCommand(0.4)),
    SweepCommand(FixedCommand(0.8)),
    SweepCommand(FixedCommand(1.2)),
    SweepCommand(FixedCommand(-0.8)),
    _yaw_rate(0.0, 0.5),
    _yaw_rate(0.0, -0.5),
    _yaw_rate(0.6, 0.3),
    SweepCommand(FixedCommand(0.8), pushes=True),
)
"""Forward at 0.4 / 0.8 / 1.2 m/s and backward at 0.8 (heading along world X), turning in place at
±0.5 rad/s, an arc of 0.6 m/s at 0.3 rad/s, and Table III's command with pushes (push recovery)."""


def parse_command(text: str) -> SweepCommand:
    """``text`` in :data:`COMMAND_SYNTAX`; a one-line ValueError naming it otherwise."""
    fields = [f.strip() for f in text.split(",")]
    pushes = fields[-1] == "push"
    if pushes:
        fields.pop()
    try:
        if not 1 <= len(fields) <= 3:
            raise ValueError
        v = [float(f) for f in fields[:2]]
        turn = fields[2] if len(fields) == 3 else "h0"
        mode = {"h": "heading", "w": "yaw_rate"}[turn[:1]]
        command = FixedCommand.of((v[0], v[1] if len(v) > 1 else 0.0, float(turn[1:]), mode))
    except (ValueError, KeyError):
        raise ValueError(f"command {text!r} cannot be read; expected {COMMAND_SYNTAX}") from None
    return SweepCommand(command, pushes)


@dataclass
class MeasuredVelocity:
    """The mean root-frame v_x (m/s) and ω_z (rad/s) one morphology drove at, over the whole test
    and over its steady-state end."""

    name: str
    lin_vel_x: float
    ang_vel_z: float
    steady_lin_vel_x: float
    steady_ang_vel_z: float


class VelocityStatistics:
    """Sums of the measured v_x and ω_z per morphology, over all steps and from step ``steady_from`` on."""

    def __init__(self, morph_ids: torch.Tensor, morph_names: list[str], steady_from: int) -> None:
        self.morph_ids, self.morph_names, self.steady_from = morph_ids, list(morph_names), steady_from
        n = len(morph_names)
        self.sums = torch.zeros(2, 2, n, dtype=torch.float64, device=morph_ids.device)  # window, (v_x, ω_z)
        self.counts = torch.zeros(2, n, dtype=torch.float64, device=morph_ids.device)
        self.steps = 0

    def add_step(self, step: Step) -> None:
        velocity, w = step.extras["velocity"], measured(step).to(torch.float64)
        values = torch.stack([velocity["lin_vel_x"], velocity["ang_vel_z"]]).to(torch.float64) * w
        for window in (0, 1) if self.steps >= self.steady_from else (0,):
            self.sums[window].index_add_(1, self.morph_ids, values)
            self.counts[window].index_add_(0, self.morph_ids, w)
        self.steps += 1

    def results(self) -> list[MeasuredVelocity]:
        mean = torch.where(self.counts[:, None] > 0, self.sums / self.counts[:, None].clamp_min(1.0), math.nan)
        return [
            MeasuredVelocity(name, *(float(mean[window, k, i]) for window in (0, 1) for k in (0, 1)))
            for i, name in enumerate(self.morph_names)
        ]


@dataclass
class CommandResult:
    """One policy under one sweep command: its evaluation and the speeds it measured."""

    entry: SweepCommand
    result: EvalResult
    velocities: list[MeasuredVelocity]


def steady_from(protocol: EvalProtocol, dt: float) -> int:
    """The first step of the test's last :data:`STEADY_STATE_S` seconds (0 for a shorter test)."""
    return max(0, protocol.num_steps - round(STEADY_STATE_S / dt))


def run_sweep(
    scene: Any,
    trained: list[TrainedPolicy],
    protocol: EvalProtocol,
    entries: list[SweepCommand],
    progress: bool = False,
) -> list[CommandResult]:
    """Every policy of ``trained`` under every command of ``entries``, on ``scene`` (built for
    ``protocol``, e.g. by :func:`~m2oe.core.eval.evaluation.evaluation_scene`), each run a fresh
    env from the same initial state; in the order of ``trained``, then of ``entries``."""
    if not entries:
        raise ValueError("a command sweep needs at least one command")
    out = []
    for t in trained:
        for entry in entries:
            run = dataclasses.replace(protocol, command=entry.command, pushes=entry.pushes)
            env = evaluation_env(scene, t, run)
            speeds = VelocityStatistics(env.morph_ids, env.morph_names, steady_from(run, env.dt))
            result = evaluate(env, t, run, progress=progress, observers=(speeds,))
            out.append(CommandResult(entry, result, speeds.results()))
    return out


# --- the table ------------------------------------------------------------------------------------
METRICS = ("lin_vel_mae", "ang_vel_mae", "fall_rate", "lin_vel_xy_mae", "falls", "episodes", "env_steps")
"""Table III's entries of each morphology (:class:`~m2oe.core.eval.evaluation.MorphologyResult`)."""
SPEEDS = ("lin_vel_x", "ang_vel_z", "steady_lin_vel_x", "steady_ang_vel_z")
"""The measured means (:class:`MeasuredVelocity`): over the test, then over its last 5 s."""
CSV_COLUMNS = (
    "model",
    "checkpoint",
    "command",
    "command_mode",
    "command_v_x",
    "command_v_y",
    "command_yaw",
    "pushes",
    "terrain",
    "morphology",
    *METRICS,
    *SPEEDS,
)
"""``command_yaw`` is the heading (rad) in ``heading`` mode, ω_z (rad/s) in ``yaw_rate`` mode."""
MARKDOWN_SPEEDS = ("lin_vel_x", "steady_lin_vel_x", "ang_vel_z", "steady_ang_vel_z")
"""The measured speeds in the Markdown table's order: v_x, then ω_z, each over the test and its end."""


def _rows(results: list[CommandResult]) -> list[dict[str, Any]]:
    policies = list({r.result.checkpoint: r.result for r in results}.values())  # one per checkpoint
    label = dict(zip((p.checkpoint for p in policies), model_labels(policies)))
    rows = []
    for r in results:
        c = r.entry.command
        common = {
            "model": label[r.result.checkpoint],
            "checkpoint": r.result.checkpoint,
            "command": r.entry.spec(),
            "command_mode": c.mode,
            "command_v_x": c.v_x,
            "command_v_y": c.v_y,
            "command_yaw": c.yaw,
            "pushes": r.entry.pushes,
            "terrain": r.result.protocol.terrain,
        }
        for m, v in zip(r.result.morphologies, r.velocities):
            metrics = {k: getattr(m, k) for k in METRICS}
            speeds = {k: getattr(v, k) for k in SPEEDS}
            rows.append({**common, "morphology": m.name, **metrics, **speeds})
    return rows


def sweep_markdown(results: list[CommandResult]) -> str:
    """One row per policy, command and morphology: Lin., Ang., the measured speeds, the falls."""
    p = results[0].result.protocol
    head = ["Model", "Command", "Morphology", "Lin.", "Ang.", "v_x", "v_x last 5 s", "ω_z", "ω_z last 5 s", "Falls"]
    lines = [
        "# Command sweep",
        "",
        f"{p.num_worlds} envs per morphology, {p.num_steps} control steps per command, {p.terrain} terrain; "
        "the evaluation protocol (deterministic actions, no randomization) under each command, written "
        f"`{COMMAND_FORM}` as `m2oe eval --commands` reads it: h = heading target "
        "(rad, along world X at h0), w = fixed yaw rate ω_z* (rad/s), push = pushes on as in training.",
        "",
        "Lin. = mean |v_x* − v_x| (m/s), Ang. = mean |ω_z* − ω_z| (rad/s), root frame; v_x (m/s) and ω_z "
        "(rad/s) are the measured means over the whole test and over its last 5 s; falls / episodes:",
        "",
        "| " + " | ".join(head) + " |",
        "|" + "---|" * len(head),
    ]
    rows = _rows(results)
    for row in rows:
        values = [row[k] for k in ("lin_vel_mae", "ang_vel_mae", *MARKDOWN_SPEEDS)]
        cells = [row["model"], f"`{row['command']}`", row["morphology"], *(f"{v:.3f}" for v in values)]
        lines.append("| " + " | ".join([*cells, f"{row['falls']}/{row['episodes']}"]) + " |")
    checkpoints = dict.fromkeys(f"- {row['model']}: `{row['checkpoint']}`" for row in rows)
    return "\n".join([*lines, "", "Checkpoints:", "", *checkpoints]) + "\n"


def sweep_csv(results: list[CommandResult]) -> str:
    buffer = io.StringIO()
    writer = csv.DictWriter(buffer, CSV_COLUMNS)
    writer.writeheader()
    writer.writerows(_rows(results))
    return buffer.getvalue()


def write_sweep_tables(
    results: list[CommandResult], out_dir: Path | str, gravity: float, backend: str
) -> tuple[Path, Path]:
    """The sweep's Markdown and CSV tables in ``out_dir``, named as Table III's
    (:func:`~m2oe.core.eval.tables.output_stem`) with the prefix ``sweep`` and the commands."""
    first = results[0].result
    entries = list(dict.fromkeys(r.entry for r in results))
    stem = output_stem(
        "sweep",
        list(dict.fromkeys(r.result.checkpoint for r in results)),
        [m.name for m in first.morphologies],
        first.protocol,
        [r.result.policy_kind for r in results],
        gravity,
        backend,
    )
    stem = f"{stem}_{name_part([e.spec() for e in entries], 'commands')}"
    md, csv_path = Path(out_dir) / f"{stem}.md", Path(out_dir) / f"{stem}.csv"
    atomic_write_text(md, sweep_markdown(results))
    atomic_write_text(csv_path, sweep_csv(results))
    return md, csv_path
