"""How fast can E envs of one morphology be stepped on the CPU?  The measurement behind the scene's
choice of :func:`mujoco.rollout`.

Every way steps the same model from the same standing state with the same held controls, one
control step (``decimation`` physics steps) at a time as the scene does:

* ``rollout(nthread=N)``: one call per control step, C++ thread pool (what the scene uses);
* ``rollout(nthread=0)``: the same on the calling thread;
* ``python loop``: ``mj_step(model, data, nstep)`` over one ``MjData`` per env;
* ``python threads``: that loop split over a thread pool (the bindings release the GIL in ``mj_step``);
* ``scene.step()``: the whole :class:`~m2oe_mujoco.scene.MujocoScene` step, readings included;
* ``..., randomized``: the rollout and the scene step with physics randomization, one model per env
  (the training default, :class:`~m2oe.backends.base.PhysicsRandomization`).

Run: ``python plugins/m2oe-mujoco/bench/stepping.py [--envs 64] [--steps 20] [--threads N] [--rounds 5]``.
Numbers are env control steps per second (×decimation for physics steps).
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import time
from concurrent.futures import ThreadPoolExecutor

import mujoco
import numpy as np
from mujoco import rollout

from m2oe.backends.base import PhysicsRandomization, SceneSpec
from m2oe.morph import PRESETS
from m2oe_mujoco import MujocoBackend

STATE = mujoco.mjtState.mjSTATE_FULLPHYSICS


def _rates(envs: int, steps: int, fn) -> tuple[float, float]:
    """Env control steps per wall-clock second and per CPU second (all threads of this process)."""
    wall, cpu = time.perf_counter(), time.process_time()
    for _ in range(steps):
        fn()
    return envs * steps / (time.perf_counter() - wall), envs * steps / (time.process_time() - cpu)


def bench(
    name: str, envs: int, steps: int, threads: int, rounds: int, decimation: int = 4
) -> dict[str, tuple[float, float]]:
    """Best wall-clock and CPU rates of each way over ``rounds`` interleaved rounds: other work on a
    shared machine only ever slows a round down, so the best round is the closest to the machine's
    own speed.  The CPU rate is the cost, which other work barely changes; the wall-clock rate shows
    what threads gain, where cores are free."""
    spec = SceneSpec([PRESETS[name]], num_worlds=envs, decimation=decimation)
    scene = MujocoBackend().build(spec)
    randomized = MujocoBackend().build(dataclasses.replace(spec, randomization=PhysicsRandomization()))
    group = scene.groups[0]
    model, state = group.model, group._state.copy()
    ctrl = np.repeat(group._ctrl[:, None, :], decimation, axis=1)
    datas = [mujoco.MjData(model) for _ in range(envs)]
    for data, row, c in zip(datas, state, group._ctrl):
        mujoco.mj_setState(model, data, row, STATE)
        data.ctrl[:] = c

    def loop(chunk=datas):
        for data in chunk:
            mujoco.mj_step(model, data, decimation)

    chunks = [datas[i::threads] for i in range(threads)]
    threads_pool = ThreadPoolExecutor(threads)
    pools = {
        n: (rollout.Rollout(nthread=n), [mujoco.MjData(model) for _ in range(max(n, 1))], state.copy())
        for n in (0, threads)
    }

    def roll(pool: rollout.Rollout, scratch: list, rows: np.ndarray, models=model) -> None:
        """One control step, carried forward like every other way (a settled robot is cheaper)."""
        rows[:] = pool.rollout(models, scratch, rows, ctrl, nstep=decimation)[0][:, -1]

    randomized_rows = state.copy()
    ways = {
        "python loop": loop,
        "python threads": lambda: list(threads_pool.map(loop, chunks)),
        **{f"rollout(nthread={n})": (lambda p=p, d=d, r=r: roll(p, d, r)) for n, (p, d, r) in pools.items()},
        "scene.step()": scene.step,
        f"rollout(nthread={threads}), randomized": lambda: roll(
            *pools[threads][:2], randomized_rows, randomized.groups[0].models
        ),
        "scene.step(), randomized": randomized.step,
    }
    results = dict.fromkeys(ways, (0.0, 0.0))
    for _ in range(rounds):
        for way, fn in ways.items():
            results[way] = tuple(max(a, b) for a, b in zip(results[way], _rates(envs, steps, fn)))
    threads_pool.shutdown()
    for p, _, _ in pools.values():
        p.close()
    scene.close()
    randomized.close()
    return results


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--envs", type=int, default=64)
    parser.add_argument("--steps", type=int, default=20)
    parser.add_argument("--threads", type=int, default=len(os.sched_getaffinity(0)))
    parser.add_argument("--rounds", type=int, default=5)
    args = parser.parse_args()
    print(
        f"mujoco {mujoco.__version__}, {args.envs} envs, {args.threads} threads, best of {args.rounds} rounds; "
        f"env control steps (x4 physics steps) per second, load average {os.getloadavg()[0]:.1f}"
    )
    print(f"{'':9s} {'':34s} {'wall':>9s} {'CPU':>9s}")
    for name in PRESETS:
        for way, (wall, cpu) in bench(name, args.envs, args.steps, args.threads, args.rounds).items():
            print(f"{name:9s} {way:34s} {wall:9.0f} {cpu:9.0f}")


if __name__ == "__main__":
    main()
