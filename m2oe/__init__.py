"""m2oe: multi-morphology reinforcement learning of modular robots (M2oE) on Newton.

Importing this package loads nothing heavy; import the room you need: :mod:`m2oe.morph` (the
robot), :mod:`m2oe.backends` (the simulator seam), :mod:`m2oe.core` (task, learning, evaluation).
It does one thing first: on a machine without a display it chooses MuJoCo's headless OpenGL
backend (:mod:`m2oe.gl`), which must happen before anything imports ``mujoco``.
"""

import m2oe.gl  # noqa: F401

__version__ = "0.1.0"
