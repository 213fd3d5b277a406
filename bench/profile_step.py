"""Where an environment step's time goes, on the benchmark scene (size and device as for the suite).

    M2OE_BENCH_WORLDS=16 python bench/profile_step.py [STEPS]

1. cProfile of STEPS env steps: the m2oe functions by cumulative time, so the physics
   (``scene.step``) and each part of the task show side by side.
2. torch.profiler: torch operations called per env step and per raw ``scene.step`` (on a GPU each
   non-view operation is at least one kernel launch), the host synchronizations among them
   (``.item()``, ``int()``/``float()``/``bool()`` of a tensor, ``nonzero``), both attributed to
   the innermost m2oe function that called them, and the operations by total time.
"""

from __future__ import annotations

import cProfile
import pstats
import sys
from collections import Counter

import torch
from conftest import WORLDS, build_scene, synchronize
from torch.profiler import ProfilerActivity, profile

from m2oe.core.learn.config import PPOConfig, RunnerConfig
from m2oe.core.learn.policies import policy_config
from m2oe.core.learn.runner import Runner
from m2oe.core.task.env import MultiMorphEnv

# Operations that only make a view (no kernel on a GPU).
VIEWS = {
    "aten::view",
    "aten::slice",
    "aten::select",
    "aten::expand",
    "aten::unsqueeze",
    "aten::squeeze",
    "aten::as_strided",
    "aten::reshape",
    "aten::alias",
    "aten::t",
    "aten::transpose",
    "aten::permute",
    "aten::flatten",
    "aten::unbind",
    "aten::lift_fresh",
    "aten::detach",
    "aten::split",
    "aten::chunk",
}
# Operations that wait for the device: every .item(), int(), float(), bool() of a tensor reaches the
# first; the second sizes its output from the data (also inside boolean-mask indexing).
SYNCS = {"aten::_local_scalar_dense", "aten::nonzero"}


def is_top_level_op(event) -> bool:
    """A torch operation called from Python, not from inside another operation."""
    if not event.name.startswith("aten::"):
        return False
    parent = event.cpu_parent
    while parent is not None and not parent.name.startswith("aten::"):
        parent = parent.cpu_parent
    return parent is None


def caller(event) -> str:
    """The innermost m2oe function among the operation's Python callers."""
    parent = event.cpu_parent
    while parent is not None and "m2oe/" not in parent.name:
        parent = parent.cpu_parent
    return "(outside m2oe)" if parent is None else parent.name.split("m2oe/")[-1]


def profile_ops(fn, calls: int, label: str, per: int = 1):
    """Profile ``calls`` calls of ``fn``, each of ``per`` steps; print per step the operations
    called directly from Python (not those nested in other operations) and the host
    synchronizations, by calling function."""
    activities = [ProfilerActivity.CPU] + ([ProfilerActivity.CUDA] if torch.cuda.is_available() else [])
    with profile(activities=activities, with_stack=True) as prof:
        for _ in range(calls):
            fn()
        synchronize()
    steps = calls * per
    events = prof.events()
    top = [e for e in events if is_top_level_op(e) and e.name not in VIEWS]
    ops = Counter(caller(e) for e in top)
    syncs = Counter(caller(e) for e in events if e.name in SYNCS)
    per_step = f"{len(top) / steps:.0f} non-view torch ops and {sum(syncs.values()) / steps:.1f} host syncs per step"
    print(f"\n{label}: {per_step}")
    for where, n in ops.most_common(25):
        print(f"  {n / steps:6.1f} ops {syncs[where] / steps:4.1f} syncs  {where}")
    return prof


def main(steps: int) -> None:
    scene = build_scene(WORLDS[0])
    env = MultiMorphEnv(scene)
    env.reset()
    actions = torch.randn(steps, env.num_robots, env.max_modules, env.module_action_dim, device=env.device)
    step = iter(range(10**9))

    def env_step() -> None:
        env.step(actions[next(step) % steps])

    for _ in range(3):  # warm-up
        env_step()
    synchronize()
    print(f"{WORLDS[0]} worlds × {len(scene.groups)} presets on {scene.device}, {steps} steps\n")

    profiler = cProfile.Profile()
    profiler.runcall(lambda: [env_step() for _ in range(steps)])
    stats = pstats.Stats(profiler).sort_stats("cumulative")
    stats.print_stats(r"m2oe/(core|backends)", 30)

    profile_ops(scene.step, steps, "raw scene.step")
    prof = profile_ops(env_step, steps, "env.step")
    # A short rollout: the profile of 24 steps with Python stacks outgrew 23 GB of memory.
    runner = Runner(env, policy_config(), PPOConfig(), RunnerConfig(num_steps_per_env=4))

    def rollout() -> None:
        runner.collect()
        runner.storage.clear()

    rollout()  # warm-up
    profile_ops(
        rollout,
        1,
        "Runner.collect (policy, normalizer, storage, statistics and env.step), per step",
        per=runner.cfg.num_steps_per_env,
    )
    sort = "self_cuda_time_total" if torch.cuda.is_available() else "self_cpu_time_total"
    print(prof.key_averages().table(sort_by=sort, row_limit=25))


if __name__ == "__main__":
    main(int(sys.argv[1]) if len(sys.argv) > 1 else 20)
