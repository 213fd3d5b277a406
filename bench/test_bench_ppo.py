"""One whole PPO iteration per policy: collect a rollout on the benchmark scene, then update.

``Runner.iterate`` with the training defaults (24 steps per env, 5 epochs of 4 minibatches,
empirical normalization).  ``update_share`` is the update's part of an iteration, from the
runner's own clock (both of its phases end on a host read, so they are synchronized).
"""

from __future__ import annotations

import statistics

import pytest

from m2oe.core.learn.config import PPOConfig, RunnerConfig
from m2oe.core.learn.policies import POLICIES, policy_config
from m2oe.core.learn.runner import Runner

ROUNDS = 3


@pytest.mark.parametrize("kind", list(POLICIES))
def test_ppo_iteration(benchmark, measure, scene, env, kind) -> None:
    runner = Runner(env, policy_config(kind), PPOConfig(), RunnerConfig())
    metrics, steps = [], runner.cfg.num_steps_per_env
    counts = dict(env_steps=steps * scene.num_worlds, robot_steps=steps * env.num_robots)
    measure(lambda: metrics.append(runner.iterate()), ROUNDS, **counts)
    timed = metrics[-ROUNDS:]  # without the warm-up round
    benchmark.extra_info.update(
        policy=kind,
        worlds=scene.num_worlds,
        steps_per_env=steps,
        update_share=statistics.median(m["perf/update_s"] / (m["perf/collect_s"] + m["perf/update_s"]) for m in timed),
        nonfinite_resets=sum(m["env/nonfinite_resets"] for m in timed),
    )
