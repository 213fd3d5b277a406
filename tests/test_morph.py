"""compose(): layouts as Table I states them, stages that are well-formed trees standing on the
ground, the asset reproduced by its generator, and clear errors for bad input."""

import subprocess
import sys

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from pxr import Usd, UsdGeom, UsdPhysics

from m2oe.core.task.observations import obs_dim
from m2oe.morph import DRAGON, MAX_MODULES, MINIMAL, PRESETS, TRICYCLE, compose, morphology_from_string
from m2oe.morph.arm import BUILDERS, JOINT_NAMES, asset_path, asset_text

pytestmark = pytest.mark.subprocess


def _world(stage, path):
    return UsdGeom.Xformable(stage.GetPrimAtPath(path)).ComputeLocalToWorldTransform(Usd.TimeCode.Default())


def check_stage(m):
    """What every composed stage must satisfy: one articulation root, a tree of UsdPhysics joints
    reaching every body from the root, module prims that reference the asset, wheels resting on
    the ground and nothing below it."""
    stage = m.stage
    roots = [p for p in stage.Traverse() if p.HasAPI(UsdPhysics.ArticulationRootAPI)]
    assert [str(p.GetPath()) for p in roots] == [m.root_prim]
    bodies = {str(p.GetPath()) for p in stage.Traverse() if p.HasAPI(UsdPhysics.RigidBodyAPI)}
    assert bodies == set(m.body_paths)
    assert len(m.body_paths) == 10 * m.num_modules + (m.hub_body is not None)
    joints = [UsdPhysics.Joint(p) for p in stage.Traverse() if p.IsA(UsdPhysics.Joint)]
    children = [str(j.GetBody1Rel().GetTargets()[0]) for j in joints]
    assert len(children) == len(set(children)) == len(bodies) - 1  # a tree: one parent per body but the root
    assert m.root_body not in children
    revolute = [j for j in joints if j.GetPrim().IsA(UsdPhysics.RevoluteJoint)]
    assert len(revolute) == 9 * m.num_modules
    assert [str(p) for p in m.joint_paths] == [f"{mod.prim_path}/joints/{n}" for mod in m.modules for n in JOINT_NAMES]
    for module in m.modules:
        prim = stage.GetPrimAtPath(module.prim_path)
        assert prim.HasAuthoredReferences()
        for wheel in module.wheel_bodies:
            assert _world(stage, wheel).ExtractTranslation()[2] == pytest.approx(module.wheel_radius, abs=1e-6)
    for body in bodies:
        assert _world(stage, body).ExtractTranslation()[2] > -1e-6
    assert obs_dim(m) == 12 + 33 * m.num_modules and m.action_dim == 9 * m.num_modules
    assert m.default_joint_pos.shape == (m.num_modules, 9)
    assert np.isfinite(m.default_joint_pos).all()


@pytest.mark.parametrize("m, modules, obs, act", [(MINIMAL, 1, 45, 9), (DRAGON, 2, 78, 18), (TRICYCLE, 3, 111, 27)])
def test_presets_match_table_one(m, modules, obs, act):
    assert (m.num_modules, obs_dim(m), m.action_dim) == (modules, obs, act)
    check_stage(m)


def test_presets_equal_their_module_lists():
    for name, m in PRESETS.items():
        again = compose(["arm"] * m.num_modules)
        assert again.name == name
        assert again.topology == m.topology == {"minimal": "single", "dragon": "chain", "tricycle": "star"}[name]
        assert again.joint_paths == m.joint_paths and again.body_paths == m.body_paths
        np.testing.assert_array_equal(again.default_joint_pos, m.default_joint_pos)


def test_layout_names_each_modules_parts():
    module = TRICYCLE.modules[1]
    assert module.base_body == "/Tricycle/module_1/wheel_body"
    assert module.ee_body == "/Tricycle/module_1/link7"
    assert TRICYCLE.root_body == TRICYCLE.hub_body == "/Tricycle/hub"
    assert DRAGON.root_body == "/Dragon/module_0/wheel_body"
    assert set(MINIMAL.foot_bodies) == {
        "/Minimal/module_0/wheel_left",
        "/Minimal/module_0/wheel_right",
        "/Minimal/module_0/link7",
    }
    assert "/Tricycle/hub" in TRICYCLE.undesired_contact_bodies
    assert not set(TRICYCLE.foot_bodies) & set(TRICYCLE.undesired_contact_bodies)


