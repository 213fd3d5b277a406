"""MuJoCo's OpenGL backend, chosen when the first renderer is made.

MuJoCo picks its OpenGL context class from ``MUJOCO_GL`` when it is imported and, without one,
tries a windowed context (GLFW), which fails where there is no display.  So before the first
renderer opens, on Linux with no display and no ``MUJOCO_GL`` of the user's, :func:`choose_gl`
sets ``egl`` where libEGL loads (Mesa's EGL renders on the CPU), else ``osmesa`` where libOSMesa
does.  A backend has usually imported ``mujoco`` by then, so MuJoCo's own context selection
(its ``gl_context`` module) is run again under the new value.  A ``MUJOCO_GL`` the user set is
never changed, and importing :mod:`m2oe` changes no environment variable.
"""

from __future__ import annotations

import ctypes
import functools
import importlib
import os
import sys

HEADLESS_LIBRARIES = (("egl", "libEGL.so.1"), ("osmesa", "libOSMesa.so.8"))
MUJOCO_CONTEXT_MODULE = "mujoco.rendering.classic.gl_context"  # where mujoco.Renderer finds GLContext


def _loads(library: str) -> bool:
    try:
        ctypes.CDLL(library)
    except OSError:
        return False
    return True


@functools.cache
def choose_gl() -> str | None:
    """Choose a headless ``MUJOCO_GL`` where none is set and there is no display (once per
    process); returns why no OpenGL context can open here, or None where rendering may work."""
    headless = sys.platform.startswith("linux") and not (os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))
    if "MUJOCO_GL" in os.environ or not headless:
        return None  # the user's choice, or MuJoCo's own default with a display
    for backend, library in HEADLESS_LIBRARIES:
        if _loads(library):
            os.environ["MUJOCO_GL"] = backend
            if MUJOCO_CONTEXT_MODULE in sys.modules:  # mujoco chose GLFW on import: choose again
                importlib.reload(sys.modules[MUJOCO_CONTEXT_MODULE])
            return None
    return "no headless OpenGL: neither libEGL nor libOSMesa is installed (Debian: libegl1 with Mesa's libegl-mesa0)"
