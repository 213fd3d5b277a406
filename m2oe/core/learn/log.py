"""The training log: ``progress.csv`` (one row per iteration) and ``report.md`` (first against last
iterations, per morphology).  TensorBoard events are written by the runner through torch's
``SummaryWriter``."""

from __future__ import annotations

import csv
import io
import math
from pathlib import Path
from typing import Any

import numpy as np

from m2oe.core.io import atomic_write_text


class CsvLog:
    """``progress.csv``: one row per iteration.  Columns are the union of every row's keys; when a
    new one appears (a reward term first reported), the file is rewritten with the wider header."""

    def __init__(self, path: Path) -> None:
        self.path = path
        self.rows: list[dict[str, Any]] = []
        self.columns: list[str] = []

    def resume(self, up_to_iteration: int) -> None:
        """Reload the rows of a resumed run, dropping those after the checkpoint's iteration."""
        if not self.path.exists():
            return
        self.columns, rows = read_progress(self.path)
        self.rows = [r for r in rows if int(r["iteration"]) <= up_to_iteration]
        self._rewrite()

    def append(self, row: dict[str, Any]) -> None:
        self.rows.append(row)
        new = [k for k in row if k not in self.columns]
        if new or not self.path.exists():
            self.columns += new
            self._rewrite()
            return
        with self.path.open("a", newline="") as f:
            csv.DictWriter(f, self.columns, restval="").writerow(row)

    def _rewrite(self) -> None:
        buffer = io.StringIO()
        writer = csv.DictWriter(buffer, self.columns, restval="")
        writer.writeheader()
        writer.writerows(self.rows)
        atomic_write_text(self.path, buffer.getvalue())


def read_progress(path: Path) -> tuple[list[str], list[dict[str, Any]]]:
    """The columns and whole rows of the progress log at ``path`` (none where there is none
    yet), refused in one line where it is not a log ``m2oe train`` writes: a field over the csv
    module's 128 KiB limit, text it cannot decode."""
    if not path.exists():
        return [], []
    try:
        with path.open(newline="") as f:
            reader = csv.DictReader(f)
            return list(reader.fieldnames or []), [r for r in reader if _whole(r)]
    except (csv.Error, UnicodeDecodeError) as exc:
        raise ValueError(f"{str(path)!r} is not a progress log of `m2oe train` ({exc})") from exc


def _whole(row: dict[str, Any]) -> bool:
    """A row written completely: every column there (a kill mid-append leaves a partial last row,
    which the resumed run writes again) and an integer iteration."""
    return None not in row and None not in row.values() and str(row.get("iteration", "")).isdigit()


def _cell(row: dict[str, Any], key: str) -> float:
    value = row.get(key)
    return math.nan if value is None or value == "" else float(value)


def _nanmean(values: list[float]) -> float:
    """The mean of the finite ``values``, NaN (without numpy's warning) where there are none."""
    finite = [v for v in values if math.isfinite(v)]
    return sum(finite) / len(finite) if finite else math.nan


def window_summary(rows: list[dict[str, Any]], morph: str) -> dict[str, float]:
    """Over consecutive iterations ``rows``: per-step rollout reward and tracking errors (means of
    the iterations' means) and the fall share (falls / ended episodes, NaN if none ended)."""
    out = {
        name: _nanmean([_cell(r, f"rollout/{name}/{morph}") for r in rows])
        for name in ("reward", "lin_vel_error", "ang_vel_error")
    }
    episodes = float(np.nansum([_cell(r, f"rollout/episodes/{morph}") for r in rows]))
    falls = float(np.nansum([_cell(r, f"rollout/falls/{morph}") for r in rows]))
    out["episodes"] = episodes
    out["fall_share"] = falls / episodes if episodes > 0 else math.nan
    return out


def _span(rows: list[dict[str, Any]]) -> str:
    return f"{int(rows[0]['iteration'])}–{int(rows[-1]['iteration'])}"


NO_EPISODE_ENDED = "–"  # a window in which no episode ended has no fall share


def _shown(value: float, spec: str) -> str:
    """``value`` formatted by ``spec``, or :data:`NO_EPISODE_ENDED` where it is undefined (NaN)."""
    return format(value, spec) if math.isfinite(value) else NO_EPISODE_ENDED


def training_report(rows: list[dict[str, Any]], morph_names: list[str], title: str, window: int | None = None) -> str:
    """Markdown: per morphology, the first and the last ``window`` iterations compared (default a
    third of the run, at most 10): per-step rollout reward, tracking errors at the commands being
    trained on, and the share of ended episodes that failed.  Whole windows, not episode returns,
    so that short runs and random initial episode lengths do not flatter the result."""
    if not rows:
        return f"# {title}\n\nNo iteration ran.\n"
    w = window or max(1, min(10, len(rows) // 3))
    first, last = rows[:w], rows[-w:]
    lines = [
        f"# {title}",
        "",
        f"First iterations {_span(first)} vs last iterations {_span(last)} ({w} each); rollout means per "
        "control step under the training commands; fall share = episodes ended by a failure / episodes ended "
        f"({NO_EPISODE_ENDED}: no episode ended in that window).",
        "",
        "| morphology | metric | first | last | change |",
        "|---|---|---|---|---|",
    ]
    verdicts = []
    for morph in morph_names:
        a, b = window_summary(first, morph), window_summary(last, morph)
        for key, label in (
            ("reward", "reward per step"),
            ("lin_vel_error", "|v_x − v_x*| (m/s)"),
            ("ang_vel_error", "|ω_z − ω_z*| (rad/s)"),
            ("fall_share", "fall share"),
        ):
            lines.append(
                f"| {morph} | {label} | {_shown(a[key], '.4g')} | {_shown(b[key], '.4g')} "
                f"| {_shown(b[key] - a[key], '+.4g')} |"
            )
        lines.append(f"| {morph} | episodes ended | {a['episodes']:.0f} | {b['episodes']:.0f} | |")
        rose = b["reward"] > a["reward"]
        falls_ok = not (b["fall_share"] > a["fall_share"])  # NaN (no episode ended) is not a rise
        verdicts.append(
            f"- {morph}: per-step reward {'rose' if rose else 'did not rise'} "
            f"({_shown(a['reward'], '.4g')} → {_shown(b['reward'], '.4g')}); fall share "
            f"{'did not rise' if falls_ok else 'rose'} ({_shown(a['fall_share'], '.3g')} → {_shown(b['fall_share'], '.3g')})"
        )
    return "\n".join(lines + ["", *verdicts]) + "\n"
