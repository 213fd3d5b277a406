"""A MuJoCo (CPU) backend for m2oe, installed and found the way any third-party backend would be.

See the README next to this package for how it registers itself.
"""

import m2oe  # noqa: F401  (first: it chooses MUJOCO_GL on a headless machine, before mujoco is imported)
from m2oe_mujoco.backend import MujocoBackend

__all__ = ["MujocoBackend"]
