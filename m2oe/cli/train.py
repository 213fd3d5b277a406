"""``m2oe train``: build the scene and the env, then hand them to the runner.

This is glue only: the scene comes from ``m2oe.backends.load(name).build(SceneSpec(...))``, the
env is :class:`m2oe.core.task.env.MultiMorphEnv`, and :class:`m2oe.core.learn.runner.Runner` does the rest.
Under ``torchrun`` every rank builds its own scene (seeded by rank) on its own GPU.

``--resume RUN_DIR`` continues the run in ``RUN_DIR`` from its latest checkpoint.  Options not
given on the command line are taken from the run's ``config.json``; options that are given must
agree with the checkpoint (a different ``--policy`` or ``--morphs`` is refused).
"""

from __future__ import annotations

import argparse
import json
import math
import time
from dataclasses import asdict, replace
from pathlib import Path
from typing import Any

import torch

from m2oe.core.learn.checkpoint import checkpoint_path, latest_checkpoint
from m2oe.core.learn.config import POLICY_KINDS, PolicyConfig, PPOConfig, RunnerConfig, from_dict
from m2oe.core.learn.distributed import Distributed, from_environment, rank_device

PAPER_MORPHS = ["minimal", "dragon", "tricycle"]
PAPER_NUM_ENVS = 2048
# options a resumed run takes from its config.json's "train" section unless given, with their defaults
RESUMABLE = {"policy": "m2oe", "morphs": PAPER_MORPHS, "envs": PAPER_NUM_ENVS, "backend": "newton", "seed": 0}
# `m2oe train` on a CPU, with no sizes given: a short real run that ends within minutes (the main job).
# It starts with action noise std 0.3 instead of rsl_rl's 1.0: random ±0.5 rad arm targets every
# 20 ms make the joint-acceleration and -velocity penalties dwarf the tracking terms, and a short
# run cannot shed them (tests/test_learning.py measures what 30 iterations learn from 0.3).
CPU_NUM_ENVS, CPU_ITERATIONS, CPU_INIT_NOISE_STD = 8, 60, 0.3


