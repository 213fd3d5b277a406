"""Raw Newton stepping against the full environment step, on one scene and in one session.

``test_raw_step``: set drive targets, then ``scene.step()`` (``decimation`` MuJoCo-Warp substeps,
the backend's health check and tensor refresh).  ``test_env_step``: ``MultiMorphEnv.step`` on the
same scene, which adds action routing, observations, rewards, terminations and resets.  Both
drive the robots with the same kind of random actions (standard normal, as an untrained policy
with std 1 samples them), cycled from a bank drawn before timing.  ``ratio_to_raw`` (env-steps/s
of the env over those of raw stepping, measured just before) is the share of the physics rate
that survives the task's overhead.
"""

from __future__ import annotations

import itertools

import torch

from m2oe.core.task.config import ActionsConfig

ROUNDS = 20
BANK = 8  # distinct random actions, cycled through

_raw_seconds: dict[int, float] = {}  # worlds -> median seconds of one raw step, for the env's ratio


def random_actions(*shape: int, device) -> torch.Tensor:
    """``[BANK, *shape]`` standard-normal actions."""
    generator = torch.Generator(device=device).manual_seed(0)
    return torch.randn((BANK, *shape), generator=generator, device=device)


def record_scene(benchmark, scene) -> None:
    worlds = scene.num_worlds
    benchmark.extra_info.update(worlds=worlds, robots=worlds * len(scene.groups))
    benchmark.extra_info["overflow_worlds"] = int((scene.check_overflow() != 0).sum())


def test_raw_step(benchmark, measure, scene) -> None:
    # Drive targets as the env maps actions to them: standing pose + scale · action.
    scale, worlds = ActionsConfig(), scene.num_worlds
    targets = []
    for g in scene.groups:
        a = random_actions(worlds, g.num_modules, g.num_joints, device=scene.device)
        limb, wheel = (torch.as_tensor(k, device=scene.device) for k in g.joint_masks())
        pose = torch.as_tensor(g.morphology.default_joint_pos, dtype=torch.float32, device=scene.device)
        targets.append(torch.where(limb, pose + scale.arm_scale * a, torch.where(wheel, scale.wheel_scale * a, 0.0)))
    i = itertools.count()

    def step() -> None:
        k = next(i) % BANK
        for g, t in zip(scene.groups, targets):
            g.set_targets(t[k])
        scene.step()

    robots = worlds * len(scene.groups)
    _raw_seconds[worlds] = measure(step, ROUNDS, env_steps=worlds, robot_steps=robots)
    record_scene(benchmark, scene)


def test_env_step(benchmark, measure, scene, env) -> None:
    worlds = scene.num_worlds
    actions = random_actions(env.num_robots, env.max_modules, env.module_action_dim, device=env.device)
    i = itertools.count()
    seconds = measure(lambda: env.step(actions[next(i) % BANK]), ROUNDS, env_steps=worlds, robot_steps=env.num_robots)
    if worlds in _raw_seconds:  # absent when the raw benchmark was deselected
        benchmark.extra_info["ratio_to_raw"] = _raw_seconds[worlds] / seconds
    record_scene(benchmark, scene)
