"""Physics randomization: one copy of a morphology's compiled model per env, with that env's draws.

:func:`mujoco.rollout` steps each initial state with its own model when given one per state, so
an env's wheel friction and base mass live in its own ``MjModel``.  A mass change reaches quantities
the compiler derived from the masses: :func:`mujoco.mj_setConst` recomputes all of them
(``body_subtreemass``, ``dof_M0``, the ``invweight0`` fields that soften constraints,
``actuator_acc0``) except the statistics ``stat.meanmass`` and ``stat.meaninertia`` (which scales
the solver's tolerance), set here as the compiler does.  The tests check that the result equals a
model compiled with the drawn mass.

A model holds the whole terrain, so a heightfield (any terrain but flat ground) is copied once per env.
"""

from __future__ import annotations

import copy

import mujoco
import numpy as np

from m2oe.morph import Morphology


def randomized_models(
    model: mujoco.MjModel, morphology: Morphology, wheel_friction: np.ndarray, mass_scale: np.ndarray
) -> list[mujoco.MjModel]:
    """One copy of ``model`` per env: env ``e``'s wheel ``w`` (in ``body_paths`` order) slides with
    friction ``wheel_friction[e, w]`` on every geom of the wheel, and the root body's mass and
    inertia are scaled by ``mass_scale[e]``."""
    wheels = [model.body(w).id for module in morphology.modules for w in module.wheel_bodies]
    wheel_geoms = [np.flatnonzero(model.geom_bodyid == body) for body in wheels]
    root = model.body(morphology.root_body).id
    scratch = mujoco.MjData(model)
    models = []
    for friction, scale in zip(wheel_friction, mass_scale):
        m = copy.copy(model)
        for geoms, value in zip(wheel_geoms, friction):
            m.geom_friction[geoms, 0] = value
        m.body_mass[root] *= scale
        m.body_inertia[root] *= scale
        mujoco.mj_setConst(m, scratch)
        m.stat.meanmass = m.body_mass[1:].mean()
        m.stat.meaninertia = m.dof_M0.mean()
        models.append(m)
    return models
