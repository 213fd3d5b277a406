"""MuJoCo's OpenGL backend on a machine without a display, chosen when ``m2oe`` is imported.

MuJoCo reads ``MUJOCO_GL`` once, when it is first imported, and without it tries a windowed
context (GLFW), which fails where there is no display.  ``m2oe`` is imported before any backend
(and so before Newton's solver or the MuJoCo plugin import ``mujoco``), so ``import m2oe`` makes
the choice: on Linux with no display and no ``MUJOCO_GL`` of the user's, ``egl`` where libEGL
loads (Mesa's EGL renders on the CPU), else ``osmesa`` where libOSMesa does.  The probe is a
``dlopen``; no subprocess, no context is created until something renders.
"""

from __future__ import annotations

import ctypes
import os
import sys

HEADLESS_LIBRARIES = (("egl", "libEGL.so.1"), ("osmesa", "libOSMesa.so.8"))


def _loads(library: str) -> bool:
    try:
        ctypes.CDLL(library)
    except OSError:
        return False
    return True


def choose_headless_gl() -> str | None:
    """Set ``MUJOCO_GL`` where it is unset on a headless Linux machine; returns why no headless
    OpenGL exists there, or None where rendering may work."""
    headless = sys.platform.startswith("linux") and not (os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))
    if "MUJOCO_GL" in os.environ or not headless:
        return None  # the user's choice, or MuJoCo's own default with a display
    if "mujoco" in sys.modules:
        return "mujoco was imported before m2oe, so MUJOCO_GL was not chosen in time (set MUJOCO_GL=egl)"
    for backend, library in HEADLESS_LIBRARIES:
        if _loads(library):
            os.environ["MUJOCO_GL"] = backend
            return None
    return "no headless OpenGL: neither libEGL nor libOSMesa is installed (Debian: libegl1 with Mesa's libegl-mesa0)"


UNAVAILABLE = choose_headless_gl()
"""Why MuJoCo cannot render in this process, as decided on import, or None."""
