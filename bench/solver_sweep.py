"""MuJoCo-Warp solver settings against the default: how much faster, how far off (issue 14, point 4).

    python bench/solver_sweep.py [--device cuda:0] [--worlds 2048] [--steps 200] [--out sweep.md]

Every candidate (``CANDIDATES``: fewer solver and line-search iterations, a looser tolerance, the
elliptic cone, Euler integration) builds the same scene: ``--worlds`` worlds of the three presets
on flat ground, lunar gravity.  It then runs the same open-loop drive targets from the same start:
arm joints swinging around the standing pose, wheels at ±5 rad/s.  The first ``ACCURACY_WORLDS``
worlds' root positions, joint positions and forward speeds are compared with those of the default
settings at every step.  The table gives:

* *control steps/s*: synchronized wall-clock rate of ``scene.step()`` after warm-up (CUDA graph on
  a GPU); CPU rates are noise on a shared machine;
* *max root drift*: the largest distance between a robot's root and its place under the default
  settings, over all steps, robots and morphologies (m);
* *max joint error*: the same for joint angles (rad);
* *speed error*: mean |v_x − v_x(default)| of the roots over the last half of the run (m/s);
* *standing sag*: how far the roots sank while every target holds the standing pose for the
  first ``STAND_STEPS`` steps (m), the default's own in the first row.

A candidate is "kept accuracy" when its drift stays under ``DRIFT_TOLERANCE`` and its speed error
under ``SPEED_TOLERANCE``: a policy sees no difference smaller than its observation noise.  Contacts
make trajectories chaotic over long runs, so the comparison covers a few seconds only.
"""

from __future__ import annotations

import argparse
import math
import time
from pathlib import Path
from typing import Any

import torch

CANDIDATES: dict[str, dict[str, Any]] = {
    "default": {},
    "default, again": {},  # the noise floor: a second run of the same settings
    "iterations 20, ls 10": {"iterations": 20, "ls_iterations": 10},
    "iterations 10, ls 5": {"iterations": 10, "ls_iterations": 5},
    "iterations 5, ls 3": {"iterations": 5, "ls_iterations": 3},
    "tolerance 1e-6": {"tolerance": 1e-6},
    "elliptic cone": {"cone": "elliptic"},
    "euler integrator": {"integrator": "euler"},
}
ACCURACY_WORLDS = 4
STAND_STEPS = 50
DRIFT_TOLERANCE = 0.01  # m
SPEED_TOLERANCE = 0.02  # m/s


def drive_targets(group: Any, step: int, dt: float) -> torch.Tensor:
    """Open-loop targets ``[W, m, J]``: the standing pose for ``STAND_STEPS`` steps, then limb joints
    swinging ±0.2 rad at 0.5 Hz around it and the wheels at +5 / −5 rad/s in turns of 2 s."""
    W, m = group.num_worlds, group.morphology.num_modules
    limb, wheel = (torch.as_tensor(k, device=group.device) for k in group.joint_masks())
    q0 = torch.zeros(m, group.num_joints, device=group.device)
    q0[:, : group.morphology.joints_per_module] = torch.as_tensor(group.morphology.default_joint_pos)
    targets = torch.where(limb, q0, 0.0).expand(W, m, -1).clone()
    if step >= STAND_STEPS:
        t = (step - STAND_STEPS) * dt
        phase = torch.arange(group.num_joints, device=group.device, dtype=torch.float32)
        targets += torch.where(limb, 0.2 * torch.sin(2 * math.pi * 0.5 * t + phase), 0.0)
        targets = torch.where(wheel, 5.0 if int(t / 2.0) % 2 == 0 else -5.0, targets)
    return targets


