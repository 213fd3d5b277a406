"""``m2oe train``: build the scene and the env, then hand them to the runner.

This is glue only: the scene comes from ``m2oe.backends.load(name).build(SceneSpec(...))``, the
env is :class:`m2oe.core.task.env.MultiMorphEnv`, and :class:`m2oe.core.learn.runner.Runner` does the rest.
Under ``torchrun`` every rank builds its own scene (seeded by rank) on its own GPU; on the CPU a
run of several threads starts its own ranks, one a core, splitting ``--envs`` (:mod:`m2oe.cli.ranks`).

``--resume RUN_DIR`` continues the run in ``RUN_DIR`` from its latest checkpoint.  Options not
given on the command line are taken from the run's ``config.json``; options that are given must
agree with the checkpoint (a different ``--policy`` or ``--morphs`` is refused).

No run is lost or mixed (:mod:`m2oe.cli.rundir`): ``--out`` must be new or empty (``--force``
moves an old run aside), ``--resume`` writes only into its own directory, a damaged latest
checkpoint is named and resumed past only with ``--resume-from-intact``, and every refusal comes
before a scene is built.
"""

from __future__ import annotations

import argparse
import copy
import math
from contextlib import ExitStack
from dataclasses import asdict, replace
from pathlib import Path
from typing import Any

import torch

from m2oe.backends.base import usable_cores
from m2oe.backends.spec import LUNAR_GRAVITY, MAX_GRAVITY
from m2oe.cli import overrides
from m2oe.cli.checks import check_backend, check_morphs, check_output_dir, gravity_argument
from m2oe.cli.memory import check_recording_memory, check_training_memory, policy_bytes
from m2oe.cli.ranks import launch, run_processes
from m2oe.cli.rundir import (
    RunLock,
    check_new_run_dir,
    check_resumable,
    default_run_dir,
    load_run_config,
    locked_tree,
    move_aside,
    resume_checkpoint,
)
from m2oe.cli.train_config import (
    CPU_INIT_NOISE_STD,
    CPU_ITERATIONS,
    CPU_LEARNING_EPOCHS,
    CPU_NUM_ENVS,
    PAPER_NUM_ENVS,
    build_configs,
    drawn_morphs,
    known_good_names,
    resolve_options,
)
from m2oe.core.learn.checkpoint import checkpoint_path, remove_interrupted_writes
from m2oe.core.learn.config import LOGGERS, RunnerConfig
from m2oe.core.learn.distributed import Distributed, from_environment, rank_device
from m2oe.core.learn.policies import policy_kinds
from m2oe.core.learn.stop import stop_status
from m2oe.core.validation import finite


