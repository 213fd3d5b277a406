"""``m2oe report RUN_DIR [RUN_DIR …]``: the paper's figures from training runs.

* ``learning_curves.png`` (Fig. 5) from every run's ``progress.csv``; runs of one policy kind
  (seeds) are drawn as mean ± 1 std in one colour.
* ``expert_utilization.png`` (Fig. 6) and ``gate_queries_tsne.png`` (Fig. 7) from an M2oE
  checkpoint (``--checkpoint``, else the latest checkpoint of the first M2oE run given), measured
  over test episodes of the evaluation protocol (``--envs``/``--steps`` shrink it).
"""

from __future__ import annotations

import argparse
from pathlib import Path

from m2oe.cli.eval import DEFAULTS, add_protocol_arguments, default_device


def add_parser(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser("report", help="plot learning curves, expert utilization and gate-feature t-SNE")
    p.add_argument("runs", nargs="+", type=Path, metavar="RUN_DIR", help="run directories of `m2oe train`")
    p.add_argument("--out", type=Path, default=Path("figures"), help="directory for the PNG files (default: figures)")
    p.add_argument("--span", type=int, default=50, help="EMA span of the learning curves (default: the paper's 50)")
    p.add_argument("--checkpoint", type=Path,
                   help="M2oE checkpoint for Fig. 6 and 7 (default: the first M2oE run's latest)")  # fmt: skip
    p.add_argument("--no-gates", action="store_true", help="only the learning curves (no test episodes)")
    add_protocol_arguments(p)
    p.add_argument("--envs", type=int, default=DEFAULTS.num_envs,
                   help=f"envs per morphology of the test episodes (default: {DEFAULTS.num_envs})")  # fmt: skip
    p.add_argument("--steps", type=int, default=DEFAULTS.num_steps,
                   help=f"control steps of the test episodes (default: {DEFAULTS.num_steps})")  # fmt: skip
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from m2oe.core.eval.evaluation import EvalProtocol, build_evaluation_env, evaluate, load_trained_policy
    from m2oe.core.eval.plots import (expert_heatmap_figure, learning_curves_figure, load_run, query_embedding,
                                 query_tsne_figure, save_figure)  # fmt: skip

    runs = [load_run(r) for r in args.runs]
    written = [save_figure(learning_curves_figure(runs, args.span), args.out / "learning_curves.png")]
    checkpoint = args.checkpoint
    if checkpoint is None:
        checkpoint = next((r.run_dir for r in runs if r.policy_kind == "m2oe"), None)
    if args.no_gates or checkpoint is None:
        if not args.no_gates:
            print("no M2oE run or --checkpoint given: skipping the expert utilization and t-SNE figures")
    else:
        protocol = EvalProtocol(num_envs=args.envs, num_steps=args.steps, terrain=args.terrain, seed=args.seed)
        device = default_device(args.device)
        trained = load_trained_policy(checkpoint, device)
        if trained.kind != "m2oe":  # before a scene is built for nothing
            raise ValueError(f"--checkpoint {str(trained.path)!r} holds a {trained.kind!r} policy; the expert "
                             "figures need an M2oE checkpoint")  # fmt: skip
        env = build_evaluation_env(trained, protocol, args.morphs, args.backend, device)
        try:
            record = evaluate(env, trained, protocol, gates=True, progress=True).gates
        finally:
            env.close()
        assert record is not None  # evaluate(gates=True) returns one or raises
        written.append(save_figure(expert_heatmap_figure(record), args.out / "expert_utilization.png"))
        embedding = query_embedding(record, args.seed)
        written.append(save_figure(query_tsne_figure(record, embedding), args.out / "gate_queries_tsne.png"))
    for path in written:
        print(f"wrote {path}")
    return 0
