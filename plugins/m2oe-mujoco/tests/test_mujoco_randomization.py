"""Physics randomization on the MuJoCo backend: each env simulates its own drawn wheel friction and
base mass, the draws the Newton backend makes for the same seed (``PhysicsRandomization.draw``)."""

import mujoco
import numpy as np
import pytest

import m2oe_mujoco.build
from m2oe.backends.base import PhysicsRandomization, SceneSpec
from m2oe.morph import DRAGON, MINIMAL
from m2oe_mujoco import MujocoBackend
from m2oe_mujoco.randomize import randomized_models

pytestmark = pytest.mark.sim

E = 3
RANGES = PhysicsRandomization(wheel_friction=(0.5, 0.7), base_mass_scale=(1.5, 2.0))  # away from the authored


def _wheel_geoms(model: mujoco.MjModel, morphology) -> list[np.ndarray]:
    wheels = [model.body(w).id for m in morphology.modules for w in m.wheel_bodies]
    return [np.flatnonzero(model.geom_bodyid == b) for b in wheels]


@pytest.fixture(scope="module")
def scene():
    spec = SceneSpec([MINIMAL, DRAGON], num_worlds=E, randomization=RANGES, seed=1)
    scene = MujocoBackend().build(spec)
    yield scene
    scene.close()


def test_every_env_model_holds_its_draw_of_wheel_friction_and_base_mass(scene):
    draws = RANGES.draw(1, E, [MINIMAL, DRAGON])
    for group, (friction, scale) in zip(scene.groups, draws):
        authored, root = group.model, group.model.body(group.morphology.root_body).id
        wheel_geoms = _wheel_geoms(authored, group.morphology)
        others = np.setdiff1d(np.arange(authored.ngeom), np.concatenate(wheel_geoms))
        assert friction.shape == (E, len(wheel_geoms))
        for e, model in enumerate(group.models):
            assert model is not authored
            for geoms, value in zip(wheel_geoms, friction[e]):
                assert np.all(model.geom_friction[geoms, 0] == value)
            np.testing.assert_array_equal(model.geom_friction[others], authored.geom_friction[others])
            assert model.body_mass[root] == pytest.approx(scale[e] * authored.body_mass[root], rel=1e-12)
            np.testing.assert_allclose(model.body_inertia[root], scale[e] * authored.body_inertia[root], rtol=1e-12)
        assert np.all((friction >= 0.5) & (friction <= 0.7)) and np.all((scale >= 1.5) & (scale <= 2.0))
        assert len(set(scale)) == E and len(set(friction[:, 0])) == E  # drawn per env
    again, other = RANGES.draw(1, E, [MINIMAL, DRAGON]), RANGES.draw(2, E, [MINIMAL, DRAGON])
    assert all(np.array_equal(a[1], b[1]) and np.array_equal(a[0], b[0]) for a, b in zip(draws, again))
    assert not np.array_equal(draws[0][1], other[0][1])


def test_a_randomized_model_equals_one_compiled_with_the_drawn_values(monkeypatch):
    """What the compiler derives from masses (subtree masses, invweights, ``stat``) is right."""
    friction, scale = np.array([[0.55, 0.65]]), np.array([1.7])
    spec = SceneSpec([MINIMAL], num_worlds=1)
    authored, _ = m2oe_mujoco.build.build_model(MINIMAL, spec)
    (randomized,) = randomized_models(authored, MINIMAL, friction, scale)
    add_robot = m2oe_mujoco.build.add_robot

    def add_drawn_robot(mj: mujoco.MjSpec, morphology) -> None:
        add_robot(mj, morphology)
        root = mj.body(morphology.root_body)
        root.mass *= scale[0]
        root.inertia = root.inertia * scale[0]
        for wheel, value in zip(morphology.modules[0].wheel_bodies, friction[0]):
            for geom in mj.body(wheel).geoms:
                geom.friction[0] = value

    monkeypatch.setattr(m2oe_mujoco.build, "add_robot", add_drawn_robot)
    compiled, _ = m2oe_mujoco.build.build_model(MINIMAL, spec)
    differing = []
    for name in dir(compiled):
        value = getattr(compiled, name)
        if isinstance(value, np.ndarray) and value.dtype.kind == "f":
            if not np.allclose(getattr(randomized, name), value, rtol=1e-12, atol=0):
                differing.append(name)
    for name in ("meanmass", "meaninertia", "meansize", "extent"):
        if getattr(randomized.stat, name) != pytest.approx(getattr(compiled.stat, name), rel=1e-12):
            differing.append(f"stat.{name}")
    assert not differing
    assert not np.allclose(randomized.dof_invweight0, authored.dof_invweight0)  # the draw mattered


def test_each_env_is_stepped_and_looked_at_with_its_own_model(scene):
    group = scene.groups[0]
    start, ctrl = group._state.copy(), group._ctrl.copy()
    scene.step()
    for e, model in enumerate(group.models):
        ends = []
        for m in (model, group.model):
            data = mujoco.MjData(m)
            mujoco.mj_setState(m, data, start[e], mujoco.mjtState.mjSTATE_FULLPHYSICS)
            data.ctrl[:] = ctrl[e]
            mujoco.mj_step(m, data, scene.spec.decimation)
            ends.append(np.concatenate([data.qpos, data.qvel]))
        own, authored = ends
        stepped = group.mjdata(e)
        np.testing.assert_allclose(np.concatenate([stepped.qpos, stepped.qvel]), own, rtol=0, atol=1e-9)
        assert np.abs(own - authored).max() > 1e-6, "the draw did not change the motion"
        # the free joint's translational inertia is the robot's mass: the env's own, drawn one
        mass = np.zeros((model.nv, model.nv))
        mujoco.mj_fullM(model, stepped, mass)
        root = model.body(group.morphology.root_body).id
        assert mass[0, 0] == pytest.approx(model.body_subtreemass[root], rel=1e-12)
        assert model.body_subtreemass[root] > group.model.body_subtreemass[root] + 1.0
