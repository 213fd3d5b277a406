"""``m2oe report RUN_DIR [RUN_DIR …]``: the paper's figures from training runs.

* ``learning_curves.png`` (Fig. 5) from every run's ``progress.csv``; runs of one policy kind
  (seeds) are drawn as mean ± 1 std in one colour, or with ``--each-run`` one line per run.
* with ``--at ITER …``, the same smoothed curves read off at those iterations, printed as a table.
* ``expert_utilization.png`` (Fig. 6) and ``gate_queries_tsne.png`` (Fig. 7) from an M2oE
  checkpoint (``--checkpoint``, else the latest checkpoint of the first M2oE run given), measured
  over test episodes of the evaluation protocol (on a CPU 16 envs × 1000 steps unless
  ``--envs``/``--steps`` say otherwise, as for ``m2oe eval``).

Figures go into the first run's directory unless ``--out`` names another; the curves of several
runs and the gate figures are named by what they show (the runs; the terrain, morphologies,
checkpoint and sizes), so that reports never overwrite each other.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from m2oe.cli.eval import add_protocol_arguments, add_size_arguments, building_status, prepare, protocol_from


def add_parser(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser("report", help="plot learning curves, expert utilization and gate-feature t-SNE")
    p.add_argument("runs", nargs="+", type=Path, metavar="RUN_DIR", help="run directories of `m2oe train`")
    p.add_argument("--out", type=Path, help="directory for the PNG files (default: the first run's directory)")
    p.add_argument("--span", type=int, default=50, help="EMA span of the learning curves (default: the paper's 50)")
    p.add_argument(
        "--checkpoint", type=Path, help="M2oE checkpoint for Fig. 6 and 7 (default: the first M2oE run's latest)"
    )
    p.add_argument(
        "--each-run", action="store_true", help="one line per run (each seed's curve) instead of mean ± std per policy"
    )
    p.add_argument("--no-gates", action="store_true", help="only the learning curves (no test episodes)")
    p.add_argument(
        "--at",
        type=int,
        nargs="+",
        metavar="ITER",
        help="also print the smoothed curves at these iterations, per run and morphology, as a markdown table",
    )
    add_protocol_arguments(p)
    add_size_arguments(p, "the test episodes")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from m2oe.core.eval.evaluation import build_evaluation_env, evaluate, evaluation_gravity
    from m2oe.core.eval.inference import load_trained_policy
    from m2oe.core.eval.plots import (
        curves_markdown,
        expert_heatmap_figure,
        learning_curves_figure,
        load_run,
        query_embedding,
        query_tsne_figure,
        save_figure,
    )
    from m2oe.core.eval.tables import name_part, output_stem
    from m2oe.core.learn.policies import policy_spec

    device = prepare(args)
    runs = [load_run(r) for r in args.runs]
    out = args.out or runs[0].run_dir
    names = [r.run_dir.name for r in runs]
    own = len(runs) == 1 and Path(out).resolve() == runs[0].run_dir.resolve()  # a run's own figure, in its directory
    curves = "learning_curves" if own else f"learning_curves_{name_part(names, 'runs')}"
    curves += "_each_run" if args.each_run else ""
    written = [save_figure(learning_curves_figure(runs, args.span, args.each_run), out / f"{curves}.png")]
    if args.at:
        print(curves_markdown(runs, args.at, args.span), end="")
    checkpoint = args.checkpoint
    if checkpoint is None:
        checkpoint = next((r.run_dir for r in runs if policy_spec(r.policy_kind).has_gates), None)
    if args.no_gates or checkpoint is None:
        if not args.no_gates:
            print("no M2oE run or --checkpoint given: skipping the expert utilization and t-SNE figures")
    else:
        protocol = protocol_from(args, device)
        trained = load_trained_policy(checkpoint, device)
        if not trained.spec.has_gates:  # before a scene is built for nothing
            raise ValueError(
                f"--checkpoint {str(trained.path)!r} holds a {trained.kind!r} policy; the expert "
                "figures need an M2oE checkpoint (a policy with gates)"
            )
        gravity = evaluation_gravity([trained], args.gravity)
        building_status(args.morphs, protocol, device)
        env = build_evaluation_env(trained, protocol, args.morphs, args.backend, device, gravity)
        try:
            record = evaluate(env, trained, protocol, gates=True, progress=True).gates
        finally:
            env.close()
        assert record is not None  # evaluate(gates=True) returns one or raises
        paths = {
            prefix: out
            / f"{output_stem(prefix, [str(trained.path)], record.morph_names, protocol, [trained.kind], gravity, args.backend)}.png"
            for prefix in ("expert_utilization", "gate_queries_tsne")
        }
        written.append(save_figure(expert_heatmap_figure(record), paths["expert_utilization"]))
        embedding = query_embedding(record, args.seed)
        written.append(save_figure(query_tsne_figure(record, embedding), paths["gate_queries_tsne"]))
    for path in written:
        print(f"wrote {path}")
    return 0
