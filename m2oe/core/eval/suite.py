"""A zero-shot suite evaluation: Table III's protocol on a checkpoint's trained ("seen")
morphologies and on a held-out suite ("unseen"), in scenes of at most ``batch`` morphologies
(every world holds one robot of each, on its own terrain layer), with a seen/unseen summary.

Morphologies a policy cannot drive (more modules than a fixed-module-count kind was trained on,
or module types its tokens do not name) are left out of its rows with one line saying why.
"""

from __future__ import annotations

import csv
import dataclasses
import io
from dataclasses import dataclass
from typing import Any, Callable

import numpy as np

from m2oe.core.eval.evaluation import EvalProtocol, MorphologyResult, evaluate, evaluation_env
from m2oe.core.eval.inference import TrainedPolicy
from m2oe.core.eval.sweep import VelocityStatistics, steady_from

SUITE_BATCH = 8
"""Morphologies per evaluation scene: each is a terrain layer of every world."""


@dataclass
class SuiteResult:
    """One policy's rows: each morphology's result, and which of them it was trained on.

    ``lin_vel_x`` is the mean root-frame v_x each morphology drove at (m/s): under a forward
    command, a Lin. above the command's speed is a robot driving backwards, and the sign shows it."""

    policy_kind: str
    checkpoint: str
    protocol: EvalProtocol
    rows: list[MorphologyResult]
    seen: set[str]
    modules: dict[str, int]
    refused: list[str]
    lin_vel_x: dict[str, float] = dataclasses.field(default_factory=dict)


def suite_rows(trained: TrainedPolicy, morphs: list[str], max_modules: int | None) -> tuple[list[str], list[str]]:
    """The morphologies of ``morphs`` the policy can drive, and a line for each it cannot."""
    from m2oe.morph import morphology_from_string

    keep, refused = [], []
    for text in dict.fromkeys(morphs):
        m = morphology_from_string(text)
        try:
            trained.layout.check_drives([m])
        except ValueError as exc:
            refused.append(f"{trained.kind} ({trained.path}): {m.name} refused, {exc}")
            continue
        if max_modules is not None and m.num_modules > max_modules:
            refused.append(
                f"{trained.kind} ({trained.path}): {m.name} refused, {m.num_modules} modules; "
                f"this kind drives at most the {max_modules} it was trained on"
            )
        else:
            keep.append(text)
    return keep, refused


def evaluate_suite(
    trained: list[TrainedPolicy],
    protocol: EvalProtocol,
    suite: list[str],
    build_scene: Callable[[list[TrainedPolicy], list[str]], Any],
    batch: int = SUITE_BATCH,
    progress: bool = False,
) -> list[SuiteResult]:
    """Each policy on its trained morphologies and on ``suite``, in scenes of ``batch`` morphologies
    built by ``build_scene(policies, morphs)``."""
    from m2oe.morph import morphology_from_string

    out = []
    for t in trained:
        limit = t.max_modules if t.spec.fixed_module_count else None
        morphs, refused = suite_rows(t, list(t.train_morphs) + list(suite), limit)
        rows: list[MorphologyResult] = []
        lin_vel_x: dict[str, float] = {}
        for start in range(0, len(morphs), batch):
            scene = build_scene([t], morphs[start : start + batch])
            try:
                env = evaluation_env(scene, t, protocol)
                speeds = VelocityStatistics(env.morph_ids, env.morph_names, steady_from(protocol, env.dt))
                rows += evaluate(env, t, protocol, progress=progress, observers=(speeds,)).morphologies
                lin_vel_x.update((v.name, v.lin_vel_x) for v in speeds.results())
            finally:
                scene.close()
        seen = {morphology_from_string(m).name for m in t.train_morphs}
        modules = {morphology_from_string(m).name: morphology_from_string(m).num_modules for m in morphs}
        out.append(SuiteResult(t.kind, str(t.path), protocol, rows, seen, modules, refused, lin_vel_x))
    return out


def _mean(rows: list[MorphologyResult], key: str) -> float:
    return float(np.mean([getattr(r, key) for r in rows])) if rows else float("nan")


CSV_COLUMNS = (
    ("model", "checkpoint", "num_worlds", "num_steps", "morphology", "modules", "seen")
    + tuple(f.name for f in dataclasses.fields(MorphologyResult) if f.name != "name")
    + ("lin_vel_x",)
)
"""A row per policy and morphology: what a script needs to compare runs (the scaling curve)."""


def suite_csv(results: list[SuiteResult]) -> str:
    """The rows of :func:`suite_markdown`, one per policy and morphology, as CSV."""
    buffer = io.StringIO()
    writer = csv.DictWriter(buffer, CSV_COLUMNS)
    writer.writeheader()
    for r in results:
        for m in r.rows:
            row = dataclasses.asdict(m)
            name = row.pop("name")
            writer.writerow(
                {
                    "model": r.policy_kind,
                    "checkpoint": r.checkpoint,
                    "num_worlds": r.protocol.num_worlds,
                    "num_steps": r.protocol.num_steps,
                    "morphology": name,
                    "modules": r.modules[name],
                    "seen": name in r.seen,
                    **row,
                    "lin_vel_x": r.lin_vel_x.get(name, float("nan")),
                }
            )
    return buffer.getvalue()


def suite_markdown(results: list[SuiteResult], suite_name: str) -> str:
    """Per policy: Lin., Ang. and the fall share per morphology, then the seen/unseen averages."""
    p = results[0].protocol
    lines = [
        f"# Zero-shot suite `{suite_name}`",
        "",
        f"{p.num_worlds} envs per morphology, {p.num_steps} control steps, command {p.command.describe()}, "
        f"{p.terrain} terrain. Lin. = mean |v_x* − v_x| (m/s), Ang. = mean |ω_z* − ω_z| (rad/s), v_x = the mean v_x "
        "driven (m/s, root frame); seen = trained on.",
    ]
    for r in results:
        lines += ["", f"## {r.policy_kind}: `{r.checkpoint}`", ""]
        lines += [
            "| morphology | modules | seen | Lin. | Ang. | v_x | fall share (falls/episodes) |",
            "|---|---|---|---|---|---|---|",
        ]
        for m in r.rows:
            lines.append(
                f"| {m.name} | {r.modules[m.name]} | {'seen' if m.name in r.seen else 'unseen'} | {m.lin_vel_mae:.4f} | "
                f"{m.ang_vel_mae:.4f} | {r.lin_vel_x.get(m.name, float('nan')):.3f} | {m.fall_rate:.4f} ({m.falls}/{m.episodes}) |"
            )
        seen = [m for m in r.rows if m.name in r.seen]
        unseen = [m for m in r.rows if m.name not in r.seen]
        lines += ["", "| summary | morphologies | Lin. | Ang. | fall share |", "|---|---|---|---|---|"]
        for label, group in (("seen", seen), ("unseen", unseen)):
            lines.append(
                f"| {label} | {len(group)} | {_mean(group, 'lin_vel_mae'):.4f} | {_mean(group, 'ang_vel_mae'):.4f} | "
                f"{_mean(group, 'fall_rate'):.4f} |"
            )
        if seen and unseen:
            lines.append(f"\nunseen / seen Lin.: {_mean(unseen, 'lin_vel_mae') / _mean(seen, 'lin_vel_mae'):.2f}")
        lines += [f"\n{line}" for line in r.refused]
    return "\n".join(lines) + "\n"
