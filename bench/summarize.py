"""pytest-benchmark JSON → a section of ``bench/RESULTS.md``: one table for one machine.

    python bench/summarize.py RUN.json [RUN.json ...]

Several files (``run_gpu.sh`` writes one per size) are merged into one table; they must come from
the same device.
Rates are count / median seconds of one call (``extra_info``, written by the benchmarks).  An
env is a world holding the three presets; robot-steps count its three robots.  The targets of
issue 7 are checked at 2048 worlds when a run has that size; they are reported, never asserted.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

ORDER = ("raw_step", "env_step", "policy_act", "policy_update", "ppo_iteration")
TARGET_WORLDS = 2048
COLUMNS = (
    "benchmark",
    "worlds",
    "policy",
    "batch",
    "median ms",
    "env-steps/s",
    "robot-steps/s",
    "samples/s",
    "env/raw",
    "update share",
)


def si(x: float | None) -> str:
    """``1234567`` → ``1.23M``."""
    if x is None:
        return ""
    for scale, suffix in ((1e6, "M"), (1e3, "k")):
        if x >= scale:
            return f"{x / scale:.3g}{suffix}"
    return f"{x:.3g}"


def fraction(x: float | None) -> str:
    return "" if x is None else f"{x:.2f}"


def milliseconds(seconds: float) -> str:
    ms = seconds * 1e3
    return f"{ms:.3g}" if ms < 100 else f"{ms:,.0f}"


def kind(bench: dict) -> str:
    return bench["name"].split("[")[0].removeprefix("test_")


def row(bench: dict) -> list[str]:
    x = bench["extra_info"]
    return [
        kind(bench),
        str(x["worlds"]),
        x.get("policy", ""),
        str(x.get("batch", "")),
        milliseconds(bench["stats"]["median"]),
        si(x.get("env_steps_per_s")),
        si(x.get("robot_steps_per_s")),
        si(x.get("samples_per_s")),
        fraction(x.get("ratio_to_raw")),
        fraction(x.get("update_share")),
    ]


def targets(benches: list[dict]) -> list[str]:
    at = [b for b in benches if b["extra_info"]["worlds"] == TARGET_WORLDS]
    if not at:
        return []

    def check(ok: bool) -> str:
        return "met" if ok else "**missed**"

    lines = [f"Targets at {TARGET_WORLDS} worlds × three presets (reported, not asserted):", ""]
    for b in at:
        x = b["extra_info"]
        if kind(b) == "env_step" and "ratio_to_raw" in x:
            ratio = x["ratio_to_raw"]
            lines.append(f"- env step / raw stepping = {ratio:.2f} (≥ 0.85: {check(ratio >= 0.85)})")
        if kind(b) == "ppo_iteration":
            share, rate = x["update_share"], x["robot_steps_per_s"]
            lines.append(
                f"- {x['policy']}: PPO update {share:.0%} of an iteration (≤ 20 %: {check(share <= 0.2)}); "
                f"iteration {si(rate)} robot-steps/s (≥ 600k: {check(rate >= 6e5)})"
            )
    return lines + [""]


def section(runs: list[dict]) -> str:
    first = runs[0]
    info, commit = first["machine_info"]["m2oe"], first["commit_info"]
    devices = {(r["machine_info"]["m2oe"]["card"], r["machine_info"]["m2oe"]["device"]) for r in runs}
    if len(devices) > 1:
        raise ValueError(f"these runs come from different devices {sorted(devices)}; summarize each on its own")
    benches = sorted(
        [b for r in runs for b in r["benchmarks"]],
        key=lambda b: (b["extra_info"]["worlds"], ORDER.index(kind(b)), b["extra_info"].get("policy", "")),
    )
    overflowed = max((b["extra_info"].get("overflow_worlds", 0) for b in benches), default=0)
    lines = [
        f"## {info['card']} ({info['device']}), {first['datetime'][:16].replace('T', ' ')} UTC",
        "",
        f"newton {info['newton']}, warp {info['warp']}, mujoco-warp {info['mujoco_warp']}, torch {info['torch']}; "
        f"commit {commit.get('id', '?')[:8]}{' (dirty tree)' if commit.get('dirty') else ''}; "
        f"worlds whose MuJoCo-Warp buffers overflowed during a benchmark: {overflowed}.",
        "",
        "| " + " | ".join(COLUMNS) + " |",
        "|" + "---|" * len(COLUMNS),
        *("| " + " | ".join(row(b)) + " |" for b in benches),
        "",
        *targets(benches),
    ]
    return "\n".join(lines)


def main(paths: list[str]) -> int:
    if not paths:
        print(__doc__, file=sys.stderr)
        return 2
    print(section([json.loads(Path(p).read_text()) for p in paths]), end="")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
