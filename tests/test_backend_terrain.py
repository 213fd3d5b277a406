"""Layered terrain geometry (no simulation): grid, layer heights, the sampled wave."""

from __future__ import annotations

import numpy as np
import pytest

from m2oe.backends.base import TerrainSpec
from m2oe.backends.newton.terrain import TerrainLayers, layer_collision_group
from m2oe.terrains import Wave


def test_env_grid_is_centred_and_spaced():
    t = TerrainLayers(TerrainSpec(env_spacing=6.0), num_layers=3, num_worlds=5)
    assert t.grid_shape == (2, 3)
    xy = t.env_xy
    assert xy.shape == (5, 2)
    assert np.allclose(np.unique(xy[:, 0]), [-6.0, 0.0, 6.0]) and np.allclose(np.unique(xy[:, 1]), [-3.0, 3.0])
    hx, hy = t.half_extent
    assert hx == pytest.approx(6.0 + t.spec.border) and hy == pytest.approx(3.0 + t.spec.border)


def test_layers_are_stacked_and_grouped():
    t = TerrainLayers(TerrainSpec(layer_spacing=10.0), num_layers=3, num_worlds=4)
    assert np.allclose(t.layer_z, [0.0, 10.0, 20.0])
    origins = t.env_origins()
    assert origins.shape == (3, 4, 3)
    assert np.allclose(origins[:, :, 2], t.layer_z[:, None])  # flat: origins on the layer base
    assert [layer_collision_group(k) for k in range(3)] == [1, 2, 3]


def test_wave_samples_the_analytic_surface():
    spec = TerrainSpec(Wave(amplitude=0.08, wavelength=3.0))
    t = TerrainLayers(spec, num_layers=1, num_worlds=4)
    hx, hy = t.half_extent
    hf = t._heightfield(hx, hy)
    z = hf.min_z + np.asarray(hf.data) * (hf.max_z - hf.min_z)
    xs, ys = np.linspace(-hx, hx, hf.ncol), np.linspace(-hy, hy, hf.nrow)
    assert np.allclose(z, t.spec.height(xs[None, :], ys[:, None]), atol=1e-6)
    assert z.max() == pytest.approx(spec.ground.amplitude, rel=0.03)
    assert np.allclose(t.spec.height(t.env_xy[:, 0], t.env_xy[:, 1]), 0.0, atol=1e-12)  # origins on zero crossings