def add_parser(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser("train", help="train a multi-morphology locomotion policy with PPO")
    p.add_argument("--policy", choices=policy_kinds(), help="policy architecture (default: m2oe)")
    p.add_argument(
        "--morphs",
        nargs="+",
        metavar="MORPH",
        help="presets (minimal, dragon, tricycle) or module lists such as arm,arm,arm "
        "or arm,arm,arm,arm:chain (default: minimal dragon tricycle)",
    )
    p.add_argument(
        "--envs",
        type=int,
        help="worlds, each holding every morphology, of the whole run (under torchrun: of each rank) "
        f"(default: the paper's {PAPER_NUM_ENVS} on a GPU, {CPU_NUM_ENVS} on a CPU)",
    )
    p.add_argument(
        "--iterations",
        type=int,
        help=f"train until this iteration (default: the paper's 10000 on a GPU, {CPU_ITERATIONS} on a CPU)",
    )
    p.add_argument(
        "--device",
        help="cpu, cuda or cuda:N (default: cuda if available); a new run on a CPU also starts with "
        f"action noise std {CPU_INIT_NOISE_STD} and updates in {CPU_LEARNING_EPOCHS} epochs (see CPU_LEARNING_EPOCHS)",
    )
    p.add_argument(
        "--backend",
        help="simulation backend, see `m2oe backends` (default: the installed backend that declares the "
        "highest throughput on the device: mujoco on a CPU where the plugin is installed, newton on a GPU)",
    )
    p.add_argument(
        "--terrain",
        metavar="KIND",
        help="the ground, a terrain kind of `m2oe terrains` (flat, wave, rough, a plugin's), parameters as "
        "KIND:NAME=VALUE,… e.g. rough:amplitude=0.1,seed=3; sets task.terrain (default: flat)",
    )
    p.add_argument("--seed", type=int, help="seed of the run: runner.seed and task.seed (default: 0)")
    p.add_argument(
        "--threads",
        type=int,
        metavar="N",
        help="CPU threads for the simulator and torch, runner.threads; on the CPU the run trains in as "
        "many processes as share its worlds evenly, one a core; one seed and thread count give "
        "the same run (default: every core this process may use; a resumed run keeps its own, "
        "1 for runs from before the setting)",
    )
    p.add_argument(
        "--gravity",
        type=gravity_argument,
        metavar="G",
        help=f"moon, earth or m/s² along −z (default: moon, {LUNAR_GRAVITY} m/s², as the paper's code)",
    )
    p.add_argument("--out", type=Path, help="run directory (default: runs/<policy>-<time>)")
    p.add_argument("--resume", type=Path, metavar="RUN_DIR", help="continue the run in RUN_DIR")
    p.add_argument(
        "--resume-from-intact",
        action="store_true",
        help="with --resume: if the latest checkpoint is damaged, set it aside (*.damaged) and resume "
        "from the newest intact one",
    )
    p.add_argument(
        "--force",
        action="store_true",
        help="with --out: move an existing run directory aside (to DIR.old-<time>, nothing is deleted) "
        "and start a new run there",
    )
    p.add_argument(
        "--save-every",
        type=int,
        metavar="N",
        help=f"checkpoint every N iterations (default: {RunnerConfig.save_interval})",
    )
    p.add_argument(
        "--keep-checkpoints",
        type=int,
        metavar="K",
        help="keep only the K newest checkpoints (default: 0, keep every one)",
    )
    p.add_argument(
        "--logger",
        choices=LOGGERS,
        help="where metrics go besides progress.csv: tensorboard, or tensorboard and Weights & Biases "
        "(wandb: the optional extra m2oe[wandb]; a resumed run continues its W&B run) (default: tensorboard)",
    )
    p.add_argument(
        "--video-every",
        type=int,
        metavar="N",
        help="every N iterations, render a clip of env 0's next runner.video_steps steps into videos/ and "
        "log it to TensorBoard (and W&B) (default: 0, no videos)",
    )
    p.add_argument(
        "--max-minutes",
        type=float,
        metavar="M",
        help="stop cleanly (checkpoint and report) after the iteration that crosses M minutes of "
        "training; Ctrl-C and SIGTERM stop the same way (default: no limit)",
    )
    p.add_argument(
        "--config",
        type=Path,
        metavar="FILE",
        help="a TOML (.toml) or YAML (.yaml, .yml) file of config sections (policy, ppo, runner, task) "
        "setting any of their fields; over the options above (default: none)",
    )
    p.add_argument(
        "--set",
        nargs="+",
        action="extend",
        metavar="KEY=VALUE",
        help="set any config field by its dotted key, over --config, e.g. task.actions.arm_scale=0.1 "
        "ppo.entropy_coef=0.001 runner.save_interval=50 policy.gate_temperature=0.5; "
        "--print-config lists every key (default: none)",
    )
    p.add_argument(
        "--print-config",
        action="store_true",
        help="print the resolved config (policy, ppo, runner, task) as YAML, which --config reads "
        "back, and exit without building a scene",
    )
    p.set_defaults(func=run)


def build_env(
    morphs: list[str],
    num_worlds: int,
    backend: str,
    device: str,
    task_cfg: Any,
    gravity: float,
    threads: int | None = None,
) -> Any:
    """The multi-morphology env: one scene holding ``num_worlds`` copies of every morphology on the
    task's terrain, under ``gravity`` m/s², stepped on ``threads`` CPU threads (None: the backend's
    choice)."""
    # Imported here: the backend and the USD morphologies are heavy, and `m2oe --help` needs neither.
    from m2oe.backends import SceneSpec, TerrainSpec, load
    from m2oe.core.task.env import MultiMorphEnv
    from m2oe.morph import morphology_from_string

    morphologies = [morphology_from_string(m) for m in morphs]
    spec = SceneSpec(
        morphologies=morphologies,
        num_worlds=num_worlds,
        terrain=TerrainSpec(task_cfg.terrain),
        device=device,
        seed=task_cfg.seed,
        gravity=gravity,
        randomization=task_cfg.randomization,
        threads=threads,
    )
    return MultiMorphEnv(load(backend).build(spec), task_cfg)


def _check_options(opts: dict[str, Any], resumed: Path | None) -> list[Any]:
    """The morphologies of the resolved options, each option checked as the command line's are:
    a resumed run takes them from its ``config.json``, which may have been edited by hand."""
    where = "" if resumed is None else f" (from {str(resumed / 'config.json')!r})"
    envs, morphs, gravity = opts["envs"], opts["morphs"], opts["gravity"]
    if not (isinstance(envs, int) and not isinstance(envs, bool) and envs >= 1):
        raise ValueError(f"--envs {envs!r}{where}: expected a positive integer")
    if not (isinstance(morphs, list) and morphs and all(isinstance(m, str) for m in morphs)):
        raise ValueError(f"--morphs {morphs!r}{where}: expected a list of morphology names")
    if not (finite(gravity) and 0 < gravity <= MAX_GRAVITY):
        raise ValueError(f"--gravity {gravity!r}{where}: expected m/s² in (0, {MAX_GRAVITY:g}]")
    if not isinstance(opts["backend"], str):
        raise ValueError(f"--backend {opts['backend']!r}{where}: expected a backend's name")
    check_backend("--backend", opts["backend"])
    return check_morphs("--morphs", morphs)


def _run_dir(args: argparse.Namespace, policy: str, dist: Distributed) -> Path:
    """Where the run writes: a resumed run's own directory, ``--out`` (new or empty, unless
    ``--force``), or a new ``runs/<policy>-<time>`` (rank 0's choice, for every rank)."""
    if args.resume is not None:
        if args.out is not None and args.out.resolve() != args.resume.resolve():
            raise ValueError(
                f"--out {str(args.out)!r} conflicts with --resume {str(args.resume)!r}: a resumed run "
                "writes into its own directory; drop --out"
            )
        if args.force:
            raise ValueError("--force moves an existing --out directory aside; it does not combine with --resume")
        return check_output_dir("--resume", args.resume)  # a run continues only where it may write
    if args.resume_from_intact:
        raise ValueError("--resume-from-intact applies only with --resume RUN_DIR")
    if args.out is not None:
        check_new_run_dir(args.out, args.force)
        return args.out
    return Path(dist.all_gather_object(str(default_run_dir(policy)))[0])


def _fastest_backends(device: str, dist: Distributed) -> list[str]:
    """The backends that declare a throughput on ``device`` (:func:`m2oe.backends.registry.fastest`),
    fastest first, said in one line with what every backend declared; each one left out is one
    line naming it."""
    from m2oe.backends.registry import fastest

    name, rates, notes = fastest(device)
    if dist.is_main:
        for note in notes:
            print(note)
        declared = ", ".join(f"{n} {r:,.0f}" for n, r in sorted(rates.items(), key=lambda kv: -kv[1]))
        print(f"backend: {name}, the fastest declared on {device} (worlds/s: {declared}); --backend picks another")
    return sorted(rates, key=lambda n: (-rates[n], n))


def _build_on_first(
    candidates: list[str],
    opts: dict[str, Any],
    worlds: int,
    device: str,
    task_cfg: Any,
    dist: Distributed,
    threads: int,
) -> Any:
    """The env of ``worlds`` worlds on the first of the ``candidates`` backends that builds the scene: one whose build
    fails is left out with one line naming it, and the next-fastest is tried (the last one's
    failure is the run's).  ``opts["backend"]`` becomes the one that built."""

    def build(backend: str) -> Any:
        env = build_env(opts["morphs"], worlds, backend, device, task_cfg, opts["gravity"], threads=threads)
        opts["backend"] = backend
        return env

    for backend, following in zip(candidates, candidates[1:]):
        try:
            return build(backend)
        except Exception as exc:  # the plugin's failure, whatever it is: the next backend may build
            if dist.is_main:
                why = " ".join(str(exc).split())[:300]
                print(
                    f"left out {backend!r}: it failed to build the scene ({type(exc).__name__}: {why}); trying {following!r}"
                )
    return build(candidates[-1])


def _claim(run_dir: Path, args: argparse.Namespace, dist: Distributed, claims: ExitStack) -> None:
    """On the main rank: lock the directory for this run, moving an old run aside first
    (``--force``) only while holding that run's lock, so that a run still training there is
    refused rather than moved; then delete the temporary files of writes a killed run left."""
    if not dist.is_main:
        return
    if args.force and run_dir.is_dir():
        with locked_tree(run_dir):
            moved = move_aside(run_dir)
        if moved is not None:
            print(f"moved the existing {run_dir} aside to {moved}")
    claims.enter_context(RunLock(run_dir))
    if args.resume is None:  # checked again under the lock: another run may have started there meanwhile
        check_new_run_dir(run_dir, force=False)
    for tmp in remove_interrupted_writes(run_dir):
        print(f"removed {tmp.name}, left by an interrupted write")


def run(args: argparse.Namespace) -> int:
    """``m2oe train``; the run directory stays locked until training ends, however it ends."""
    launch_args = copy.deepcopy(args)  # what the ranks of a run in several processes start from
    with ExitStack() as claims:
        return _train(args, launch_args, claims)


def _train(args: argparse.Namespace, launch_args: argparse.Namespace, claims: ExitStack) -> int:
    # Imported here: TensorBoard and the USD morphologies are slow to import; `m2oe --help` needs neither.
    from m2oe.backends.standing import check_morphologies
    from m2oe.core.learn.runner import Runner

    if args.max_minutes is not None and not (math.isfinite(args.max_minutes) and args.max_minutes > 0):
        raise ValueError(f"--max-minutes {args.max_minutes!r} is invalid; expected a number of minutes > 0")
    saved: dict[str, Any] = {}
    if args.resume is not None:
        saved = load_run_config(args.resume)
        saved_envs = saved.get("train", {}).get("envs")
        if args.envs is not None and saved_envs is not None and args.envs != saved_envs:
            raise ValueError(
                f"--envs {args.envs}: the run in {str(args.resume)!r} has {saved_envs} worlds and a resumed "
                "run keeps them (its checkpoint holds every world's state); drop --envs"
            )
    device = args.device or ("cuda" if torch.cuda.is_available() else "cpu")
    on_cpu = torch.device(device).type == "cpu"
    if on_cpu and not saved:
        args.envs = CPU_NUM_ENVS if args.envs is None else args.envs
        args.iterations = CPU_ITERATIONS if args.iterations is None else args.iterations
    configs = build_configs(args, saved, on_cpu)
    if args.print_config:
        print(overrides.to_yaml(configs), end="")
        return 0
    policy_cfg, ppo_cfg, runner_cfg, task_cfg = (configs[k] for k in ("policy", "ppo", "runner", "task"))
    distribution = configs.pop("morphs")
    if runner_cfg.logger == "wandb":
        from m2oe.core.learn.wandb_log import check_wandb_ready

        check_wandb_ready()  # the package and an API key, before a scene is built
    opts = {**resolve_options(args, saved), "policy": policy_cfg.kind, "seed": runner_cfg.seed}  # --set may name them
    opts["morphs"] = drawn_morphs(opts["morphs"], distribution, opts["seed"])
    dist = from_environment(device)
    device = rank_device(device, dist)
    candidates = [opts["backend"]] if opts["backend"] is not None else _fastest_backends(device, dist)
    opts["backend"] = candidates[0]
    morphologies = _check_options(opts, args.resume)
    split = getattr(args, "split_worlds", False)  # a rank m2oe started: --envs counts every rank's worlds
    processes = dist.world_size
    if on_cpu and not dist.enabled:
        processes = run_processes(saved, runner_cfg.threads, opts["envs"], args.resume)
    if split and opts["envs"] % processes:
        raise ValueError(f"--envs {opts['envs']}: expected a multiple of the run's {processes} processes")
    worlds = opts["envs"] // processes if split or not dist.enabled else opts["envs"]  # this process's
    threads = max(1, runner_cfg.threads // processes)  # this process's
    check_morphologies(morphologies, device=device, gravity=opts["gravity"], known_good=known_good_names())
    policy_memory = policy_bytes(policy_cfg, morphologies, task_cfg.observations)
    check_training_memory(opts["envs"], morphologies, device, runner_cfg.num_steps_per_env, policy_memory)
    if runner_cfg.video_interval > 0:  # a clip keeps its frames until written
        from m2oe.viz.video import STRIDE

        check_recording_memory("runner.video_steps", runner_cfg.video_steps, morphologies, 1 / STRIDE)
    transitions = worlds * len(morphologies) * runner_cfg.num_steps_per_env
    if ppo_cfg.num_mini_batches > transitions:
        raise ValueError(
            f"ppo.num_mini_batches {ppo_cfg.num_mini_batches}: a rollout of {worlds} worlds x "
            f"{len(morphologies)} morphologies x {runner_cfg.num_steps_per_env} steps holds {transitions} "
            "transitions, too few for that many minibatches; use fewer, or more --envs or runner.num_steps_per_env"
        )
    if dist.is_main and not split:
        spread = f", in {processes} processes of {worlds} worlds each" if processes > 1 else ""
        print(f"threads: {runner_cfg.threads} of {usable_cores()} usable cores{spread}; --threads N pins the run to N")

    run_dir = _run_dir(args, opts["policy"], dist)
    if not split:  # the ranks this process starts train under its claim
        _claim(run_dir, args, dist, claims)  # locked first: no other run may write while checkpoints are chosen
    checkpoint = None
    if args.resume is not None:
        checkpoint = resume_checkpoint(run_dir, args.resume_from_intact, set_aside_damaged=dist.is_main)
        check_resumable(checkpoint, configs, morphologies, processes, run_dir)
    if processes > 1 and not split and not dist.enabled:  # every refusal above came once, from here
        if args.resume is None:
            launch_args.out, launch_args.force = run_dir, False  # claimed, any old run moved aside
        return launch(launch_args, processes)
    task_cfg = replace(task_cfg, seed=task_cfg.seed + dist.rank)
    env = _build_on_first(candidates, opts, worlds, device, task_cfg, dist, threads=threads)
    train_record = {**opts, "device": device, "task": asdict(task_cfg), "distribution": asdict(distribution)}
    if split:
        train_record["split_worlds"] = True
    try:
        callbacks = []
        if runner_cfg.video_interval > 0:
            from m2oe.viz.clips import TrainingClips

            callbacks.append(TrainingClips(runner_cfg.video_interval, runner_cfg.video_steps))
        runner = Runner(
            env,
            policy_cfg,
            ppo_cfg,
            runner_cfg,
            run_dir,
            dist,
            extra_config={"train": train_record},
            callbacks=callbacks,
        )
        if checkpoint is not None:
            runner.load(checkpoint)
            if dist.is_main:
                print(f"resuming {run_dir} from {checkpoint.name} (iteration {runner.iteration})")
        if dist.is_main:
            print(f"run directory: {run_dir}")
        runner.learn(max_minutes=args.max_minutes)
        if dist.is_main:
            report = run_dir / "report.md"
            print(report.read_text(), end="")
            print(f"checkpoint: {checkpoint_path(run_dir, runner.iteration)}")
            print(f"report: {report}")
    finally:
        env.close()
        dist.shutdown()
    return stop_status(runner.stop_reason)
