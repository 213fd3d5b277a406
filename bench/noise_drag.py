"""How exploration noise drags a wheeled Moonbot: the measurement behind ``ppo.noise_std_final``.

Two measurements, under the evaluation protocol (randomization off, the command along world X):

* **by hand** — Minimal with its limb held at the standing pose and both wheels at fixed velocity
  targets, one target per world, with Gaussian noise of a given std added to the wheel actions
  (action units: the velocity target is 10 × the action).  Prints the steady speed over the rim
  speed ``ω r``, and, without noise, each reward term against the speed: Table II's reward peaks
  where the robot drives at the command, so no term pulls the speed away from it;
* **a policy** — a checkpoint driving every preset at fixed commands, with its mean action (what
  ``m2oe eval`` measures) and with actions sampled from its Gaussian (what training sees).

    python bench/noise_drag.py                       # by hand, then assets/policies/m2oe.pt
    python bench/noise_drag.py CKPT --backend newton --worlds 8 --steps 500

Speeds are the mean root-frame v_x over the second half of the test (steady state).
"""

from __future__ import annotations

import argparse

import torch

from m2oe.core.eval.evaluation import EvalProtocol, build_evaluation_env
from m2oe.core.eval.inference import TrainedPolicy, load_trained_policy
from m2oe.core.task.config import FixedCommand

WHEEL_TARGETS = (1.6, 2.4, 3.2, 4.0, 4.8)  # rad/s, one world each
NOISE_STDS = (0.0, 0.02, 0.05, 0.1, 0.2, 0.3)  # of the wheel actions


def steady_speed(env, actions, steps: int, terms: dict[str, torch.Tensor] | None = None) -> torch.Tensor:
    """Mean v_x ``[E]`` over the second half of ``steps`` control steps, ``actions(obs)`` each step;
    sums each reward term per second into ``terms`` over the same steps, if given."""
    obs, total = env.reset(), torch.zeros(env.num_robots)
    measured = steps - steps // 2
    for t in range(steps):
        obs, _, _, extras = env.step(actions(obs))
        if t >= steps // 2:
            total += extras["velocity"]["lin_vel_x"] / measured
            if terms is not None:
                for name, value in extras["reward_terms"].items():
                    terms[name] = terms.get(name, 0.0) + value / (measured * env.dt)
    return total


def by_hand(trained: TrainedPolicy, backend: str, steps: int) -> None:
    targets = torch.tensor(WHEEL_TARGETS)
    rim = targets * 0.25
    protocol = EvalProtocol(num_worlds=len(targets), num_steps=steps, command=FixedCommand(0.8))
    env = build_evaluation_env(trained, protocol, ["minimal"], backend, "cpu")
    print(f"Minimal by hand on {backend}: wheel targets {list(WHEEL_TARGETS)} rad/s, command 0.8 m/s")
    wheel = env.morph.wheel_joint  # [E, M, J]: the wheel slots; the limb's stay at 0 (the standing pose)
    wheels_per_module = int(wheel[0, 0].sum())
    for std in NOISE_STDS:
        generator = torch.Generator().manual_seed(0)

        def actions(obs, std=std, generator=generator):
            a = torch.zeros(wheel.shape)
            noise = std * torch.randn(len(targets), wheel.shape[1], wheels_per_module, generator=generator)
            a[wheel] = ((targets / 10).view(-1, 1, 1) + noise).flatten()
            return a

        terms: dict[str, torch.Tensor] = {}
        speed = steady_speed(env, actions, steps, terms if std == 0.0 else None)
        print(f"  wheel noise std {std:4.2f}: v_x / (w r) " + " ".join(f"{v:6.3f}" for v in (speed / rim).tolist()))
        if std == 0.0:
            print("    reward terms per second at v_x " + " ".join(f"{v:6.3f}" for v in speed.tolist()))
            for name, value in terms.items():
                print(f"    {name:18s} " + " ".join(f"{v:6.3f}" for v in value.tolist()))
    env.close()


def policy_speeds(trained: TrainedPolicy, backend: str, worlds: int, steps: int, commands: list[float]) -> None:
    print(f"{trained.path} on {backend}, {worlds} worlds x {steps} steps: steady v_x, mean action | sampled")
    for command in commands:
        protocol = EvalProtocol(num_worlds=worlds, num_steps=steps, command=FixedCommand(command))
        env = build_evaluation_env(trained, protocol, None, backend, "cpu")
        generator = torch.Generator().manual_seed(0)
        std = trained.policy.std.detach()

        def sampled(obs):
            mean = trained.act(obs).mean
            return mean + std * torch.randn(mean.shape, generator=generator)

        mean_speed = steady_speed(env, lambda obs: trained.act(obs).mean, steps)
        sampled_speed = steady_speed(env, sampled, steps)
        rows = [
            f"{name} {mean_speed[env.morph_ids == i].mean():.3f} | {sampled_speed[env.morph_ids == i].mean():.3f}"
            for i, name in enumerate(env.morph_names)
        ]
        print(f"  command {command:.1f} m/s: " + ", ".join(rows))
        env.close()


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("checkpoint", nargs="?", default="assets/policies/m2oe.pt")
    parser.add_argument("--backend", default="mujoco")
    parser.add_argument("--worlds", type=int, default=8)
    parser.add_argument("--steps", type=int, default=500)
    parser.add_argument("--commands", type=float, nargs="+", default=[0.4, 0.8, 1.2])
    args = parser.parse_args()
    torch.set_num_threads(1)
    trained = load_trained_policy(args.checkpoint)
    by_hand(trained, args.backend, args.steps)
    policy_speeds(trained, args.backend, args.worlds, args.steps, args.commands)


if __name__ == "__main__":
    main()
