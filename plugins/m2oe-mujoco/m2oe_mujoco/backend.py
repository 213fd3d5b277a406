"""The entry point m2oe finds: ``mujoco = "m2oe_mujoco:MujocoBackend"`` in group ``m2oe.backends``."""

from __future__ import annotations

import mujoco

from m2oe.backends.base import Backend, SceneSpec
from m2oe_mujoco.scene import MujocoScene


class MujocoBackend(Backend):
    """DeepMind's MuJoCo, CPU only: a second simulator for sim-to-sim checks of trained policies."""

    name = "mujoco"

    def build(self, spec: SceneSpec) -> MujocoScene:
        return MujocoScene(spec)

    def devices(self) -> list[str]:
        return ["cpu"]

    @property
    def version(self) -> str:
        return mujoco.__version__
