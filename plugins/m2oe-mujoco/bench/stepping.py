"""How fast can E envs of one morphology be stepped on the CPU?  The measurement behind the scene's
choice of :func:`mujoco.rollout`.

Every way steps the same model from the same standing state with the same held controls, one
control step (``decimation`` physics steps) at a time as the scene does:

* ``rollout(nthread=N)``: one call per control step, C++ thread pool (what the scene uses);
* ``rollout(nthread=0)``: the same on the calling thread;
* ``python loop``: ``mj_step(model, data, nstep)`` over one ``MjData`` per env;
* ``python threads``: that loop split over a thread pool (the bindings hold the GIL in ``mj_step``);
* ``scene.step()``: the whole :class:`~m2oe_mujoco.scene.MujocoScene` step, readings included.

Run: ``python plugins/m2oe-mujoco/bench/stepping.py [--envs 64] [--steps 50] [--threads N]``.
Numbers are env control steps per second (×decimation for physics steps).
"""

from __future__ import annotations

import argparse
import os
import time
from concurrent.futures import ThreadPoolExecutor

import mujoco
import numpy as np
from mujoco import rollout

from m2oe.backends.base import SceneSpec
from m2oe.morph import PRESETS
from m2oe_mujoco import MujocoBackend

STATE = mujoco.mjtState.mjSTATE_FULLPHYSICS


def _rate(envs: int, steps: int, fn) -> float:
    fn()  # warm up
    start = time.perf_counter()
    for _ in range(steps):
        fn()
    return envs * steps / (time.perf_counter() - start)


def bench(name: str, envs: int, steps: int, threads: int, decimation: int = 4) -> dict[str, float]:
    scene = MujocoBackend().build(SceneSpec([PRESETS[name]], num_envs=envs, decimation=decimation))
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
    results = {}
    with ThreadPoolExecutor(threads) as pool:
        results["python threads"] = _rate(envs, steps, lambda: list(pool.map(loop, chunks)))
    results["python loop"] = _rate(envs, steps, loop)
    for n in (0, threads):
        with rollout.Rollout(nthread=n) as pool:
            scratch = [mujoco.MjData(model) for _ in range(max(n, 1))]
            results[f"rollout(nthread={n})"] = _rate(
                envs, steps, lambda: pool.rollout(model, scratch, state, ctrl, nstep=decimation))
    results["scene.step()"] = _rate(envs, steps, scene.step)
    scene.close()
    return results


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--envs", type=int, default=64)
    parser.add_argument("--steps", type=int, default=50)
    parser.add_argument("--threads", type=int, default=len(os.sched_getaffinity(0)))
    args = parser.parse_args()
    print(f"mujoco {mujoco.__version__}, {args.envs} envs, {args.threads} threads, env control steps/s (x4 physics)")
    for name in PRESETS:
        for way, rate in bench(name, args.envs, args.steps, args.threads).items():
            print(f"{name:9s} {way:22s} {rate:9.0f}")


if __name__ == "__main__":
    main()
