"""The configs of a training run, resolved before anything is built: the defaults (the paper's,
or the CPU's short run), a resumed run's own, the named options, ``--config`` and ``--set``, and
the morphologies a ``random:K`` run draws."""

from __future__ import annotations

import argparse
from dataclasses import replace
from typing import Any

from m2oe.backends.base import usable_cores
from m2oe.backends.spec import LUNAR_GRAVITY
from m2oe.cli import overrides
from m2oe.core.learn.config import PPOConfig, RunnerConfig, from_dict
from m2oe.core.learn.policies import policy_config, policy_config_from_dict, policy_kinds
from m2oe.core.validation import from_fields
from m2oe.morph.compose import PRESET_MODULES
from m2oe.morph.distribution import MorphDistribution, draw
from m2oe.terrains import parse as parse_terrain

RANDOM = "random:"

PAPER_MORPHS = ["minimal", "dragon", "tricycle"]
PAPER_NUM_ENVS = 2048
# options a resumed run takes from its config.json's "train" section unless given, with their defaults
RESUMABLE = {
    "policy": "m2oe",
    "morphs": PAPER_MORPHS,
    "envs": PAPER_NUM_ENVS,
    "backend": None,  # the fastest installed backend on the run's device (registry.fastest)
    "seed": 0,
    "gravity": LUNAR_GRAVITY,
}
# `m2oe train` on a CPU, with no sizes given: a short real run that ends within 10 minutes (the main
# job), on the fastest installed backend (the MuJoCo plugin simulates the three presets about 20x
# faster than Newton's CPU path), with 64 worlds, the scale of the CPU Table III runs.  Two CPU-only
# departures from rsl_rl and the paper's code, for every new run on a CPU:
# * action noise std 0.3 instead of 1.0: at 1.0 every wheel target is a random ±10 rad/s and every
#   arm target jumps by ±0.1 rad each 20 ms, noise that a run of this size cannot shed;
# * 2 learning epochs instead of 5: on a CPU the update, not the simulator, is most of an iteration,
#   and the adaptive learning rate reaches the update's target KL in 2 passes as in 5 (it settles
#   about 2.6x higher).  Measured on the 2-core machine, 64 worlds, seed 0, 10 minutes each: 5
#   epochs ran 82 iterations (update ~3x the rollout) and left the rollout's |v_x - v_x*| at
#   0.53 / 0.47 / 0.55 m/s (Minimal / Dragon / Tricycle, from 0.55 / 0.55 / 0.69); 2 epochs ran 158
#   (update ~1x the rollout) and left it at 0.19 / 0.19 / 0.21 (docs/fidelity.md).
CPU_NUM_ENVS, CPU_ITERATIONS, CPU_INIT_NOISE_STD, CPU_LEARNING_EPOCHS = 64, 120, 0.3, 2


def resolve_options(args: argparse.Namespace, saved: dict[str, Any]) -> dict[str, Any]:
    """Each resumable option: the command line's, else the resumed run's, else the default."""
    train = saved.get("train", {})
    return {k: v if (v := getattr(args, k)) is not None else train.get(k, default) for k, default in RESUMABLE.items()}


