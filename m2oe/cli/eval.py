"""``m2oe eval CHECKPOINT [CHECKPOINT …]``: the paper's test protocol on trained policies, Table III
as output, one row per checkpoint (all evaluated on one scene, each from the same initial state).

``--terrain wave`` is the zero-shot wave-terrain test of Fig. 8; ``--morphs`` evaluates other
morphologies (an unseen module count, zero-shot); ``--envs``/``--steps`` shrink the protocol for a
quick check.  The table is printed and written to ``--out`` as Markdown and CSV.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import torch

from m2oe.cli.checks import check_output_dir
from m2oe.core.eval.evaluation import EvalProtocol

DEFAULTS = EvalProtocol()


def add_protocol_arguments(p: argparse.ArgumentParser) -> None:
    """The options every sub-command that runs the protocol takes (``eval``, ``report``, ``play``)."""
    p.add_argument("--morphs", nargs="+", metavar="MORPH",
                   help="presets (minimal, dragon, tricycle) or module lists such as arm,arm,arm,arm "
                        "(default: the morphologies the policy was trained on)")  # fmt: skip
    p.add_argument("--terrain", choices=("flat", "wave"), default=DEFAULTS.terrain,
                   help="flat, or the unseen wave terrain of the zero-shot test (default: flat)")  # fmt: skip
    p.add_argument("--backend", default="newton", help="simulation backend, see `m2oe backends` (default: newton)")
    p.add_argument("--device", help="cpu, cuda or cuda:N (default: cuda if available)")
    p.add_argument("--seed", type=int, default=DEFAULTS.seed, help="seed of the task's random streams (default: 0)")


def default_device(device: str | None) -> str:
    return device or ("cuda" if torch.cuda.is_available() else "cpu")


def add_parser(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser("eval", help="evaluate checkpoints with the paper's protocol (Table III)")
    p.add_argument("checkpoints", nargs="+", type=Path, metavar="CHECKPOINT",
                   help="model_<iteration>.pt files, or run directories (their latest)")  # fmt: skip
    add_protocol_arguments(p)
    p.add_argument("--envs", type=int, default=DEFAULTS.num_envs,
                   help=f"envs per morphology (default: the paper's {DEFAULTS.num_envs})")  # fmt: skip
    p.add_argument("--steps", type=int, default=DEFAULTS.num_steps,
                   help=f"control steps (default: the paper's {DEFAULTS.num_steps})")  # fmt: skip
    p.add_argument("--out", type=Path, help="directory for the tables (default: the first checkpoint's directory)")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from m2oe.core.eval.evaluation import (evaluate, evaluation_env, evaluation_scene, load_trained_policy, table_markdown,
                                      write_tables)  # fmt: skip

    protocol = EvalProtocol(num_envs=args.envs, num_steps=args.steps, terrain=args.terrain, seed=args.seed)
    device = default_device(args.device)
    first = args.checkpoints[0]
    out_dir = check_output_dir("--out", args.out or (first if first.is_dir() else first.parent))  # before the rollouts
    trained = [load_trained_policy(c, device) for c in args.checkpoints]
    scene = evaluation_scene(trained, protocol, args.morphs, args.backend, device)
    try:
        results = [evaluate(evaluation_env(scene, t, protocol), t, protocol, progress=True) for t in trained]
    finally:
        scene.close()
    print(table_markdown(results))
    for path in write_tables(results, out_dir):
        print(f"wrote {path}")
    return 0
