"""Table III in Markdown from `m2oe eval` CSV files, beside the paper's numbers.

    python scripts/results_table.py results/table3-cpu/eval/table3_flat_*_newton.csv [--paper]

Every CSV row is one policy on one morphology (`m2oe/core/eval/tables.py`); a row per policy is
printed with Lin. (mean |v_x − v_x*|, m/s) and Ang. (mean |ω_z − ω_z*|, rad/s) for each morphology
and their average, and the fall rate over all episodes.  ``--paper`` adds the paper's Table III.
"""

from __future__ import annotations

import argparse
import csv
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
    """``(morphologies in file order, {model: {morphology or 'average': row}})``."""
    morphs: list[str] = []
    table: dict[str, dict[str, dict[str, str]]] = {}
    for path in paths:
        for row in csv.DictReader(path.open()):
            if row["morphology"] != "average" and row["morphology"] not in morphs:
                morphs.append(row["morphology"])
            table.setdefault(row["model"], {})[row["morphology"]] = row
    return morphs, table


def markdown(morphs: list[str], table: dict[str, dict[str, dict[str, str]]], paper: bool) -> str:
    head = ["model", *(f"{m} Lin. / Ang." for m in morphs), "average Lin. / Ang.", "falls / episodes"]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for model, rows in table.items():
        cells = [f"{float(rows[m]['lin_vel_mae']):.3f} / {float(rows[m]['ang_vel_mae']):.3f}" for m in morphs]
        avg = rows["average"]
        cells.append(f"**{float(avg['lin_vel_mae']):.3f} / {float(avg['ang_vel_mae']):.3f}**")
        cells.append(f"{avg['falls']} / {avg['episodes']} ({float(avg['fall_rate']):.0%})")
        lines.append(f"| {model} | " + " | ".join(cells) + " |")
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
    args = parser.parse_args()
    print(markdown(*read(args.csv), args.paper))


if __name__ == "__main__":
    main()