def build_configs(args: argparse.Namespace, saved: dict[str, Any], on_cpu: bool) -> dict[str, Any]:
    """The run's ``{"policy", "ppo", "runner", "task"}`` configs: the defaults (a resumed run's own),
    then the named options, then ``--config``, then ``--set`` (:mod:`m2oe.cli.overrides`).  A
    resumed run keeps its checkpoint's policy config, so an override of it is refused."""
    from m2oe.core.task.config import TaskConfig

    opts = resolve_options(args, saved)
    layers = [overrides.read_config_file(args.config)] if args.config is not None else []
    layers += overrides.parse_dotlist(args.set or [])
    kind = policy_kind(opts["policy"], layers)
    same_kind = bool(saved) and isinstance(saved["policy"], dict) and saved["policy"].get("kind") == kind
    policy_cfg = policy_config_from_dict(saved["policy"]) if same_kind else policy_config(kind)
    if on_cpu and not saved:
        policy_cfg = replace(policy_cfg, init_noise_std=CPU_INIT_NOISE_STD)
    # a run saved before the noise cap existed trained without one, and resumes so
    ppo_cfg = from_dict(PPOConfig, {"noise_std_final": None, **saved["ppo"]}) if saved else PPOConfig()
    if on_cpu and not saved:
        ppo_cfg = replace(ppo_cfg, num_learning_epochs=CPU_LEARNING_EPOCHS)
    runner_fields = dict(saved["runner"]) if saved else {}
    if saved:
        # A run from before runner.threads trained on one torch thread, and the simulator's results
        # do not depend on its threads: one thread continues it as it was going.
        runner_fields.setdefault("threads", 1)
    runner_fields["seed"] = opts["seed"]
    if args.threads is not None:
        check_threads("--threads", args.threads)
        runner_fields["threads"] = args.threads
    if args.iterations is not None:
        runner_fields["max_iterations"] = args.iterations
    if args.save_every is not None:
        runner_fields["save_interval"] = args.save_every
    if args.keep_checkpoints is not None:
        runner_fields["keep_checkpoints"] = args.keep_checkpoints
    if args.logger is not None:
        runner_fields["logger"] = args.logger
    if args.video_every is not None:
        runner_fields["video_interval"] = args.video_every
    runner_cfg = from_dict(RunnerConfig, runner_fields)
    saved_task = saved.get("train", {}).get("task")
    try:
        task_cfg = replace(
            from_fields(TaskConfig, saved_task) if saved_task is not None else TaskConfig(), seed=opts["seed"]
        )
    except ValueError as exc:
        raise ValueError(f"--resume {str(args.resume)!r}: config.json's train.task is invalid: {exc}") from exc
    if args.terrain is not None:
        task_cfg = replace(task_cfg, terrain=args.terrain)

    if saved and (policy_sources := [source for source, layer in layers if "policy" in layer]):
        raise ValueError(
            f"{policy_sources[0]}: a resumed run keeps its checkpoint's policy config; drop the policy "
            "override (other sections may change)"
        )
    saved_dist = saved.get("train", {}).get("distribution")
    dist_cfg = from_fields(MorphDistribution, saved_dist) if saved_dist is not None else MorphDistribution()
    sections = {"policy": policy_cfg, "ppo": ppo_cfg, "runner": runner_cfg, "task": task_cfg, "morphs": dist_cfg}
    configs = overrides.apply(sections, layers)
    try:  # an unknown kind or a bad parameter, refused before a scene is built
        parse_terrain(configs["task"].terrain)
    except ValueError as exc:
        raise ValueError(f"task.terrain {configs['task'].terrain!r}: {exc}") from None
    threads = configs["runner"].threads
    if threads is None:  # recorded as a number, so that a resumed run keeps it
        configs["runner"] = replace(configs["runner"], threads=usable_cores())
    else:
        where = "" if args.resume is None else f" (--set, --config or {str(args.resume / 'config.json')!r})"
        check_threads("runner.threads", threads, where)
    return configs


def check_threads(option: str, threads: int, where: str = "") -> None:
    """Refuse a thread count this process cannot run: below 1 or above its usable cores."""
    cores = usable_cores()
    if not (isinstance(threads, int) and not isinstance(threads, bool) and 1 <= threads <= cores):
        raise ValueError(
            f"{option} {threads!r}{where} is invalid; expected 1 to {cores} (the CPU cores this process may use)"
        )


def policy_kind(kind: str, layers: list[overrides.Layer]) -> str:
    """The policy kind: ``--policy`` (or the resumed run's), unless a config layer sets
    ``policy.kind``; the last one wins, and its kind's config is the one the layers then set."""
    for source, layer in layers:
        section = layer.get("policy")
        if isinstance(section, dict) and "kind" in section:
            kind = section["kind"]
            if kind not in policy_kinds():
                raise ValueError(f"{source}: policy kind {kind!r} is unknown; expected one of {list(policy_kinds())}")
    return kind


def drawn_morphs(morphs: Any, distribution: MorphDistribution, seed: int) -> Any:
    """``["random:K"]`` replaced by K trees drawn from ``distribution`` with the run's ``seed``
    (recorded in config.json, so a resumed run keeps them); any other list as it is."""
    if not (isinstance(morphs, list) and any(isinstance(m, str) and m.startswith(RANDOM) for m in morphs)):
        return morphs
    count = morphs[0][len(RANDOM) :]
    if len(morphs) > 1 or not count.isdigit():
        raise ValueError(f"--morphs {' '.join(morphs)}: expected 'random:K' alone, K a number of morphologies")
    return draw(distribution, int(count), seed)


def known_good_names() -> list[str]:
    """Morphologies whose spawn and standing checks the tests run: the presets and the zero-shot suite."""
    from m2oe.morph.tree import parse, tree_name
    from m2oe.morph.zeroshot import ZEROSHOT

    return [*PRESET_MODULES, *(tree_name(parse(t)) for t in ZEROSHOT)]