def test_star_spreads_limbs_at_equal_angles_around_the_hub():
    hub = np.array(_world(TRICYCLE.stage, TRICYCLE.hub_body).ExtractTranslation())
    angles = []
    for module in TRICYCLE.modules:
        p = np.array(_world(TRICYCLE.stage, module.base_body).ExtractTranslation()) - hub
        angles.append(np.degrees(np.arctan2(p[1], p[0])) % 360)
    np.testing.assert_allclose(angles, [0, 120, 240], atol=1e-4)
    # the hub's radius: each limb end sits 0.2 m from the hub's axis
    for module in TRICYCLE.modules:
        end = _world(TRICYCLE.stage, f"{module.ee_body}/limb_end").ExtractTranslation()
        assert np.hypot(end[0] - hub[0], end[1] - hub[1]) == pytest.approx(0.2, abs=1e-5)


def test_chain_docks_each_limb_end_on_the_module_ahead():
    for ahead, follower in zip(DRAGON.modules[:-1], DRAGON.modules[1:]):
        port = _world(DRAGON.stage, f"{ahead.base_body}/out_port").ExtractTranslation()
        end = _world(DRAGON.stage, f"{follower.ee_body}/limb_end").ExtractTranslation()
        np.testing.assert_allclose(np.array(port), np.array(end), atol=1e-6)


@pytest.mark.parametrize("count, topology", [(4, None), (5, None), (4, "chain"), (5, "chain"), (2, "star")])
def test_more_modules_compose(count, topology):
    m = compose(["arm"] * count, topology)
    assert m.num_modules == count and m.topology == (topology or "star")
    check_stage(m)


def test_save_writes_a_stage_that_reopens(tmp_path):
    path = TRICYCLE.save(tmp_path / "tricycle.usda")
    stage = Usd.Stage.Open(str(path))
    bodies = {str(p.GetPath()) for p in stage.Traverse() if p.HasAPI(UsdPhysics.RigidBodyAPI)}
    assert bodies == set(TRICYCLE.body_paths)
    assert "@./tricycle_assets/arm.usda@" in path.read_text()  # modules stay references, to the asset's copy


@pytest.mark.parametrize("name", sorted(BUILDERS))
def test_asset_file_is_what_the_generator_writes(name):
    assert asset_path(name).read_text() == asset_text(name)


@pytest.mark.parametrize(
    "names, topology, fragment",
    [
        (["arm", "leg"], None, "'leg'"),
        (["leg"], None, "known module types: ['arm', 'limb', 'wheel']"),
        ([], None, "empty"),
        (["arm"] * 9, None, "at most 8"),
        (["arm", "arm"], "ring", "'ring'"),
        (["arm", "arm"], "single", "'single' needs exactly 1 module, got 2"),
        (["arm"], "chain", "'chain' needs at least 2 modules, got 1"),
        ("arm", None, "list of module type names"),
    ],
)
def test_bad_input_names_the_value(names, topology, fragment):
    with pytest.raises(ValueError) as err:
        compose(names, topology)
    assert fragment in str(err.value)


def test_bad_morphology_string():
    with pytest.raises(ValueError, match="neither a preset"):
        morphology_from_string("arm,,arm")
    assert morphology_from_string("arm,arm,arm,arm:chain").topology == "chain"
    assert morphology_from_string("dragon") is DRAGON


@settings(max_examples=25, deadline=None)
@given(
    names=st.lists(st.sampled_from(["arm", "arm", "arm", "wheel", ""]), max_size=MAX_MODULES + 2),
    topology=st.sampled_from([None, "single", "chain", "star", "tree"]),
)
def test_every_input_composes_or_is_refused_clearly(names, topology):
    try:
        m = compose(names, topology)
    except ValueError as err:
        message = str(err)
        bad_name = next((n for n in names if n != "arm"), None)
        assert (
            (not names and "empty" in message)
            or (len(names) > MAX_MODULES and "at most" in message)
            or (bad_name is not None and repr(bad_name) in message)
            or (topology is not None and repr(topology) in message)
        )
        return
    assert all(n == "arm" for n in names) and 1 <= len(names) <= MAX_MODULES
    check_stage(m)


@pytest.mark.slow
def test_cli_writes_a_stage_and_lists(tmp_path):
    out = tmp_path / "t.usda"
    run = subprocess.run(
        [sys.executable, "-m", "m2oe.cli", "compose", "arm", "arm", "arm", "-o", str(out)],
        capture_output=True,
        text=True,
    )
    assert run.returncode == 0, run.stderr
    assert Usd.Stage.Open(str(out)).GetPrimAtPath("/Tricycle/hub").IsValid()
    listing = subprocess.run([sys.executable, "-m", "m2oe.cli", "compose", "--list"], capture_output=True, text=True)
    assert "tricycle" in listing.stdout and "arm" in listing.stdout
    bad = subprocess.run([sys.executable, "-m", "m2oe.cli", "compose", "arm", "leg"], capture_output=True, text=True)
    assert bad.returncode == 2 and "'leg'" in bad.stderr
