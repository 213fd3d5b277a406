"""The built-in backend: Newton with its MuJoCo-Warp solver.

Registered under the entry-point group ``m2oe.backends`` as ``newton`` (see ``pyproject.toml``).
"""

from __future__ import annotations

import newton
import warp as wp

from m2oe.backends.base import Backend, SceneSpec
from m2oe.backends.newton.scene import NewtonScene


class NewtonBackend(Backend):
    """Builds :class:`NewtonScene` objects: USD morphologies on layered terrain, MuJoCo-Warp physics."""

    name = "newton"

    def __init__(self, verbose: bool = False) -> None:
        """``verbose=False`` hides Warp's per-kernel-module load messages (hundreds of lines when a
        scene compiles; Warp's log level is process-wide), keeping its warnings and errors."""
        if not verbose:
            wp.config.log_level = max(wp.config.log_level, wp.LOG_WARNING)

    def build(self, spec: SceneSpec) -> NewtonScene:
        devices = self.devices()
        if str(wp.get_device(spec.device)) not in devices:
            raise ValueError(f"device {spec.device!r} is not available to the newton backend; expected one of {devices}")
        return NewtonScene(spec)

    def devices(self) -> list[str]:
        return [str(d) for d in wp.get_devices()]

    @property
    def version(self) -> str:
        return newton.__version__


__all__ = ["NewtonBackend", "NewtonScene"]
