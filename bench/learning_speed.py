"""How fast M2oE learns on a CPU: train for fixed wall-clock budgets, then Table III on two simulators.

    python bench/learning_speed.py                      # budgets of 10 and 30 minutes
    python bench/learning_speed.py --minutes 10 30 --out runs/learning-speed

One run of ``m2oe train`` with the CPU defaults (the fastest installed backend, the three presets,
M2oE, seed 0) is stopped by ``--max-minutes`` at the first budget and resumed up to each later one
(the minutes count training only, not scene building), so every budget's checkpoint lies on one
learning curve.  Then ``m2oe eval`` runs the paper's protocol — the (0.8, 0) m/s command, heading
along world X, deterministic actions, no randomization — at 8 worlds × 500 steps, once on Newton
and once on the training backend, for the untrained policy (the run's seed, before any update)
and every budget's checkpoint, all from the same initial state.  It prints Table III's Lin.
(mean |v_x − v_x*|, m/s) and Ang. (mean |ω_z − ω_z*|, rad/s) per preset, and the fall rate.

Targets on the 2-core CPU (issue 21): after 10 minutes every preset's Lin. ≤ 0.50, after 30
minutes every preset ≤ 0.30 and their average ≤ 0.22.  This is a script, not a timed test: it
takes the budgets plus about five minutes of evaluation.  ``bench/RESULTS.md`` holds its numbers.
"""

from __future__ import annotations

import argparse
import csv
import json
import subprocess
import sys
from pathlib import Path

PRESETS = ("minimal", "dragon", "tricycle")
TARGETS = {10.0: (0.50, None), 30.0: (0.30, 0.22)}  # minutes: (every preset's Lin. at most, average at most)


def m2oe(*args: str) -> None:
    """Run ``m2oe ARGS`` in this Python, failing loudly."""
    subprocess.run([sys.executable, "-m", "m2oe.cli", *args], check=True)


def untrained_checkpoint(config: dict, out: Path) -> Path:
    """The run's policy before any update: a runner built from the run's ``config.json``, saved unlearned."""
    import torch

    from m2oe.cli.train import build_env
    from m2oe.core.learn.config import PPOConfig, RunnerConfig, from_dict
    from m2oe.core.learn.policies import policy_config_from_dict
    from m2oe.core.learn.runner import Runner
    from m2oe.core.task.config import TaskConfig

    torch.set_num_threads(1)
    train = config["train"]
    env = build_env(train["morphs"], 1, train["backend"], "cpu", TaskConfig(**train["task"]), train["gravity"])
    try:
        runner = Runner(
            env,
            policy_config_from_dict(config["policy"]),
            from_dict(PPOConfig, config["ppo"]),
            from_dict(RunnerConfig, config["runner"]),
        )
        path = out / "untrained.pt"
        runner.save(path)
    finally:
        env.close()
    return path


def evaluate(checkpoints: list[Path], backend: str, out: Path) -> dict[tuple[str, str], dict[str, float]]:
    """Table III of every checkpoint on ``backend``: ``{(checkpoint stem, morphology): row}``."""
    table_dir = out / f"eval-{backend}"
    table_dir.mkdir(parents=True, exist_ok=True)
    m2oe("eval", *map(str, checkpoints), "--backend", backend, "--envs", "8", "--steps", "500", "--out", str(table_dir))
    rows: dict[tuple[str, str], dict[str, float]] = {}
    for path in table_dir.glob("*.csv"):
        for row in csv.DictReader(path.open()):
            rows[(Path(row["checkpoint"]).stem, row["morphology"])] = {
                k: float(row[k]) for k in ("lin_vel_mae", "ang_vel_mae", "fall_rate")
            }
    return rows


def report(
    tables: dict[str, dict[tuple[str, str], dict[str, float]]], stages: list[tuple[str, str]]
) -> tuple[str, list[str]]:
    """A Markdown table (a row per backend and stage, Lin./Ang. per preset) and the targets' verdicts."""
    head = (
        "| backend | policy | " + " | ".join(f"{p} Lin. / Ang." for p in PRESETS) + " | average Lin. / Ang. | falls |"
    )
    lines = [head, "|" + "---|" * (len(PRESETS) + 4)]
    verdicts = []
    for backend, rows in tables.items():
        for label, stem in stages:
            cells = [rows[(stem, m)] for m in (*PRESETS, "average")]
            text = " | ".join(f"{c['lin_vel_mae']:.3f} / {c['ang_vel_mae']:.3f}" for c in cells)
            lines.append(f"| {backend} | {label} | {text} | {cells[-1]['fall_rate']:.0%} |")
            minutes = float(label.split()[0]) if label[0].isdigit() else None
            if backend == "newton" and minutes in TARGETS:
                each, average = TARGETS[minutes]
                worst = max(c["lin_vel_mae"] for c in cells[:-1])
                ok = worst <= each and (average is None or cells[-1]["lin_vel_mae"] <= average)
                goal = f"every preset ≤ {each}" + (f", average ≤ {average}" if average else "")
                verdicts.append(
                    f"{label}: worst preset {worst:.3f}, average {cells[-1]['lin_vel_mae']:.3f} "
                    f"(target {goal}): {'met' if ok else 'missed'}"
                )
    return "\n".join(lines), verdicts


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--minutes", type=float, nargs="+", default=[10.0, 30.0], help="budgets (default: 10 30)")
    parser.add_argument("--out", type=Path, default=Path("runs/learning-speed"), help="new directory for everything")
    parser.add_argument("--train-args", nargs=argparse.REMAINDER, default=[], help="passed on to m2oe train")
    args = parser.parse_args()
    budgets = sorted(args.minutes)
    if not budgets or budgets[0] <= 0:
        parser.error(f"--minutes {args.minutes}: expected positive budgets")
    if args.out.exists():
        parser.error(f"--out {str(args.out)!r} exists; give a new directory")
    run = args.out / "run"
    checkpoints, spent = [], 0.0
    for budget in budgets:
        resume = ["--resume", str(run)] if checkpoints else ["--out", str(run), *args.train_args]
        m2oe("train", *resume, "--iterations", "100000", "--max-minutes", f"{budget - spent:g}")
        spent = budget
        latest = max(run.glob("model_*.pt"))
        kept = args.out / f"{budget:g}min.pt"
        kept.write_bytes(latest.read_bytes())  # --keep-checkpoints may prune it later
        checkpoints.append(kept)
    stages = [("untrained", "untrained")] + [(f"{b:g} min", f"{b:g}min") for b in budgets]
    config = json.loads((run / "config.json").read_text())
    all_checkpoints = [untrained_checkpoint(config, args.out), *checkpoints]
    backends = dict.fromkeys(["newton", config["train"]["backend"]])
    tables = {name: evaluate(all_checkpoints, name, args.out) for name in backends}
    table, verdicts = report(tables, stages)
    text = f"# Learning speed\n\n{table}\n\n" + "\n".join(f"- {v}" for v in verdicts) + "\n"
    (args.out / "learning_speed.md").write_text(text)
    print(text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
