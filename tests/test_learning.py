"""Proof that training learns: a seeded short PPO run of M2oE on the real Newton backend
(Minimal, CPU) raises the return of the policy and teaches it to drive forward at the command.

Returns are measured two ways, before and after 30 iterations of 16 envs at a fixed forward
command of 0.5 m/s: the training rollouts' mean reward per step (first 5 vs last 5 iterations),
and the return of the deterministic policy (the action mean, as the paper evaluates) over a
100-step episode.  Measured (newton 1.8, torch 2.13, CPU, seed 0): rollout reward 0.040 -> 0.082
per step, deterministic return 10.6 -> 18.1, forward speed -0.13 -> 0.40 m/s.  The stated
margins: rollout reward up by 0.02, deterministic return up by 3.0, forward speed above 0.2 m/s.

The policy starts with action noise std 0.3, not rsl_rl's 1.0: random arm targets of ±0.5 rad
every 20 ms make the joint-acceleration and joint-velocity penalties dwarf the tracking terms,
and shedding that noise takes far more than 30 iterations of 384 samples.
"""

import torch

from m2oe.backends import LUNAR_GRAVITY
from m2oe.cli.train import build_env
from m2oe.core.eval.evaluation import InferenceActor
from m2oe.core.learn.config import PolicyConfig, PPOConfig, RunnerConfig
from m2oe.core.learn.runner import Runner
from m2oe.core.task.config import CommandsConfig, TaskConfig

ITERATIONS, ENVS, EPISODE = 30, 16, 100
COMMAND = (0.5, 0.0, 0.0)  # v_x (m/s), v_y, heading


def deterministic_return(runner: Runner) -> tuple[float, float]:
    """Mean return and mean forward speed (after a 20-step start) of the action mean over one episode."""
    env = runner.env
    actor = InferenceActor(runner.policy, runner.normalizer, env.max_modules)
    obs, total, speeds = env.reset(), torch.zeros(env.num_envs), []
    with torch.no_grad():
        for step in range(EPISODE):
            obs, reward, _, _ = env.step(actor(obs.tokens, obs.general, obs.mask).mean)
            total += reward
            if step >= 20:
                speeds.append(env.groups[0].root_lin_vel_b[:, 0].mean())
    runner.obs = env.reset()
    return float(total.mean()), float(torch.stack(speeds).mean())


def test_ppo_on_newton_learns_to_drive_forward(tmp_path):
    torch.set_num_threads(1)
    torch.manual_seed(0)
    task = TaskConfig(commands=CommandsConfig(fixed_command=COMMAND), seed=0)
    env = build_env(["minimal"], ENVS, "newton", "cpu", task, LUNAR_GRAVITY)
    runner = Runner(env, PolicyConfig(kind="m2oe", init_noise_std=0.3), PPOConfig(),
                    RunnerConfig(max_iterations=ITERATIONS, seed=0), tmp_path)
    before, speed_before = deterministic_return(runner)
    rollout = [runner.iterate()["rollout/reward/minimal"] for _ in range(ITERATIONS)]
    after, speed_after = deterministic_return(runner)
    env.close()
    first, last = sum(rollout[:5]) / 5, sum(rollout[-5:]) / 5
    assert last > first + 0.02, f"rollout reward per step {first:.3f} -> {last:.3f}"
    assert after > before + 3.0, f"deterministic return {before:.2f} -> {after:.2f}"
    assert speed_after > 0.2 > speed_before, f"forward speed {speed_before:.2f} -> {speed_after:.2f} m/s"
