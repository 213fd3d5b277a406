"""Table III in Markdown from `m2oe eval` CSV files, beside the paper's numbers.

    python scripts/results_table.py results/table3-cpu/eval/table3_flat_*_newton.csv [--paper] [--seeds]

Every CSV row is one policy on one morphology (`m2oe/core/eval/tables.py`); a row per policy is
printed with Lin. (mean |v_x − v_x*|, m/s) and Ang. (mean |ω_z − ω_z*|, rad/s) for each morphology
and their average, and the fall rate over all episodes.  ``--paper`` adds the paper's Table III.
``--seeds`` adds, per policy kind (a row label ``kind (run)``, as `m2oe eval` names the runs of a
kind evaluated together), the mean ± std over its runs (sample std, ``ddof=1``), falls summed.
"""

from __future__ import annotations

import argparse
import csv
import statistics
from pathlib import Path

PAPER = {  # Table III of the paper: (Lin., Ang.) per morphology and the average
    "JointMLP (paper)": {"minimal": (0.1938, 0.5897), "dragon": (0.4276, 0.6457), "tricycle": (0.9454, 0.6281)},
    "Transformer (paper)": {"minimal": (0.2547, 0.6489), "dragon": (0.1087, 0.6491), "tricycle": (0.1361, 0.6516)},
    "M2oE (paper)": {"minimal": (0.1464, 0.1977), "dragon": (0.0989, 0.2100), "tricycle": (0.1257, 0.1445)},
}
PAPER_AVERAGE = {
    "JointMLP (paper)": (0.5223, 0.6212),
    "Transformer (paper)": (0.1665, 0.6499),
    "M2oE (paper)": (0.1237, 0.1841),
}


def read(paths: list[Path]) -> tuple[list[str], dict[str, dict[str, dict[str, str]]]]:
    """``(morphologies in file order, {model: {morphology or 'average': row}})``; a model label
    that several checkpoints share (one kind evaluated one run at a time) is told apart by the
    checkpoint's run directory, as `m2oe eval` labels the runs of a kind evaluated together."""
    morphs: list[str] = []
    rows = [row for path in paths for row in csv.DictReader(path.open())]
    checkpoints: dict[str, set[str]] = {}
    for row in rows:
        checkpoints.setdefault(row["model"], set()).add(row["checkpoint"])
    table: dict[str, dict[str, dict[str, str]]] = {}
    for row in rows:
        if row["morphology"] != "average" and row["morphology"] not in morphs:
            morphs.append(row["morphology"])
        model = row["model"]
        if len(checkpoints[model]) > 1:
            model = f"{model} ({Path(row['checkpoint']).parent.name})"
        table.setdefault(model, {})[row["morphology"]] = row
    return morphs, table


def seed_rows(morphs: list[str], table: dict[str, dict[str, dict[str, str]]]) -> list[str]:
    """One ``kind, mean ± std over N seeds`` row per policy kind with more than one run."""
    kinds: dict[str, list[dict[str, dict[str, str]]]] = {}
    for model, rows in table.items():
        kinds.setdefault(model.split(" (")[0], []).append(rows)
    lines = []
    for kind, runs in kinds.items():
        if len(runs) < 2:
            continue

        def spread(morph: str, key: str) -> str:
            values = [float(r[morph][key]) for r in runs]
            return f"{statistics.mean(values):.3f} ± {statistics.stdev(values):.3f}"

        cells = [f"{spread(m, 'lin_vel_mae')} / {spread(m, 'ang_vel_mae')}" for m in morphs]
        cells.append(f"**{spread('average', 'lin_vel_mae')} / {spread('average', 'ang_vel_mae')}**")
        falls = sum(int(r["average"]["falls"]) for r in runs)
        episodes = sum(int(r["average"]["episodes"]) for r in runs)
        cells.append(f"{falls} / {episodes} ({falls / episodes:.0%})")
        lines.append(f"| {kind}, mean ± std over {len(runs)} seeds | " + " | ".join(cells) + " |")
    return lines


def markdown(morphs: list[str], table: dict[str, dict[str, dict[str, str]]], paper: bool, seeds: bool = False) -> str:
    head = ["model", *(f"{m} Lin. / Ang." for m in morphs), "average Lin. / Ang.", "falls / episodes"]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for model, rows in table.items():
        cells = [f"{float(rows[m]['lin_vel_mae']):.3f} / {float(rows[m]['ang_vel_mae']):.3f}" for m in morphs]
        avg = rows["average"]
        cells.append(f"**{float(avg['lin_vel_mae']):.3f} / {float(avg['ang_vel_mae']):.3f}**")
        cells.append(f"{avg['falls']} / {avg['episodes']} ({float(avg['fall_rate']):.0%})")
        lines.append(f"| {model} | " + " | ".join(cells) + " |")
    if seeds:
        lines += seed_rows(morphs, table)
    if paper and set(morphs) <= {"minimal", "dragon", "tricycle"}:
        for model, values in PAPER.items():
            cells = [f"{values[m][0]:.4f} / {values[m][1]:.4f}" for m in morphs]
            lin, ang = PAPER_AVERAGE[model]
            lines.append(f"| {model} | " + " | ".join(cells) + f" | {lin:.4f} / {ang:.4f} | – |")
    return "\n".join(lines)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("csv", nargs="+", type=Path, help="CSV files written by m2oe eval")
    parser.add_argument("--paper", action="store_true", help="add the paper's Table III rows")
    parser.add_argument("--seeds", action="store_true", help="add each policy kind's mean ± std over its runs")
    args = parser.parse_args()
    print(markdown(*read(args.csv), args.paper, args.seeds))


if __name__ == "__main__":
    main()
