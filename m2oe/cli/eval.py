"""``m2oe eval CHECKPOINT [CHECKPOINT …]``: the paper's test protocol on trained policies, Table III
as output, one row per checkpoint (all evaluated on one scene, each from the same initial state).

``--terrain wave`` is the zero-shot wave-terrain test of Fig. 8 (any kind of ``m2oe terrains``
runs the same way); ``--morphs`` evaluates other
morphologies (an unseen module count, zero-shot).  On a GPU the protocol is the paper's (64 envs
× 3000 steps); on a CPU, where that takes half an hour, it is 16 envs × 1000 steps (one full
20 s episode each: 3 minutes on a shared 2-core CPU); ``--envs``/``--steps`` choose.  The table is printed and
written to ``--out`` as Markdown and CSV, named by terrain, morphologies, checkpoints and sizes so
that evaluations never overwrite each other.

``--commands`` runs the same protocol under each of a list of commands (``0.4 0.8 1.2``: forward
at those speeds; ``0,0,w0.5``: turning in place at 0.5 rad/s; ``0.8,push``: with pushes) and
``--sweep`` under the default list; one table then holds Lin., Ang., the falls and the measured
mean v_x and ω_z (whole test and last 5 s) per command and morphology.
"""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path
from typing import Any

import torch

from m2oe.cli.checks import check_output_dir, gravity_argument
from m2oe.core.eval.evaluation import EvalProtocol
from m2oe.core.eval.suite import SUITE_BATCH
from m2oe.core.eval.sweep import COMMAND_SYNTAX, DEFAULT_SWEEP, SweepCommand, parse_command

DEFAULTS = EvalProtocol()
CPU_DEFAULTS = EvalProtocol(num_worlds=16, num_steps=1000)
COMPILE_NOTE = "compiling simulator kernels (first run only, ~1 min)…"


def add_protocol_arguments(p: argparse.ArgumentParser) -> None:
    """The options every sub-command that runs the protocol takes (``eval``, ``report``, ``play``)."""
    p.add_argument(
        "--morphs",
        nargs="+",
        metavar="MORPH",
        help="presets (minimal, dragon, tricycle) or module lists such as arm,arm,arm,arm "
        "(default: the morphologies the policy was trained on)",
    )
    p.add_argument(
        "--terrain",
        default=DEFAULTS.terrain,
        metavar="KIND",
        help="a terrain kind, see `m2oe terrains`: flat, the unseen wave of the zero-shot test, rough, or a "
        "plugin's; parameters as KIND:NAME=VALUE,… e.g. rough:amplitude=0.1,seed=3 (default: flat)",
    )
    p.add_argument("--backend", default="newton", help="simulation backend, see `m2oe backends` (default: newton)")
    p.add_argument(
        "--device",
        help="cpu, cuda or cuda:N (default: cuda if available); on a CPU torch uses "
        "one thread, which leaves the core to the simulator",
    )
    p.add_argument("--seed", type=int, default=DEFAULTS.seed, help="seed of the task's random streams (default: 0)")
    p.add_argument(
        "--gravity",
        type=gravity_argument,
        metavar="G",
        help="moon, earth or m/s² along −z (default: the gravity the checkpoint was trained under)",
    )
    p.add_argument(
        "--verbose",
        action="store_true",
        help="show Warp's and Newton's own messages (banner, kernel module loads, CUDA driver warning)",
    )


def add_size_arguments(p: argparse.ArgumentParser, what: str) -> None:
    """``--envs``/``--steps`` of the protocol, whose defaults depend on the device (:func:`protocol_from`)."""
    p.add_argument(
        "--envs",
        type=int,
        help=f"envs per morphology of {what} (default: the paper's "
        f"{DEFAULTS.num_worlds} on a GPU, {CPU_DEFAULTS.num_worlds} on a CPU)",
    )
    p.add_argument(
        "--steps",
        type=int,
        help=f"control steps of {what} (default: the paper's "
        f"{DEFAULTS.num_steps} on a GPU, {CPU_DEFAULTS.num_steps} on a CPU)",
    )


def prepare(args: argparse.Namespace) -> str:
    """The device to run on (``--device``, else cuda if available), with the process set up for it:
    one torch thread on a CPU (the simulator steps on one thread; torch's intra-op threads fight it
    — 300 eval steps took 31 s with the default threads and 15 s with one on 2 cores), and Warp's
    and Newton's messages kept quiet unless ``--verbose`` (read by the Newton backend on import)."""
    if args.verbose:
        os.environ["M2OE_VERBOSE"] = "1"
    device = args.device or ("cuda" if torch.cuda.is_available() else "cpu")
    if torch.device(device).type == "cpu":
        torch.set_num_threads(1)
    return device


def protocol_from(args: argparse.Namespace, device: str) -> EvalProtocol:
    """The protocol of ``args``: the paper's sizes on a GPU, :data:`CPU_DEFAULTS` on a CPU, unless given."""
    sizes = CPU_DEFAULTS if torch.device(device).type == "cpu" else DEFAULTS
    envs = sizes.num_worlds if args.envs is None else args.envs
    steps = sizes.num_steps if args.steps is None else args.steps
    return EvalProtocol(num_worlds=envs, num_steps=steps, terrain=args.terrain, seed=args.seed)


def status(message: str) -> None:
    """A progress line on stderr, so that long silent phases (scene build, kernel compilation) say
    what they are doing and stdout keeps only results."""
    print(f"m2oe: {message}", file=sys.stderr, flush=True)


