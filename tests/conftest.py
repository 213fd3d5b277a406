"""Shared small scenes, built once per session so that Warp compiles each kernel once."""

from __future__ import annotations

import pytest

NUM_ENVS = 2


@pytest.fixture(scope="session")
def presets():
    from m2oe.morph import DRAGON, MINIMAL, TRICYCLE

    return [MINIMAL, DRAGON, TRICYCLE]


@pytest.fixture(scope="session")
def flat_scene(presets):
    """Two envs, each holding the three presets on flat layers (Newton backend, CPU)."""
    from m2oe.backends import SceneSpec, load

    scene = load("newton").build(SceneSpec(presets, num_envs=NUM_ENVS, device="cpu"))
    yield scene
    scene.close()


@pytest.fixture(scope="session")
def wave_scene(presets):
    """Two envs of the one-module robot on the wave terrain (amplitude 0.08 m, wavelength 3 m)."""
    from m2oe.backends import SceneSpec, TerrainSpec, load

    spec = SceneSpec(presets[:1], num_envs=NUM_ENVS, device="cpu", terrain=TerrainSpec(kind="wave"))
    scene = load("newton").build(spec)
    yield scene
    scene.close()
