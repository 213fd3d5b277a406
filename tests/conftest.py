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
    """Two envs, each holding the three presets on flat layers (Newton backend, CPU).

    Under Earth gravity: these scenes test the backend's mechanics (layers, contacts, resets,
    drives) with thresholds for drops, landing times and contact forces that Earth's six times
    larger gravity makes quick and clear; the lunar default is what the task, drive-speed and
    standing tests run under."""
    from m2oe.backends import EARTH_GRAVITY, SceneSpec, load

    scene = load("newton").build(SceneSpec(presets, num_worlds=NUM_ENVS, device="cpu", gravity=EARTH_GRAVITY))
    yield scene
    scene.close()


@pytest.fixture(scope="session")
def wave_scene(presets):
    """Two envs of the one-module robot on the wave terrain (amplitude 0.08 m, wavelength 3 m), under
    Earth gravity as :func:`flat_scene`."""
    from m2oe.backends import EARTH_GRAVITY, SceneSpec, TerrainSpec, load

    spec = SceneSpec(presets[:1], num_worlds=NUM_ENVS, device="cpu", terrain=TerrainSpec("wave"), gravity=EARTH_GRAVITY)
    scene = load("newton").build(spec)
    yield scene
    scene.close()
