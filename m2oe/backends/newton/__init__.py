"""The built-in backend: Newton with its MuJoCo-Warp solver.

Registered under the entry-point group ``m2oe.backends`` as ``newton`` (see ``pyproject.toml``).

Importing it keeps Warp and Newton quiet about what a user cannot act on, unless the environment
variable ``M2OE_VERBOSE=1`` (the CLI's ``--verbose``) asks for everything: Warp's start-up banner
and per-kernel-module load messages (hundreds of lines when a scene compiles; Warp's log level is
process-wide), the CUDA-driver warning Warp's C library prints on a machine without an NVIDIA
driver (CPU simulation works; asking for ``cuda`` there is refused with the devices that exist),
and Newton's warning that the layered terrain's heightfields do not collide with each other (they
never should).  Warp's other warnings and errors still show.
"""

from __future__ import annotations

import os
import sys
import tempfile
import warnings

import newton
import warp as wp

from m2oe.backends.base import Backend, SceneSpec
from m2oe.backends.newton.scene import NewtonScene

CUDA_DRIVER_WARNING = "Could not find or load the NVIDIA CUDA driver"
HEIGHTFIELD_WARNING = "Heightfield-vs-heightfield collision is not supported"


def verbose_requested() -> bool:
    """``M2OE_VERBOSE`` set to anything but ``0``."""
    return os.environ.get("M2OE_VERBOSE", "") not in ("", "0")


def _init_warp_without_cuda_driver_warning() -> None:
    """``wp.init()`` with the C library's stderr captured and passed on without the CUDA-driver warning."""
    sys.stderr.flush()
    saved = os.dup(2)
    with tempfile.TemporaryFile() as captured:
        os.dup2(captured.fileno(), 2)
        try:
            wp.init()
        finally:
            os.dup2(saved, 2)
            os.close(saved)
        captured.seek(0)
        lines = captured.read().decode(errors="replace").splitlines(keepends=True)
    sys.stderr.write("".join(line for line in lines if CUDA_DRIVER_WARNING not in line))


def quiet() -> None:
    """Hide the messages the module docstring lists; everything else Warp and Newton say still shows."""
    wp.config.log_level = max(wp.config.log_level, wp.LOG_WARNING)
    warnings.filterwarnings("ignore", message=HEIGHTFIELD_WARNING, category=newton.NewtonWarning)
    _init_warp_without_cuda_driver_warning()


if not verbose_requested():
    quiet()


class NewtonBackend(Backend):
    """Builds :class:`NewtonScene` objects: USD morphologies on layered terrain, MuJoCo-Warp physics."""

    name = "newton"
    # bench/RESULTS.md: raw stepping of the three presets, 64 worlds on the 2-core CPU (MuJoCo-Warp's
    # ~800 kernel launches a step), 2048 worlds on an H200 (graph-captured)
    throughput = {"cpu": 130.0, "cuda": 179_000.0}

    def __init__(self, verbose: bool | None = None) -> None:
        """``verbose=True`` lets Warp's module load messages through from now on (the default,
        ``M2OE_VERBOSE``, decided already on import; see the module docstring)."""
        if verbose:
            wp.config.log_level = min(wp.config.log_level, wp.LOG_INFO)
        elif verbose is False:
            quiet()

    def build(self, spec: SceneSpec) -> NewtonScene:
        devices = self.devices()
        if str(wp.get_device(spec.device)) not in devices:
            raise ValueError(
                f"device {spec.device!r} is not available to the newton backend; expected one of {devices}"
            )
        return NewtonScene(spec)

    def devices(self) -> list[str]:
        return [str(d) for d in wp.get_devices()]

    @property
    def version(self) -> str:
        return newton.__version__


__all__ = ["NewtonBackend", "NewtonScene"]
