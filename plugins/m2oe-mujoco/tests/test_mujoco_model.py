"""The MuJoCo model is the USD morphology: bodies, inertia, joints, limits, drives, shapes, terrain."""

import math

import mujoco
import numpy as np
import pytest
from pxr import Usd, UsdGeom, UsdPhysics

from m2oe.backends.base import SceneSpec, TerrainSpec
from m2oe.morph import PRESETS
from m2oe.terrains import Wave
from m2oe_mujoco.build import build_model
from m2oe_mujoco.model import default_qpos
from m2oe_mujoco.terrain import env_origins

pytestmark = pytest.mark.sim


@pytest.fixture(scope="module", params=list(PRESETS))
def built(request):
    morphology = PRESETS[request.param]
    model, sensors = build_model(morphology, SceneSpec([morphology]))
    return morphology, model


def _world(stage: Usd.Stage, path: str) -> np.ndarray:
    return np.array(UsdGeom.Xformable(stage.GetPrimAtPath(path)).ComputeLocalToWorldTransform(Usd.TimeCode.Default())).T


def test_bodies_and_inertia_are_the_stages(built):
    morphology, model = built
    assert model.nbody - 1 == len(morphology.body_paths)
    assert model.body_mass.sum() == pytest.approx(morphology.total_mass, rel=1e-6)
    for path in morphology.body_paths:
        mass = UsdPhysics.MassAPI(morphology.stage.GetPrimAtPath(path))
        body = model.body(path)
        assert body.mass[0] == pytest.approx(mass.GetMassAttr().Get(), rel=1e-6)
        np.testing.assert_allclose(body.ipos, mass.GetCenterOfMassAttr().Get(), atol=1e-7)
        np.testing.assert_allclose(np.sort(body.inertia), np.sort(mass.GetDiagonalInertiaAttr().Get()), rtol=1e-6)


def test_default_state_puts_every_body_at_its_authored_pose(built):
    morphology, model = built
    data = mujoco.MjData(model)
    data.qpos[:] = default_qpos(model, morphology)
    mujoco.mj_kinematics(model, data)
    for path in morphology.body_paths:
        pose = _world(morphology.stage, path)
        np.testing.assert_allclose(data.body(path).xpos, pose[:3, 3], atol=1e-6)
        np.testing.assert_allclose(data.body(path).xmat.reshape(3, 3), pose[:3, :3], atol=1e-6)


def test_joints_limits_and_drives_are_the_stages(built):
    morphology, model = built
    hinges = [model.joint(j).name for j in range(model.njnt) if model.jnt_type[j] == mujoco.mjtJoint.mjJNT_HINGE]
    assert sorted(hinges) == sorted(morphology.joint_paths)
    assert model.njnt == len(hinges) + 1 and model.jnt_type[0] == mujoco.mjtJoint.mjJNT_FREE
    assert [model.actuator(a).name for a in range(model.nu)] == list(morphology.joint_paths)  # action order
    for a, path in enumerate(morphology.joint_paths):
        prim = morphology.stage.GetPrimAtPath(path)
        joint, drive = UsdPhysics.RevoluteJoint(prim), UsdPhysics.DriveAPI(prim, "angular")
        j = model.actuator_trnid[a, 0]
        assert model.joint(j).name == path
        limits = [joint.GetLowerLimitAttr().Get(), joint.GetUpperLimitAttr().Get()]
        assert model.jnt_limited[j] == np.isfinite(limits).all()
        if model.jnt_limited[j]:
            np.testing.assert_allclose(model.jnt_range[j], np.radians(limits), rtol=1e-6)
        kp, kv = (drive.GetStiffnessAttr().Get() * 180 / math.pi, drive.GetDampingAttr().Get() * 180 / math.pi)
        assert model.actuator_gainprm[a, 0] == pytest.approx(kp if kp > 0 else kv, rel=1e-6)
        np.testing.assert_allclose(model.actuator_biasprm[a, :3], [0.0, -kp, -kv], rtol=1e-6)
        limit = drive.GetMaxForceAttr().Get()
        assert model.jnt_actfrclimited[j] and not model.actuator_forcelimited[a]
        np.testing.assert_allclose(model.jnt_actfrcrange[j], [-limit, limit])
    arm = np.arange(model.nu) % 9 < 7  # each arm module: 7 limb joints, then 2 wheels
    assert (model.actuator_biasprm[arm, 1] < 0).all() and (model.actuator_biasprm[~arm, 1] == 0).all()


def test_collision_shapes_are_the_stages_and_never_meet_each_other(built):
    morphology, model = built
    shapes = [p for p in morphology.stage.Traverse() if p.HasAPI(UsdPhysics.CollisionAPI)]
    robot = [g for g in range(model.ngeom) if model.geom_bodyid[g] != 0]
    assert sorted(model.geom(g).name for g in robot) == sorted(str(p.GetPath()) for p in shapes)
    kinds = {
        "Cube": mujoco.mjtGeom.mjGEOM_BOX,
        "Cylinder": mujoco.mjtGeom.mjGEOM_CYLINDER,
        "Capsule": mujoco.mjtGeom.mjGEOM_CAPSULE,
        "Sphere": mujoco.mjtGeom.mjGEOM_SPHERE,
    }
    for prim in shapes:
        assert model.geom_type[model.geom(str(prim.GetPath())).id] == kinds[prim.GetTypeName()]
    contype, conaffinity = model.geom_contype[robot], model.geom_conaffinity[robot]
    assert not (contype[:, None] & conaffinity[None, :]).any()  # no robot-robot pair can collide


def _ground_height(model: mujoco.MjModel, x: float, y: float) -> float:
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    geomid = np.zeros(1, dtype=np.int32)
    distance = mujoco.mj_ray(model, data, np.array([x, y, 5.0]), np.array([0.0, 0.0, -1.0]), None, True, -1, geomid)
    assert model.geom(geomid[0]).name == "terrain"
    return 5.0 - distance


def test_wave_terrain_follows_the_formula_and_env_origins_lie_on_it():
    terrain = TerrainSpec(Wave(amplitude=0.08, wavelength=3.0), env_spacing=6.0)
    morphology = PRESETS["minimal"]
    model, _ = build_model(morphology, SceneSpec([morphology], num_worlds=4, terrain=terrain))
    rng = np.random.default_rng(0)
    # linear interpolation between samples a wavelength/16 apart is off by at most a(kh)²/8 ≈ 1.6 mm
    tolerance = terrain.ground.amplitude * (2 * math.pi / Wave.SAMPLES_PER_WAVELENGTH) ** 2 / 8 * 2
    for x, y in rng.uniform(-6.0, 6.0, size=(20, 2)):
        assert _ground_height(model, x, y) == pytest.approx(float(terrain.height(x, y)), abs=tolerance)
    for x, y, z in env_origins(terrain, 4):
        assert _ground_height(model, x, y) == pytest.approx(z, abs=tolerance)


def test_flat_terrain_is_the_plane_z_0():
    morphology = PRESETS["minimal"]
    model, _ = build_model(morphology, SceneSpec([morphology], num_worlds=9))
    assert _ground_height(model, 3.3, -7.1) == pytest.approx(0.0, abs=1e-9)
    np.testing.assert_allclose(env_origins(TerrainSpec(), 9)[:, 2], 0.0)
