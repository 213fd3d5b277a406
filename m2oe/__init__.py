"""m2oe: multi-morphology reinforcement learning of modular robots (M2oE) on Newton.

Importing this package loads nothing heavy and changes no environment variable; import the room
you need: :mod:`m2oe.morph` (the robot), :mod:`m2oe.backends` (the simulator seam),
:mod:`m2oe.core` (task, learning, evaluation), :mod:`m2oe.viz` (rendered videos).
"""

__version__ = "0.1.0"
