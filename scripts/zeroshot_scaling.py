"""The embodiment-scaling curve of the zero-shot study (docs/results.md, "Zero-shot to unseen
morphologies"): the held-out suite's error against the number of morphologies each policy was
trained on, read from the CSVs that `m2oe eval CKPT --suite zeroshot` writes (one or more
policies each, all under one protocol).  Prints the table and draws the figure:

    python scripts/zeroshot_scaling.py results/zeroshot-suite/suite_zeroshot_*_16x1000_mujoco.csv \
        --figure docs/figures/zeroshot_scaling.png

A policy's training morphologies are its "seen" rows, so K is their count; unseen Lin. and the
fall shares are means over the suite's morphologies the policy could drive.  The figure draws a
line per policy kind and checkpoint file name (``model_001900``), so the runs' two stages can be
drawn side by side.
"""

from __future__ import annotations

import argparse
import csv
from pathlib import Path
from statistics import mean


def summarize(paths: list[Path]) -> list[dict]:
    """One row per checkpoint, ordered by policy kind and K."""
    runs: dict[str, list[dict]] = {}
    for path in paths:
        for row in csv.DictReader(path.open()):
            runs.setdefault(row["checkpoint"], []).append(row)
    protocols = {(r["num_worlds"], r["num_steps"]) for rows in runs.values() for r in rows}
    if len(protocols) != 1:
        raise SystemExit(f"the CSVs mix protocols {sorted(protocols)}; give runs evaluated alike")
    out = []
    for checkpoint, rows in runs.items():
        seen = [r for r in rows if r["seen"] == "True"]
        unseen = [r for r in rows if r["seen"] == "False"]
        if not seen or not unseen:
            raise SystemExit(f"{checkpoint}: needs seen and unseen rows; got {len(seen)} and {len(unseen)}")
        out.append(
            {
                "model": rows[0]["model"],
                "checkpoint": checkpoint,
                "trained_on": len(seen),
                "seen_lin": mean(float(r["lin_vel_mae"]) for r in seen),
                "unseen_lin": mean(float(r["lin_vel_mae"]) for r in unseen),
                "unseen_ang": mean(float(r["ang_vel_mae"]) for r in unseen),
                "unseen_falls": mean(float(r["fall_rate"]) for r in unseen),
                "worst_falls": max(float(r["fall_rate"]) for r in unseen),
                "unseen_count": len(unseen),
            }
        )
    return sorted(out, key=lambda r: (r["model"], r["trained_on"], r["checkpoint"]))


def markdown(rows: list[dict]) -> str:
    lines = [
        "| model | checkpoint | trained on | seen Lin. | unseen Lin. | unseen / seen | unseen Ang. "
        "| unseen fall share (worst) |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        lines.append(
            f"| {r['model']} | `{r['checkpoint']}` | {r['trained_on']} | {r['seen_lin']:.4f} | {r['unseen_lin']:.4f} | "
            f"{r['unseen_lin'] / r['seen_lin']:.2f} | {r['unseen_ang']:.4f} | "
            f"{r['unseen_falls']:.3f} ({r['worst_falls']:.3f}) |"
        )
    return "\n".join(lines) + "\n"


def figure(rows: list[dict], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    def series(row: dict) -> str:  # one line: a policy kind at one checkpoint (its file's name)
        return f"{row['model']} {Path(row['checkpoint']).stem}"

    fig, ax = plt.subplots(figsize=(5.5, 3.6))
    for name in dict.fromkeys(series(r) for r in rows):
        mine = [r for r in rows if series(r) == name]
        ks = [r["trained_on"] for r in mine]
        (line,) = ax.plot(ks, [r["unseen_lin"] for r in mine], "o-", label=f"{name}: unseen")
        ax.plot(ks, [r["seen_lin"] for r in mine], "s--", color=line.get_color(), alpha=0.6, label=f"{name}: seen")
    ax.set_xscale("log", base=2)
    ax.set_xticks(sorted({r["trained_on"] for r in rows}), [str(k) for k in sorted({r["trained_on"] for r in rows})])
    ax.set_xlabel("training morphologies (same robot budget)")
    ax.set_ylabel("Lin. (m/s)")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=120)
    plt.close(fig)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("csvs", nargs="+", type=Path, help="suite CSVs of `m2oe eval CKPT --suite zeroshot`")
    parser.add_argument("--figure", type=Path, help="where to draw the curve (PNG)")
    args = parser.parse_args(argv)
    rows = summarize(args.csvs)
    print(markdown(rows), end="")
    if args.figure is not None:
        figure(rows, args.figure)
        print(f"wrote {args.figure}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