def add_parser(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser("train", help="train a multi-morphology locomotion policy with PPO")
    p.add_argument("--policy", choices=POLICY_KINDS, help="policy architecture (default: m2oe)")
    p.add_argument("--morphs", nargs="+", metavar="MORPH",
                   help="presets (minimal, dragon, tricycle) or module lists such as arm,arm,arm "
                        "or arm,arm,arm,arm:chain (default: minimal dragon tricycle)")  # fmt: skip
    p.add_argument("--envs", type=int, help="worlds, each holding every morphology "
                   f"(default: the paper's {PAPER_NUM_ENVS} on a GPU, {CPU_NUM_ENVS} on a CPU)")
    p.add_argument("--iterations", type=int, help="train until this iteration "
                   f"(default: the paper's 10000 on a GPU, {CPU_ITERATIONS} on a CPU)")
    p.add_argument("--device", help="cpu, cuda or cuda:N (default: cuda if available); a new run on a CPU "
                   f"also starts with action noise std {CPU_INIT_NOISE_STD} (see CPU_INIT_NOISE_STD)")
    p.add_argument("--backend", help="simulation backend, see `m2oe backends` (default: newton)")
    p.add_argument("--seed", type=int, help="seed of the run (default: 0)")
    p.add_argument("--out", type=Path, help="run directory (default: runs/<policy>-<time>)")
    p.add_argument("--resume", type=Path, metavar="RUN_DIR", help="continue the run in RUN_DIR")
    p.add_argument("--save-every", type=int, metavar="N", help="checkpoint every N iterations (default: 50)")
    p.add_argument("--keep-checkpoints", type=int, metavar="K",
                   help="keep only the K newest checkpoints (default: 0, keep every one)")
    p.add_argument("--max-minutes", type=float, metavar="M",
                   help="stop cleanly (checkpoint and report) after the iteration that crosses M minutes of "
                        "training; Ctrl-C and SIGTERM stop the same way (default: no limit)")  # fmt: skip
    p.set_defaults(func=run)


def build_env(morphs: list[str], num_envs: int, backend: str, device: str, task_cfg: Any) -> Any:
    """The multi-morphology env: one scene holding ``num_envs`` copies of every morphology."""
    # Imported here: the backend and the USD morphologies are heavy, and `m2oe --help` needs neither.
    from m2oe.backends import SceneSpec, load
    from m2oe.core.task.env import MultiMorphEnv
    from m2oe.morph import morphology_from_string

    morphologies = [morphology_from_string(m) for m in morphs]
    spec = SceneSpec(morphologies=morphologies, num_envs=num_envs, device=device, seed=task_cfg.seed)
    return MultiMorphEnv(load(backend).build(spec), task_cfg)


def _resolve(args: argparse.Namespace, saved: dict[str, Any]) -> dict[str, Any]:
    """Each resumable option: the command line's, else the resumed run's, else the default."""
    train = saved.get("train", {})
    return {k: v if (v := getattr(args, k)) is not None else train.get(k, default) for k, default in RESUMABLE.items()}


def _run_dir(args: argparse.Namespace, policy: str, dist: Distributed) -> Path:
    if args.resume is not None:
        return args.resume
    if args.out is not None:
        return args.out
    stamp = dist.all_gather_object(time.strftime("%Y%m%d-%H%M%S"))[0]  # every rank writes into rank 0's dir
    return Path("runs") / f"{policy}-{stamp}"


def run(args: argparse.Namespace) -> int:
    # Imported here: TensorBoard and the USD morphologies are slow to import; `m2oe --help` needs neither.
    from m2oe.core.learn.runner import Runner
    from m2oe.core.task.config import TaskConfig

    if args.max_minutes is not None and not (math.isfinite(args.max_minutes) and args.max_minutes > 0):
        raise ValueError(f"--max-minutes {args.max_minutes!r} is invalid; expected a number of minutes > 0")
    saved: dict[str, Any] = {}
    if args.resume is not None:
        config_path = args.resume / "config.json"
        if not config_path.exists():
            raise ValueError(f"--resume {str(args.resume)!r} is not a run directory (no config.json)")
        saved = json.loads(config_path.read_text())
    device = args.device or ("cuda" if torch.cuda.is_available() else "cpu")
    on_cpu = torch.device(device).type == "cpu"
    if on_cpu and not saved:
        args.envs = CPU_NUM_ENVS if args.envs is None else args.envs
        args.iterations = CPU_ITERATIONS if args.iterations is None else args.iterations
    if on_cpu:
        # The simulator steps on one thread; torch's intra-op threads then fight it and each other
        # (one thread updated the policy 5-10x faster than two on the 2-core CI machine).
        torch.set_num_threads(1)
    opts = _resolve(args, saved)
    dist = from_environment(device)
    device = rank_device(device, dist)

    policy_cfg = replace(from_dict(PolicyConfig, saved["policy"]) if saved else PolicyConfig(), kind=opts["policy"])
    if on_cpu and not saved:
        policy_cfg = replace(policy_cfg, init_noise_std=CPU_INIT_NOISE_STD)
    ppo_cfg = from_dict(PPOConfig, saved["ppo"]) if saved else PPOConfig()
    runner_fields = dict(saved["runner"]) if saved else {}
    runner_fields["seed"] = opts["seed"]
    if args.iterations is not None:
        runner_fields["max_iterations"] = args.iterations
    if args.save_every is not None:
        runner_fields["save_interval"] = args.save_every
    if args.keep_checkpoints is not None:
        runner_fields["keep_checkpoints"] = args.keep_checkpoints
    runner_cfg = from_dict(RunnerConfig, runner_fields)

    run_dir = _run_dir(args, opts["policy"], dist)
    checkpoint = latest_checkpoint(run_dir) if args.resume is not None else None
    saved_task = saved.get("train", {}).get("task")
    task_cfg = replace(TaskConfig(**saved_task) if saved_task else TaskConfig(), seed=opts["seed"] + dist.rank)
    env = build_env(opts["morphs"], opts["envs"], opts["backend"], device, task_cfg)
    train_record = {**opts, "device": device, "task": asdict(task_cfg)}
    try:
        runner = Runner(env, policy_cfg, ppo_cfg, runner_cfg, run_dir, dist, extra_config={"train": train_record})
        if checkpoint is not None:
            runner.load(checkpoint)
            if dist.is_main:
                print(f"resuming {run_dir} from {checkpoint.name} (iteration {runner.iteration})")
        if dist.is_main:
            print(f"run directory: {run_dir}")
        runner.learn(max_minutes=args.max_minutes)
        if dist.is_main:
            print(f"checkpoint: {checkpoint_path(run_dir, runner.iteration)}")
    finally:
        env.close()
        dist.shutdown()
    return 0
