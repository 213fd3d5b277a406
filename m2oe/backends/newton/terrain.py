"""Multi-layer terrain: one layer per morphology, stacked along z, with env origins on a grid.

MuJoCo-Warp needs every world to hold the same bodies, so a world carries one robot of each
morphology and the robots are kept apart by height: layer ``k`` lies at ``z = k * layer_spacing``
and only robot ``k`` collides with it (collision group ``k + 1`` on both, see
:func:`layer_collision_group`).  A layer is a finite solid, never a plane: a box on flat ground, else
a heightfield sampling the terrain kind's height function (:mod:`m2oe.terrains`).  Not a plane:
a MuJoCo plane is a half-space, and the robots of the lower layers would sit deep inside it.

The terrain is global (Newton world ``-1``), so a single shape per layer serves all worlds; the
worlds themselves never collide with each other, so a robot that drives into a neighbour's patch
meets nothing but the ground.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import newton
import numpy as np
import warp as wp

from m2oe.backends.base import TerrainSpec

# A flat layer is a box this thick (m): deep enough that nothing tunnels through it in one step.
_FLAT_THICKNESS = 1.0


def layer_collision_group(layer: int) -> int:
    """Newton collision group of layer ``layer`` and of the robot standing on it.

    Positive groups collide only with themselves (and negative groups, which the scene does not
    use), so robot ``k`` meets terrain ``k`` only, and robots of different layers never meet.
    """
    return layer + 1


@dataclass(frozen=True)
class TerrainLayers:
    """Geometry of a layered terrain: where each layer lies and where each env starts on it."""

    spec: TerrainSpec
    num_layers: int
    num_worlds: int

    def __post_init__(self) -> None:
        if self.num_layers < 1:
            raise ValueError(f"terrain needs at least one layer, got num_layers={self.num_layers}")
        if self.num_worlds < 1:
            raise ValueError(f"terrain needs at least one env, got num_worlds={self.num_worlds}")

    # --- layout ---------------------------------------------------------------------------
    @property
    def grid_shape(self) -> tuple[int, int]:
        """``(rows, cols)`` of the env grid (:meth:`TerrainSpec.grid_shape`)."""
        return self.spec.grid_shape(self.num_worlds)

    @property
    def env_xy(self) -> np.ndarray:
        """Env origins in the horizontal plane, ``[E, 2]`` (m), centred on ``(0, 0)``."""
        return self.spec.env_xy(self.num_worlds)

    @property
    def layer_z(self) -> np.ndarray:
        """Height of each layer's base surface, ``[L]`` (m)."""
        return np.arange(self.num_layers) * self.spec.layer_spacing

    @property
    def half_extent(self) -> tuple[float, float]:
        """Half sizes ``(hx, hy)`` of every layer: the env grid plus ``spec.border`` on each side."""
        rows, cols = self.grid_shape
        hx = (cols - 1) / 2.0 * self.spec.env_spacing + self.spec.border
        hy = (rows - 1) / 2.0 * self.spec.env_spacing + self.spec.border
        return hx, hy

    def env_origins(self) -> np.ndarray:
        """Origin of every env on every layer, ``[L, E, 3]`` (m): the grid point on the surface."""
        xy = self.env_xy
        z = self.spec.height(xy[:, 0], xy[:, 1])
        origins = np.empty((self.num_layers, self.num_worlds, 3))
        origins[:, :, :2] = xy
        origins[:, :, 2] = self.layer_z[:, None] + z[None, :]
        return origins

    # --- building -------------------------------------------------------------------------
    def add_to(self, builder: newton.ModelBuilder) -> list[int]:
        """Add one static shape per layer to ``builder`` (outside any world) and return their indices."""
        hx, hy = self.half_extent
        heightfield = self._heightfield(hx, hy) if self.spec.heightfield_cell is not None else None
        shapes = []
        for layer, z in enumerate(self.layer_z):
            cfg = newton.ModelBuilder.ShapeConfig(mu=self.spec.friction, collision_group=layer_collision_group(layer))
            label = f"terrain/layer_{layer}"
            if heightfield is None:
                xform = wp.transform((0.0, 0.0, float(z) - _FLAT_THICKNESS / 2.0), wp.quat_identity())
                shapes.append(
                    builder.add_shape_box(
                        body=-1, xform=xform, hx=hx, hy=hy, hz=_FLAT_THICKNESS / 2.0, cfg=cfg, label=label
                    )
                )
            else:
                xform = wp.transform((0.0, 0.0, float(z)), wp.quat_identity())
                shapes.append(builder.add_shape_heightfield(xform=xform, heightfield=heightfield, cfg=cfg, label=label))
        return shapes

    def _heightfield(self, hx: float, hy: float) -> newton.Heightfield:
        """Sample the ground on a regular grid of ``heightfield_cell``; rows run along y and columns along x."""
        step = self.spec.heightfield_cell
        ncol = int(math.ceil(2.0 * hx / step)) + 1
        nrow = int(math.ceil(2.0 * hy / step)) + 1
        xs = np.linspace(-hx, hx, ncol)
        ys = np.linspace(-hy, hy, nrow)
        data = self.spec.height(xs[None, :], ys[:, None]).astype(np.float32)
        # No explicit min_z/max_z: Newton normalises the samples by their own range and maps that
        # range back, so a bound such as the wave's +-amplitude would stretch a grid that misses the
        # exact peaks.
        return newton.Heightfield(data=data, nrow=nrow, ncol=ncol, hx=hx, hy=hy)
