"""The entry point m2oe finds: ``mujoco = "m2oe_mujoco:MujocoBackend"`` in group ``m2oe.backends``."""

from __future__ import annotations

import mujoco

from m2oe.backends.base import Backend, SceneSpec
from m2oe_mujoco.scene import MujocoScene


class MujocoBackend(Backend):
    """DeepMind's MuJoCo, CPU only: the fastest way to train on a CPU, and a second simulator for
    sim-to-sim checks of policies trained on Newton."""

    name = "mujoco"
    # bench/stepping.py --envs 64 on a 2-core CPU: 12.9k / 7.3k / 6.8k env-steps/s of Minimal /
    # Dragon / Tricycle, i.e. about 2,800 worlds/s of all three (Newton's CPU path: about 130)
    throughput = {"cpu": 2800.0}

    def build(self, spec: SceneSpec) -> MujocoScene:
        return MujocoScene(spec)

    def devices(self) -> list[str]:
        return ["cpu"]

    @property
    def version(self) -> str:
        return mujoco.__version__
