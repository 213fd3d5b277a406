"""Shared sizes, scenes and timing for the throughput benchmarks.

An *env* here is one world holding one robot of each preset (Minimal, Dragon, Tricycle), as in
training; a *robot step* counts each of its three robots, so robot-steps/s = 3 × env-steps/s.

Sizes come from environment variables, so that the same suite runs small here and at training
scale on a GPU:

* ``M2OE_BENCH_DEVICE``: ``cpu`` (default) or a CUDA device such as ``cuda:0``.
* ``M2OE_BENCH_WORLDS``: comma-separated world counts; default ``4`` on the CPU and
  ``1024,2048,4096`` on CUDA.

On the CPU torch runs one thread: on a shared machine with few cores, more threads contend with
Warp and with each other (a PPO minibatch step took 20 times longer with two threads than with
one on a loaded two-core machine).

Scenes are built and warmed up (Warp kernels compiled, CUDA graph captured) in session fixtures,
outside the timed part; each timed call synchronizes the device before it returns.
"""

from __future__ import annotations

import math
import os
from importlib.metadata import PackageNotFoundError, version

import pytest
import torch
import warp as wp

DEVICE = os.environ.get("M2OE_BENCH_DEVICE", "cpu")
WORLDS = [int(w) for w in os.environ.get("M2OE_BENCH_WORLDS", "4" if DEVICE == "cpu" else "1024,2048,4096").split(",")]
WARMUP_ROUNDS = 1
WARMUP_STEPS = 3  # control steps run after building a scene, so that every kernel is compiled

wp.config.log_level = wp.LOG_WARNING  # no line per loaded kernel module
if DEVICE == "cpu":
    torch.set_num_threads(1)


def pytest_benchmark_update_machine_info(config, machine_info: dict) -> None:
    """Record the device, the card and the versions that the numbers belong to."""

    def installed(name: str) -> str:
        try:
            return version(name)
        except PackageNotFoundError:  # on the GPU machine packages sit on PYTHONPATH, unregistered
            return "?"

    machine_info["m2oe"] = {
        "device": DEVICE,
        "card": torch.cuda.get_device_name(DEVICE)
        if DEVICE.startswith("cuda")
        else f"{machine_info['cpu'].get('brand_raw', 'CPU')}, {os.cpu_count()} cores",
        "newton": __import__("newton").__version__,
        "warp": wp.__version__,
        "mujoco_warp": installed("mujoco-warp"),
        "torch": torch.__version__,
    }


def synchronize() -> None:
    """Wait for queued work of both Warp (the physics) and torch (everything else).  Warp is
    initialised first (a no-op once done): a torch-only benchmark may run before any scene, and
    Warp's calls fail before ``wp.init()``.  On the CPU Warp's is a no-op, and torch has no queue."""
    wp.init()
    wp.synchronize_device(DEVICE)
    if DEVICE.startswith("cuda"):
        torch.cuda.synchronize(DEVICE)


@pytest.fixture
def measure(benchmark):
    """``measure(fn, rounds, **counts)``: time ``fn`` for ``rounds`` rounds after a warm-up round,
    each call synchronized, and record ``<name>_per_s`` = count / median seconds in
    ``extra_info`` for every ``name=count`` given.  Returns the median seconds of one call (NaN
    under ``--benchmark-disable``)."""

    def run(fn, rounds: int, **counts: float) -> float:
        def call() -> None:
            fn()
            synchronize()

        benchmark.pedantic(call, rounds=rounds, warmup_rounds=WARMUP_ROUNDS, iterations=1)
        if benchmark.disabled:  # --benchmark-disable: every benchmark ran once, as a smoke test
            return math.nan
        seconds = benchmark.stats.stats.median
        for name, count in counts.items():
            benchmark.extra_info[f"{name}_per_s"] = count / seconds
        return seconds

    return run


def pytest_generate_tests(metafunc) -> None:
    """Every benchmark that takes ``worlds`` runs at each size; session scope makes pytest run all
    benchmarks of one size together, so that each size's scene is built once."""
    if "worlds" in metafunc.fixturenames:
        metafunc.parametrize("worlds", WORLDS, ids=lambda w: f"{w}w", scope="session")


@pytest.fixture(scope="session")
def device() -> str:
    return DEVICE


def build_scene(worlds: int):
    """A Newton scene of ``worlds`` worlds, each holding the three presets, warmed up.

    The backend class is imported directly rather than through the entry-point registry, so the
    suite also runs from a source tree that is not pip-installed.
    """
    from m2oe.backends import SceneSpec
    from m2oe.backends.newton import NewtonBackend
    from m2oe.morph import PRESETS

    built = NewtonBackend().build(SceneSpec(list(PRESETS.values()), num_worlds=worlds, device=DEVICE))
    for _ in range(WARMUP_STEPS):
        built.step()
    synchronize()
    return built


@pytest.fixture(scope="session")
def scene(worlds):
    """The benchmark scene of this size, built once per session (see :func:`build_scene`)."""
    built = build_scene(worlds)
    yield built
    built.close()


@pytest.fixture
def env(scene):
    """The training task on ``scene``, freshly reset."""
    from m2oe.core.task.config import TaskConfig
    from m2oe.core.task.env import MultiMorphEnv

    task = MultiMorphEnv(scene, TaskConfig())
    task.reset()
    return task
