"""Every built-in terrain kind on both backends: the same sampled heights, and a robot dropped on
it comes to rest on the ground its height function gives, the same on Newton and on MuJoCo.

Small scenes: the one-module robot in two envs a non-round 3.7 m apart (so that they stand on
different patches), under Earth gravity so that it lands and settles within a second.  Kinds with
relief take parameters that make the ground under the wheels differ from level by several
tolerances, so a backend that built level ground instead would fail."""

from __future__ import annotations

import functools
from importlib import metadata

import numpy as np
import pytest

from m2oe.backends import EARTH_GRAVITY, SceneSpec, TerrainSpec, load
from m2oe.backends.newton.terrain import TerrainLayers
from m2oe.morph import MINIMAL
from m2oe.morph.arm import ARM
from m2oe.terrains import registry
from m2oe_mujoco.build import build_model

pytestmark = [pytest.mark.slow, pytest.mark.sim]

KINDS = {
    "flat": "flat",
    "wave": "wave",
    "rough": "rough:amplitude=0.15,feature_size=2.0,seed=3",
}
"""What each kind is tested as: the paper's wave, and rough ground twice as high as the default."""
NUM_WORLDS, ENV_SPACING, SETTLE_STEPS = 2, 3.7, 50
REST_TOLERANCE = 0.004  # m: contact depth, and the heightfield's linear interpolation


def terrain(kind: str) -> TerrainSpec:
    return TerrainSpec(KINDS[kind], env_spacing=ENV_SPACING)


def test_every_builtin_kind_is_tested():
    builtin = {
        ep.name for ep in metadata.entry_points(group=registry.ENTRY_POINT_GROUP) if ep.value.startswith("m2oe.")
    }
    assert builtin == set(KINDS)


@pytest.mark.parametrize("kind", ["wave", "rough"])
def test_both_backends_sample_the_same_heights(kind):
    spec = terrain(kind)
    layers = TerrainLayers(spec, num_layers=1, num_worlds=NUM_WORLDS)
    hf = layers._heightfield(*layers.half_extent)
    newton_z = hf.min_z + np.asarray(hf.data) * (hf.max_z - hf.min_z)
    model, _ = build_model(MINIMAL, SceneSpec([MINIMAL], num_worlds=NUM_WORLDS, terrain=spec))
    field = model.hfield("terrain")
    geom = model.geom("terrain")
    assert (field.nrow[0], field.ncol[0]) == (hf.nrow, hf.ncol)
    assert model.hfield_size[field.id][:2] == pytest.approx([hf.hx, hf.hy])
    mujoco_z = geom.pos[2] + model.hfield_size[field.id][2] * field.data.reshape(hf.nrow, hf.ncol)
    xs, ys = np.linspace(-hf.hx, hf.hx, hf.ncol), np.linspace(-hf.hy, hf.hy, hf.nrow)
    exact = spec.height(xs[None, :], ys[:, None])
    np.testing.assert_allclose(newton_z, exact, atol=1e-6)
    np.testing.assert_allclose(mujoco_z, exact, atol=1e-6)
    assert np.ptp(exact) > 0.9 * spec.spawn_clearance  # the ground is not level


def resting_bottom(spec: TerrainSpec, centre: np.ndarray, axis: np.ndarray) -> float:
    """How low (m) the bottom of a wheel with its centre above ``centre[:2]`` and its spin axis
    along ``axis`` (level) can sit on ``spec``'s ground: the highest of ``h(p) + sqrt(r² - u²)``
    over the ground points ``p`` under the wheel, ``u`` along its rolling direction and across its
    width, less ``r``.  On a slope or in a trough this lies above the ground under the centre."""
    r, half_width = MINIMAL.modules[0].wheel_radius, ARM.wheel_width / 2
    along = axis[:2] / np.linalg.norm(axis[:2])
    rolling = np.array([-along[1], along[0]])
    u, v = np.meshgrid(np.linspace(-r, r, 81), np.linspace(-half_width, half_width, 9))
    x = centre[0] + u * rolling[0] + v * along[0]
    y = centre[1] + u * rolling[1] + v * along[1]
    return float((spec.height(x, y) + np.sqrt(r * r - u * u)).max() - r)


def spin_axis(quat: np.ndarray) -> np.ndarray:
    """The body's y axis (a wheel's spin axis) in the world, from its ``(x, y, z, w)`` quaternion."""
    x, y, z, w = quat
    return np.array([2 * (x * y - w * z), 1 - 2 * (x * x + z * z), 2 * (y * z + w * x)])


@functools.lru_cache(maxsize=None)
def settled_wheels(backend: str, kind: str) -> tuple[np.ndarray, np.ndarray]:
    """``(wheel bottoms, where the ground lets them rest)`` (m, above the layer's base), ``[E, W]``,
    after the robot fell from its spawn height onto ``kind`` and stood ``SETTLE_STEPS`` steps."""
    spec = SceneSpec([MINIMAL], num_worlds=NUM_WORLDS, terrain=terrain(kind), gravity=EARTH_GRAVITY)
    scene = load(backend).build(spec)
    try:
        group = scene.groups[0]
        for _ in range(SETTLE_STEPS):
            scene.step()
        assert not group.nonfinite.any()
        pose = group.body_pose_w.numpy().astype(np.float64)
    finally:
        scene.close()
    wheels = [MINIMAL.body_paths.index(w) for m in MINIMAL.modules for w in m.wheel_bodies]
    origin_xy = spec.terrain.env_xy(NUM_WORLDS)
    origin = np.concatenate([origin_xy, spec.terrain.height(origin_xy[:, 0], origin_xy[:, 1])[:, None]], axis=1)
    centre = pose[:, wheels, :3] + origin[:, None, :]
    rest = np.array(
        [
            [resting_bottom(spec.terrain, centre[e, k], spin_axis(pose[e, w, 3:])) for k, w in enumerate(wheels)]
            for e in range(NUM_WORLDS)
        ]
    )
    return centre[..., 2] - MINIMAL.modules[0].wheel_radius, rest


@pytest.mark.parametrize("kind", list(KINDS))
@pytest.mark.parametrize("backend", ["mujoco", "newton"])
def test_a_dropped_robot_rests_on_the_ground_its_height_function_gives(backend, kind):
    bottoms, rest = settled_wheels(backend, kind)
    np.testing.assert_allclose(bottoms, rest, atol=REST_TOLERANCE)
    if kind != "flat":
        assert np.ptp(rest) > 5 * REST_TOLERANCE  # the wheels stand at different heights: level ground fails


@pytest.mark.parametrize("kind", ["flat", "rough"])
def test_the_robot_rests_at_the_same_heights_on_both_backends(kind):
    """Where the robot stands still on both.  On the wave's slopes (up to 9.6°) Newton's heightfield
    contacts let it slide further downhill than MuJoCo's (env 1 comes to rest 1.7 cm lower), so
    there the backends agree on the ground (the sampled heights above, and each rests on it),
    not on where the robot ends up."""
    np.testing.assert_allclose(settled_wheels("newton", kind)[0], settled_wheels("mujoco", kind)[0], atol=0.005)