def building_status(morphs: list[str] | None, protocol: EvalProtocol, device: str) -> None:
    what = ", ".join(morphs) if morphs else "the trained morphologies"
    status(f"building {protocol.num_worlds} env(s) of {what} on {device} ({protocol.terrain} terrain); {COMPILE_NOTE}")


def add_parser(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser(
        "eval", help="evaluate checkpoints with the paper's protocol (Table III)", description=__doc__.split("\n\n")[1]
    )
    p.add_argument(
        "checkpoints",
        nargs="+",
        type=Path,
        metavar="CHECKPOINT",
        help="model_<iteration>.pt files, or run directories (their latest)",
    )
    add_protocol_arguments(p)
    add_size_arguments(p, "the test")
    sweep = p.add_mutually_exclusive_group()
    sweep.add_argument(
        "--commands",
        nargs="+",
        action="extend",
        type=command_argument,
        metavar="CMD",
        help=f"run the protocol under each command instead of (0.8, 0): {COMMAND_SYNTAX}; h: heading "
        "target (rad, default h0 along world X), w: yaw rate (rad/s), push: pushes on; a command of "
        "several fields that starts with a minus goes as --commands=-0.6,0,w0.3",
    )
    sweep.add_argument(
        "--sweep",
        action="store_true",
        help="run the default command sweep: " + " ".join(e.spec() for e in DEFAULT_SWEEP),
    )
    sweep.add_argument(
        "--suite",
        metavar="SUITE",
        help="zeroshot: the held-out zero-shot suite (m2oe/morph/zeroshot.py) and the trained morphologies: Lin., Ang. and "
        f"the fall share per morphology and a seen/unseen summary, in scenes of {SUITE_BATCH} morphologies",
    )
    p.add_argument("--out", type=Path, help="directory for the tables (default: the first checkpoint's directory)")
    p.set_defaults(func=run)


def command_argument(text: str) -> SweepCommand:
    """``--commands`` items, refused by argparse in one line with the expected form."""
    try:
        return parse_command(text)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


def run(args: argparse.Namespace) -> int:
    from m2oe.core.eval.evaluation import evaluate, evaluation_env, evaluation_gravity, evaluation_scene
    from m2oe.core.eval.inference import load_trained_policy
    from m2oe.core.eval.sweep import run_sweep, sweep_markdown, write_sweep_tables
    from m2oe.core.eval.tables import table_markdown, write_tables

    device = prepare(args)
    protocol = protocol_from(args, device)
    first = args.checkpoints[0]
    out_dir = check_output_dir("--out", args.out or (first if first.is_dir() else first.parent))  # before the rollouts
    trained = [load_trained_policy(c, device) for c in args.checkpoints]
    if args.suite is not None:
        return run_suite(args, trained, protocol, device, out_dir)
    building_status(args.morphs, protocol, device)
    scene = evaluation_scene(trained, protocol, args.morphs, args.backend, device, args.gravity)
    gravity = evaluation_gravity(trained, args.gravity)
    entries = list(DEFAULT_SWEEP) if args.sweep else args.commands
    try:
        if entries:
            status(f"command sweep: {len(entries)} command(s) × {len(trained)} checkpoint(s)")
            sweep = run_sweep(scene, trained, protocol, entries, progress=True)
        else:
            results = [evaluate(evaluation_env(scene, t, protocol), t, protocol, progress=True) for t in trained]
    finally:
        scene.close()
    if entries:
        print(sweep_markdown(sweep))
        paths = write_sweep_tables(sweep, out_dir, gravity, args.backend)
    else:
        print(table_markdown(results))
        paths = write_tables(results, out_dir, gravity, args.backend)
    for path in paths:
        print(f"wrote {path}")
    return 0


def run_suite(args: argparse.Namespace, trained: list[Any], protocol: EvalProtocol, device: str, out_dir: Path) -> int:
    """``--suite``: the suite's table and summary, printed and written to ``out_dir``."""
    from m2oe.core.eval.evaluation import evaluation_scene
    from m2oe.core.eval.suite import evaluate_suite, suite_csv, suite_markdown
    from m2oe.core.io import atomic_write_text
    from m2oe.morph.zeroshot import SUITES

    if args.suite not in SUITES:
        raise ValueError(f"--suite {args.suite!r} is unknown; expected one of {sorted(SUITES)}")
    if args.morphs is not None:
        raise ValueError(f"--suite {args.suite} names its own morphologies; drop --morphs")
    suite = list(SUITES[args.suite])
    status(f"suite {args.suite}: {len(suite)} morphologies and the trained ones, {SUITE_BATCH} a scene; {COMPILE_NOTE}")

    def build(policies: list[Any], morphs: list[str]) -> Any:
        return evaluation_scene(policies, protocol, morphs, args.backend, device, args.gravity)

    results = evaluate_suite(trained, protocol, suite, build, progress=True)
    text = suite_markdown(results, args.suite)
    print(text, end="")
    runs = "_".join(f"{Path(c).parent.name}.{Path(c).stem}" for c in args.checkpoints)
    stem = f"suite_{args.suite}_{runs}_{protocol.num_worlds}x{protocol.num_steps}_{args.backend}"
    for path, content in ((out_dir / f"{stem}.md", text), (out_dir / f"{stem}.csv", suite_csv(results))):
        atomic_write_text(path, content)
        print(f"wrote {path}")
    return 0
