"""Terrain for one morphology's MuJoCo model, and where each env starts on it.

Every env is its own ``MjData`` of one shared model, so envs never meet and the terrain needs no
layers: one ground per model, at ``z = 0``.  Env origins lie on the same grid as the Newton
backend's (square as possible, filled row by row, centred on the origin, ``env_spacing`` apart),
so env ``i`` stands on the same patch of ground in both simulators.

* flat ground (a terrain kind without a heightfield cell): a plane (a half-space in MuJoCo,
  harmless here since nothing lies under it);
* any other kind of :mod:`m2oe.terrains`: a heightfield sampling :meth:`TerrainSpec.height` over
  the grid plus ``border`` at :attr:`TerrainSpec.heightfield_cell` (as the Newton backend does).
"""

from __future__ import annotations

import math

import mujoco
import numpy as np

from m2oe.backends.base import TerrainSpec
from m2oe_mujoco.model import ROBOT_CONTYPE

_HFIELD_BASE = 1.0  # depth (m) of the heightfield's solid base below its lowest point


def env_origins(spec: TerrainSpec, num_worlds: int) -> np.ndarray:
    """Where each env starts, ``[E, 3]`` (m): its grid point on the ground."""
    xy = spec.env_xy(num_worlds)
    return np.concatenate([xy, spec.height(xy[:, 0], xy[:, 1])[:, None]], axis=1)


def add_terrain(mj: mujoco.MjSpec, spec: TerrainSpec, num_worlds: int) -> None:
    """Add the ground to ``mj``: it collides with robot geoms, which do not collide with each other."""
    common = dict(name="terrain", contype=0, conaffinity=ROBOT_CONTYPE, friction=[spec.friction, 0.005, 0.0001])
    if spec.heightfield_cell is None:
        mj.worldbody.add_geom(type=mujoco.mjtGeom.mjGEOM_PLANE, size=[0.0, 0.0, 1.0], **common)
        return
    xy = spec.env_xy(num_worlds)
    hx, hy = np.abs(xy).max(axis=0) + spec.border
    step = spec.heightfield_cell
    ncol, nrow = int(math.ceil(2.0 * hx / step)) + 1, int(math.ceil(2.0 * hy / step)) + 1
    # MuJoCo heightfield rows run along y from -hy, columns along x from -hx; the compiler
    # normalises elevations to [0, 1] by their own range, which size[2] scales above the geom's z,
    # so the samples' range, not a bound of it, maps them back exactly (as on Newton).
    xs, ys = np.linspace(-hx, hx, ncol), np.linspace(-hy, hy, nrow)
    heights = spec.height(xs[None, :], ys[:, None])
    low = float(heights.min())
    span = max(float(heights.max()) - low, 1e-6)
    data = (heights - low) / span
    mj.add_hfield(
        name="terrain", size=[hx, hy, span, _HFIELD_BASE], nrow=nrow, ncol=ncol, userdata=data.ravel().tolist()
    )
    mj.worldbody.add_geom(type=mujoco.mjtGeom.mjGEOM_HFIELD, hfieldname="terrain", pos=[0.0, 0.0, low], **common)
