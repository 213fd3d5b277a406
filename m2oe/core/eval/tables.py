"""Table III from evaluation results: the Markdown table in the paper's layout, the CSV, and
output names that never collide (terrain, morphologies, checkpoints, sizes)."""

from __future__ import annotations

import csv
import hashlib
import io
import re
from pathlib import Path

from m2oe.core.eval.evaluation import EvalProtocol, EvalResult
from m2oe.core.io import atomic_write_text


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
        raise ValueError(
            f"results to tabulate together need the same morphologies and protocol; got {names} "
            f"under {len(protocols)} protocols"
        )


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
        f"{p.num_worlds} envs per morphology, {p.num_steps} control steps, command "
        f"{p.command.describe()}, {p.terrain} terrain{', pushes on' if p.pushes else ''}.",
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


CSV_COLUMNS = (
    "model",
    "checkpoint",
    "morphology",
    "terrain",
    "lin_vel_mae",
    "ang_vel_mae",
    "fall_rate",
    "lin_vel_xy_mae",
    "falls",
    "episodes",
    "env_steps",
)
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


def digest(text: str) -> str:
    """Ten hex digits of ``text``'s SHA-1: distinct texts give distinct names in practice."""
    return hashlib.sha1(text.encode()).hexdigest()[:10]


def name_part(items: list[str], noun: str, limit: int = 60) -> str:
    """``items`` joined by ``+`` for a file name, file-name-safe; where that changed an item
    (``实验一`` and ``实验二`` both become ``-``) a digest of the items is added, and past ``limit``
    characters their count and the digest replace them: one name per distinct list."""
    raw = "+".join(items)
    joined = "+".join(re.sub(r"[^A-Za-z0-9._-]+", "-", item) for item in items)
    if len(joined) > limit:
        return f"{len(items)}{noun}-{digest(raw)}"
    return joined if joined == raw else f"{joined}-{digest(raw)}"


def checkpoints_part(checkpoints: list[str]) -> str:
    """The checkpoints by run directory and file (``m2oe-20261213.model_000060``), readable, and a
    digest of their resolved paths: ``x/run/model_000002.pt`` and ``y/run/model_000002.pt`` differ."""
    paths = [Path(c).resolve() for c in checkpoints]
    names = [f"{p.parent.name}.{p.stem}" if p.parent.name else p.stem for p in paths]
    return f"{name_part(names, 'checkpoints', limit=48)}-{digest(chr(0).join(map(str, paths)))[:8]}"


def output_stem(
    prefix: str,
    checkpoints: list[str],
    morph_names: list[str],
    protocol: EvalProtocol,
    kinds: list[str],
    gravity: float,
    backend: str,
) -> str:
    """``<prefix>_<terrain>_<morphologies>_<policy kinds>_<checkpoints>_<envs>x<steps>_g<gravity>_<backend>[_seed<N>]``:
    one file name per distinct evaluation, so that evaluations of another terrain, morphology set,
    policy, checkpoint, size, gravity or backend written into one directory never overwrite each
    other (the same evaluation again replaces its own files).  Checkpoints are named by
    :func:`checkpoints_part`, gravity by the shortest text that reads back as the same float."""
    stem = (
        f"{prefix}_{name_part([protocol.terrain], 'terrains')}_{name_part(morph_names, 'morphs')}_{name_part(sorted(set(kinds)), 'kinds')}"
        f"_{checkpoints_part(checkpoints)}_{protocol.num_worlds}x{protocol.num_steps}_g{float(gravity)!r}"
        f"_{name_part([backend], 'backends')}"
    )
    return stem if protocol.seed == 0 else f"{stem}_seed{protocol.seed}"


def write_tables(results: list[EvalResult], out_dir: Path | str, gravity: float, backend: str) -> tuple[Path, Path]:
    """The Markdown and CSV tables in ``out_dir``, named by :func:`output_stem`, each written atomically."""
    _check_comparable(results)
    stem = output_stem(
        "eval",
        [r.checkpoint for r in results],
        [m.name for m in results[0].morphologies],
        results[0].protocol,
        [r.policy_kind for r in results],
        gravity,
        backend,
    )
    md, csv_path = Path(out_dir) / f"{stem}.md", Path(out_dir) / f"{stem}.csv"
    atomic_write_text(md, table_markdown(results))
    atomic_write_text(csv_path, table_csv(results))
    return md, csv_path