def rollout(spec_kwargs: dict[str, Any], options: dict[str, Any], steps: int) -> dict[str, Any]:
    """Run the open-loop drive; the accuracy worlds' trajectories and the timed rate."""
    from m2oe.backends import SceneSpec, load
    from m2oe.morph import DRAGON, MINIMAL, TRICYCLE

    t0 = time.perf_counter()
    scene = load("newton").build(SceneSpec([MINIMAL, DRAGON, TRICYCLE], solver=options, **spec_kwargs))
    build_s = time.perf_counter() - t0
    device = scene.device
    roots, joints, speeds, seconds = [], [], [], 0.0
    try:
        start_height = torch.stack([g.root_pos_w[:ACCURACY_WORLDS, 2] for g in scene.groups]).clone()
        sag = torch.zeros(len(scene.groups), ACCURACY_WORLDS, device=device)
        for step in range(steps):
            for g in scene.groups:
                g.set_targets(drive_targets(g, step, scene.control_dt))
            if device.type == "cuda":
                torch.cuda.synchronize(device)
            tick = time.perf_counter()
            scene.step()
            if device.type == "cuda":
                torch.cuda.synchronize(device)
            if step >= 3:  # after warm-up (kernel loads, first launches)
                seconds += time.perf_counter() - tick
            a = slice(0, ACCURACY_WORLDS)
            roots.append(torch.stack([g.root_pos_w[a] for g in scene.groups]).clone())
            joints.append(torch.cat([g.joint_pos[a].flatten(1) for g in scene.groups], dim=1).clone())
            speeds.append(torch.stack([g.root_lin_vel_b[a, 0] for g in scene.groups]).clone())
            if step < STAND_STEPS:
                sag = torch.maximum(sag, start_height - roots[-1][..., 2])
        nonfinite = int(sum(int(g.nonfinite.sum()) for g in scene.groups))
    finally:
        scene.close()
    return {
        "roots": torch.stack(roots),
        "joints": torch.stack(joints),
        "speeds": torch.stack(speeds),
        "rate": (steps - 3) / seconds if seconds > 0 else float("nan"),
        "sag": float(sag.max()),
        "build_s": build_s,
        "nonfinite": nonfinite,
    }


def compare(run: dict[str, Any], reference: dict[str, Any]) -> dict[str, float]:
    half = run["speeds"].shape[0] // 2
    return {
        "drift": float((run["roots"] - reference["roots"]).norm(dim=-1).max()),
        "joint": float((run["joints"] - reference["joints"]).abs().max()),
        "speed": float((run["speeds"][half:] - reference["speeds"][half:]).abs().mean()),
    }


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--device", default="cpu")
    parser.add_argument("--worlds", type=int, default=ACCURACY_WORLDS, help=f"at least {ACCURACY_WORLDS}")
    parser.add_argument("--steps", type=int, default=200, help="control steps of 20 ms (default: 200, 4 s)")
    parser.add_argument("--only", nargs="+", choices=list(CANDIDATES), help="candidates to run (default: all)")
    parser.add_argument("--out", help="also write the table to this Markdown file")
    args = parser.parse_args()
    if args.worlds < ACCURACY_WORLDS or args.steps <= STAND_STEPS:
        parser.error(f"--worlds must be >= {ACCURACY_WORLDS} and --steps > {STAND_STEPS}")
    if args.device == "cpu":
        torch.set_num_threads(1)
    import warp as wp

    wp.config.quiet = True
    spec = {"num_worlds": args.worlds, "device": args.device}
    names = ["default", *[n for n in (args.only or CANDIDATES) if n != "default"]]
    reference = rollout(spec, CANDIDATES["default"], args.steps)
    card = torch.cuda.get_device_name(args.device) if args.device.startswith("cuda") else "CPU"
    lines = [
        f"{args.worlds} worlds x (Minimal, Dragon, Tricycle), {args.steps} control steps, {card}; accuracy "
        f"over the first {ACCURACY_WORLDS} worlds against the default settings",
        "",
        "| settings | control steps/s | robot-steps/s | × default | max root drift (m) | max joint error (rad) "
        "| speed error (m/s) | standing sag (m) | non-finite | kept accuracy |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for name in names:
        run = reference if name == "default" else rollout(spec, CANDIDATES[name], args.steps)
        err = compare(run, reference)
        kept = err["drift"] < DRIFT_TOLERANCE and err["speed"] < SPEED_TOLERANCE and run["nonfinite"] == 0
        lines.append(
            f"| {name} | {run['rate']:.1f} | {run['rate'] * 3 * args.worlds:,.0f} | "
            f"{run['rate'] / reference['rate']:.2f} | {err['drift']:.4f} | {err['joint']:.4f} | "
            f"{err['speed']:.4f} | {run['sag']:.4f} | {run['nonfinite']} | {'yes' if kept else 'no'} |"
        )
        print(lines[-1], flush=True)
    table = "\n".join(lines) + "\n"
    print("\n" + table)
    if args.out:
        Path(args.out).write_text(table)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
