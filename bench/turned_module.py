"""Why the zero-shot suite's turned single module falls: ``arm@90`` stands on one line.

A lone ``arm`` (Minimal) stands as a tripod, its two wheels and its limb's end; ``arm@90`` turns
the limb's first joint by 90°, so the limb's end lies on the wheels' axis.  Three measurements
under the evaluation protocol (randomization, noise and pushes off), the actions by hand:

* **contacts** — the ground contacts at rest in the root frame (MuJoCo plugin only; read with
  MuJoCo's own contact list): Minimal's foot is behind the axle, ``arm@90``'s on it;
* **wheels** — both wheels at fixed velocity targets, the limb at the standing pose: episodes
  ended by a fall (``--steps`` control steps, one world a target) for each morphology;
* **limb swung back** — ``arm@90`` with its first limb joint held at an offset from the standing
  pose (the action's units: ``arm_scale`` = 0.1 rad each) for 1 s, then the wheels at 1.6 and
  3.2 rad/s: how far the limb must swing before the module drives without falling.

    python bench/turned_module.py                    # MuJoCo plugin
    python bench/turned_module.py --backend newton   # wheels and limb swung back on Newton
"""

from __future__ import annotations

import argparse

import mujoco
import torch

from m2oe.core.eval.evaluation import EvalProtocol, build_evaluation_env
from m2oe.core.eval.inference import TrainedPolicy, load_trained_policy
from m2oe.core.task.config import FixedCommand

MORPHS = ("arm", "arm@90")
WHEEL_TARGETS = (0.0, 0.8, 1.6, 3.2, 4.8, -1.6)  # rad/s, one world each
LIMB_OFFSETS = (0.0, 3.0, -3.0, 6.0, -6.0, 10.0, -10.0, 15.7, -15.7)  # action units, one world each
SETTLE_STEPS = 50  # 1 s standing, re-posed, before the wheels turn


def _env(trained: TrainedPolicy, morph: str, worlds: int, steps: int, backend: str):
    protocol = EvalProtocol(num_worlds=worlds, num_steps=steps, command=FixedCommand(0.8))
    return build_evaluation_env(trained, protocol, [morph], backend, "cpu")


def falls(env, actions: torch.Tensor, steps: int, standing: torch.Tensor | None = None) -> list[int]:
    """Episodes ended by a termination other than the time limit, per world, over ``steps``
    control steps of ``actions``; ``standing`` first, for ``SETTLE_STEPS``, if given."""
    env.reset()
    count = torch.zeros(env.num_robots, dtype=torch.long)
    for t in range(steps):
        _, _, done, extras = env.step(standing if standing is not None and t < SETTLE_STEPS else actions)
        count += (done & ~extras["time_outs"]).long()
    return count.tolist()


def contacts(trained: TrainedPolicy) -> None:
    print("ground contacts at rest, root frame (x along the rolling direction, m), MuJoCo plugin:")
    for morph in MORPHS:
        env = _env(trained, morph, 1, SETTLE_STEPS, "mujoco")
        env.reset()
        for _ in range(SETTLE_STEPS):
            env.step(torch.zeros(env.morph.wheel_joint.shape))
        group = env.scene.groups[0]
        model, data = group.models[0], group.mjdata(0)
        root = 1  # the robot's root body, the first under the world
        rotation, origin = data.xmat[root].reshape(3, 3), data.xpos[root]
        points = sorted(
            {
                tuple(round(float(v), 2) + 0.0 for v in (rotation.T @ (c.pos - origin))[:2])
                for c in data.contact[: data.ncon]
            }
        )
        bodies = sorted(
            {
                mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_BODY, model.geom_bodyid[c.geom2])
                for c in data.contact[: data.ncon]
            }
        )
        print(f"  {morph:7s} (x, y): {points}  bodies: {[b.rsplit('/', 1)[-1] for b in bodies]}")
        env.close()


def wheels(trained: TrainedPolicy, backend: str, steps: int) -> None:
    targets = torch.tensor(WHEEL_TARGETS)
    print(f"falls in {steps} steps, wheels at {list(WHEEL_TARGETS)} rad/s, limb at the standing pose, {backend}:")
    for morph in MORPHS:
        env = _env(trained, morph, len(targets), steps, backend)
        wheel = env.morph.wheel_joint  # [E, M, J]
        actions = torch.zeros(wheel.shape)
        actions[wheel] = (targets / trained.task.actions.wheel_scale).repeat_interleave(int(wheel[0].sum()))
        print(f"  {morph:7s} {falls(env, actions, steps)}")
        env.close()


def limb_swung_back(trained: TrainedPolicy, backend: str, steps: int) -> None:
    offsets = torch.tensor(LIMB_OFFSETS)
    scale = trained.task.actions.arm_scale
    print(f"arm@90, first limb joint offset {[round(o * scale, 2) for o in LIMB_OFFSETS]} rad, {backend}:")
    for target in (1.6, 3.2):
        env = _env(trained, "arm@90", len(offsets), steps, backend)
        wheel = env.morph.wheel_joint
        standing = torch.zeros(wheel.shape)
        standing[:, 0, 0] = offsets  # slot 0: the limb's first joint
        actions = standing.clone()
        actions[wheel] = target / trained.task.actions.wheel_scale
        print(f"  wheels {target} rad/s, falls: {falls(env, actions, steps, standing)}")
        env.close()


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "--checkpoint", default="assets/policies/m2oe-any.pt", help="whose task and layout (no policy acts)"
    )
    parser.add_argument("--backend", default="mujoco")
    parser.add_argument("--steps", type=int, default=250)
    args = parser.parse_args()
    torch.set_num_threads(1)
    trained = load_trained_policy(args.checkpoint)
    if args.backend == "mujoco":
        contacts(trained)
    wheels(trained, args.backend, args.steps)
    limb_swung_back(trained, args.backend, args.steps)


if __name__ == "__main__":
    main()
