"""Pictures of rollouts: shaded frames drawn by MuJoCo's OpenGL renderer, videos and training clips.

Outside :mod:`m2oe.core` because it depends on a simulator's renderer (``mujoco``), though it
simulates nothing: it draws the body poses any backend reports.  Import the sub-module you need:
:mod:`m2oe.viz.video` (recordings as MP4 or GIF), :mod:`m2oe.viz.render` (the renderer),
:mod:`m2oe.viz.clips` (the runner callback behind ``m2oe train --video-every``).
"""
