"""Does ``m2oe train`` use its threads?  Iteration time per thread count, and training throughput
against the bare physics rate of as many threads, at the main job's size.

    python bench/threads.py                        # 1 thread, then every usable core
    python bench/threads.py --threads 1 2 --iterations 20 --envs 64

For each thread count, back to back: the bare rate, ``scene.step()`` of the training scene (the
three presets, physics randomization on, standing at their held default targets) on the fastest
CPU backend, in one process, best of ``--rounds`` rounds of 20 steps; then ``m2oe train --threads
N`` with the CPU defaults into a temporary run directory (as many processes as share the worlds
evenly, ``m2oe/cli/ranks.py``), and the medians of rank 0's ``progress.csv`` timing columns over
iterations 5 to the last (the first ones warm up).  Rates count robots: every world holds one
robot of each preset.  A script, not a timed test; ``bench/RESULTS.md`` holds its numbers, with the
load average printed beside them (other work on a shared machine slows threads most).
"""

from __future__ import annotations

import argparse
import csv
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from m2oe.backends.base import usable_cores

FIRST_TIMED = 5  # the first iteration whose time counts


def bare_rate(threads: int, envs: int, rounds: int, steps: int = 20) -> float:
    """Robot-steps per second of ``scene.step()`` on ``threads`` threads, best of ``rounds``."""
    from m2oe.backends import PhysicsRandomization, SceneSpec, load
    from m2oe.backends.registry import fastest
    from m2oe.morph import PRESETS

    spec = SceneSpec(list(PRESETS.values()), envs, randomization=PhysicsRandomization(), threads=threads)
    scene = load(fastest("cpu")[0]).build(spec)
    try:
        best = 0.0
        for _ in range(rounds):
            start = time.perf_counter()
            for _ in range(steps):
                scene.step()
            best = max(best, len(PRESETS) * envs * steps / (time.perf_counter() - start))
        return best
    finally:
        scene.close()


def train_timing(threads: int, envs: int, iterations: int, seed: int) -> dict[str, float]:
    """Medians of ``m2oe train --threads N``'s collect, update and iteration seconds, and its
    robot-transitions per second."""
    with tempfile.TemporaryDirectory() as tmp:
        run = Path(tmp) / "run"
        command = ["train", "--device", "cpu", "--envs", str(envs), "--iterations", str(iterations)]
        command += ["--threads", str(threads), "--seed", str(seed), "--out", str(run)]
        subprocess.run([sys.executable, "-m", "m2oe.cli", *command], check=True, stdout=subprocess.DEVNULL)
        with (run / "progress.csv").open(newline="") as f:
            rows = [r for r in csv.DictReader(f) if int(r["iteration"]) >= FIRST_TIMED]
    collect = statistics.median(float(r["perf/collect_s"]) for r in rows)
    update = statistics.median(float(r["perf/update_s"]) for r in rows)
    iteration = statistics.median(float(r["perf/collect_s"]) + float(r["perf/update_s"]) for r in rows)
    fps = statistics.median(float(r["perf/fps"]) for r in rows)
    return {"collect": collect, "update": update, "iteration": iteration, "fps": fps}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--threads", type=int, nargs="+", default=sorted({1, usable_cores()}))
    parser.add_argument("--envs", type=int, default=64)
    parser.add_argument("--iterations", type=int, default=20)
    parser.add_argument("--rounds", type=int, default=5)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    if args.iterations < FIRST_TIMED:
        parser.error(f"--iterations {args.iterations}: expected at least {FIRST_TIMED}")
    print(
        f"{args.envs} worlds x 3 presets, {usable_cores()} usable cores; medians of iterations {FIRST_TIMED}-{args.iterations}"
    )
    print(
        "| threads | load (1 min) | bare robot-steps/s | collect (s) | update (s) | iteration (s) | "
        "robot-transitions/s | training / bare | speed-up |"
    )
    print("|---|---|---|---|---|---|---|---|---|")
    first = None
    for threads in args.threads:
        load = os.getloadavg()[0]
        bare = bare_rate(threads, args.envs, args.rounds)
        timing = train_timing(threads, args.envs, args.iterations, args.seed)
        first = first or timing["iteration"]
        print(
            f"| {threads} | {load:.1f}-{os.getloadavg()[0]:.1f} | {bare:,.0f} | {timing['collect']:.2f} | "
            f"{timing['update']:.2f} | {timing['iteration']:.2f} | {timing['fps']:,.0f} | "
            f"{timing['fps'] / bare:.2f} | {first / timing['iteration']:.2f}x |",
            flush=True,
        )


if __name__ == "__main__":
    main()
