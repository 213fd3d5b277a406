"""``m2oe compose``: write a morphology's USD stage (modules on a topology, or any ``--tree``),
render a picture of it, check it, or list what composes."""

from __future__ import annotations

import argparse
import os
from pathlib import Path

from m2oe.cli.checks import check_new_file
from m2oe.core.task.observations import obs_dim
from m2oe.morph.compose import PRESET_MODULES, TOPOLOGIES, compose, preset
from m2oe.morph.modules import discover, module_types, origin
from m2oe.morph.morphology import Morphology
from m2oe.morph.overlap import check_spawn
from m2oe.morph.tree import compose_tree
from m2oe.morph.usd_file import assets_folder, check_usd_output


def _run(args: argparse.Namespace) -> int:
    if args.list:
        print("module types:")
        for t in module_types().values():
            kinds = [k for k in ("limb", "wheel") if k in t.joint_kinds]
            joints = ", ".join(f"{t.joint_kinds.count(k)} {k}" for k in kinds)
            print(f"  {t.name:10s} {len(t.joints)} joints ({joints}); {t.description}  [{origin(t.name)}]")
        for problem in discover().problems:
            print(f"  {problem}")
        print("presets:")
        for name, modules in PRESET_MODULES.items():
            m = preset(name)
            print(
                f"  {name:10s} {' '.join(modules):16s} {m.topology:6s} obs {obs_dim(m)}, actions {m.action_dim}, "
                f"{m.total_mass:.1f} kg"
            )
        print(f"topologies: {', '.join(TOPOLOGIES)}; any tree with --tree (e.g. 'hub(arm>arm,arm,arm)')")
        return 0
    if not args.modules and args.tree is None:
        raise ValueError(
            "name the modules to compose (e.g. 'm2oe compose arm arm arm -o tricycle.usda'), a --tree, or use --list"
        )
    if args.modules and args.tree is not None:
        raise ValueError(f"give modules {args.modules} or --tree {args.tree!r}, not both")
    if args.tree is not None and args.topology is not None:
        raise ValueError(f"--topology {args.topology!r} applies to a module list; a --tree says its own structure")
    if args.output is not None:
        check_usd_output(args.output)  # a bad -o is refused before anything is composed
        check_new_file("-o", args.output, args.force)
    if args.render is not None:
        check_new_file("--render", args.render, args.force)
    if args.tree is not None:
        morphology = compose_tree(args.tree, args.name)
    else:
        morphology = compose(args.modules, args.topology, args.name)
    check_spawn(morphology)
    if args.check:
        from m2oe.backends.standing import check_morphologies

        check_morphologies([morphology])
        print(f"{morphology.name}: no overlapping modules, and it stands still on every installed backend")
    output = args.output
    if output is None:
        output = str(check_new_file("the default output (-o)", f"{morphology.name}.usda", args.force))
    out = morphology.save(output, flatten=args.flatten, replace=args.force)
    print(
        f"{morphology.name}: {morphology.num_modules} modules, {morphology.topology}, obs {obs_dim(morphology)}, "
        f"actions {morphology.action_dim}, {morphology.total_mass:.1f} kg -> {out}"
        + ("" if args.flatten else f" (module assets in {assets_folder(out)}{os.sep})")
    )
    if args.render is not None:
        print(f"picture -> {render_png(morphology, args.render)}")
    return 0


def render_png(morphology: Morphology, path: Path) -> Path:
    """A PNG of ``morphology`` in its standing pose, drawn by the video renderer."""
    import matplotlib.image

    from m2oe.morph.overlap import body_poses
    from m2oe.viz.render import FrameRenderer, RenderUnavailable

    try:
        renderer = FrameRenderer([morphology])
    except RenderUnavailable as why:
        raise ValueError(f"--render {str(path)!r}: {why}") from None
    try:
        frame = next(renderer.frames([{morphology.name: body_poses(morphology)}]))
    finally:
        renderer.close()
    matplotlib.image.imsave(path, frame)
    return path


def add_parser(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser("compose", help="compose modules into a morphology and write its USD stage")
    p.add_argument("modules", nargs="*", help="module type names, e.g. arm arm arm")
    p.add_argument("--topology", choices=TOPOLOGIES, help="default: 1 module single, 2 chain, 3+ star")
    p.add_argument(
        "--tree",
        metavar="TREE",
        help="any tree of modules instead of a module list: 'arm>arm>arm' (a chain), 'hub(arm,arm,arm)' "
        "(a star), 'hub(arm>arm,arm@90,arm)' (a spoke with a follower, a spoke turned 90°, a spoke)",
    )
    p.add_argument("--render", type=Path, metavar="PNG", help="also draw the morphology's standing pose into PNG")
    p.add_argument(
        "--check",
        action="store_true",
        help="also check that it stands still for 2 s under zero action on every installed backend",
    )
    p.add_argument("--name", help="morphology name (default: the preset's, or e.g. star4_arm)")
    p.add_argument("-o", "--output", help="output .usda, .usdc or .usd path (default: <name>.usda)")
    p.add_argument(
        "--flatten",
        action="store_true",
        help="write one self-contained stage (default: references to copies of the module assets in <output>_assets/)",
    )
    p.add_argument("--force", action="store_true", help="replace output files that exist (default: refuse to)")
    p.add_argument("--list", action="store_true", help="list module types, presets and topologies")
    p.set_defaults(func=_run)
