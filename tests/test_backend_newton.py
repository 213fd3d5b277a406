"""The Newton backend on the CPU: three presets per world on layered terrain.

The scenes are session fixtures (``conftest.py``); every test starts by resetting all envs, so the
tests do not depend on each other's order.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from m2oe.backends.newton.solver import make_solver
from m2oe.backends.readings import quat_rotate_inverse

pytestmark = [pytest.mark.slow, pytest.mark.sim]

WHEEL_SPEED = 4.0  # rad/s: about 1 m/s on 0.25 m wheels
DRIVE_STEPS = 100  # 2 s of control at 50 Hz
MIN_DRIVE_DISTANCE = 0.6  # m in 2 s; rolling without slip gives 2 m (the tricycle sags when reversing, more
# under Earth gravity with the original's 800 N·m/rad arm drives, built for lunar gravity: 0.65 m measured)


def reset_all(scene) -> None:
    ids = torch.arange(scene.num_worlds)
    for g in scene.groups:
        g.reset(ids)


def hold(group, wheel_speed: float = 0.0) -> torch.Tensor:
    """Targets: default arm pose, both wheels at ``wheel_speed``."""
    t = torch.zeros(group.num_worlds, group.num_modules, 9)
    t[..., :7] = torch.as_tensor(group.morphology.default_joint_pos[:, :7], dtype=torch.float32)
    t[..., 7:] = wheel_speed
    return t


def run(scene, steps: int, wheel_speed: float = 0.0) -> None:
    for g in scene.groups:
        g.set_targets(hold(g, wheel_speed))
    for _ in range(steps):
        scene.step()


def snapshot(group, env: int) -> dict[str, torch.Tensor]:
    names = [
        "joint_pos",
        "joint_vel",
        "joint_torque",
        "module_base_pos_b",
        "ee_pos_b",
        "body_pose_w",
        "root_pos_w",
        "root_quat_w",
        "root_lin_vel_w",
        "root_ang_vel_w",
        "projected_gravity_b",
        "undesired_contact_force",
    ]
    return {n: getattr(group, n)[env].clone() for n in names}


def test_counts_match_layouts(flat_scene, presets):
    scene = flat_scene
    e = scene.num_worlds
    assert [g.morphology.name for g in scene.groups] == [m.name for m in presets]
    assert scene.model.world_count == e
    assert scene.model.body_count == e * sum(len(m.body_paths) for m in presets)
    assert scene.model.joint_dof_count == e * sum(6 + 9 * m.num_modules for m in presets)
    for g, m in zip(scene.groups, presets):
        assert g.joint_pos.shape == (e, m.num_modules, 9)
        assert g.module_base_pos_b.shape == g.ee_pos_b.shape == (e, m.num_modules, 3)
        assert g.undesired_contact_force.shape == (e, len(m.undesired_contact_bodies))
        assert g.root_quat_w.shape == (e, 4) and g.nonfinite.shape == (e,)
        assert g.body_pose_w.shape == (e, len(m.body_paths), 7)
        root = m.body_paths.index(m.root_body)
        assert torch.equal(g.body_pose_w[:, root, :3], g.root_pos_w)
    # every layer is its own height; every env origin is on the grid of its layer
    z = scene.env_origins[:, :, 2]
    assert torch.allclose(z[1:] - z[:-1], torch.tensor(scene.spec.terrain.layer_spacing))
    assert torch.equal(scene.env_origins[0, :, :2], scene.env_origins[-1, :, :2])


def test_robots_stand_with_wheels_still(flat_scene):
    reset_all(flat_scene)
    run(flat_scene, 50)
    for g in flat_scene.groups:
        default = torch.as_tensor(g.morphology.default_root_pos, dtype=torch.float32)
        drift = torch.linalg.vector_norm(g.root_pos_w[:, :2] - default[:2], dim=1)
        assert drift.max() < 0.05, f"{g.morphology.name} drifted {drift.tolist()} m with wheels still"
        # 7 cm: under Earth gravity the original's 800 N·m/rad arm drives let the tricycle's hub sag 6.3 cm
        assert (g.root_pos_w[:, 2] - default[2]).abs().max() < 0.07, f"{g.morphology.name} sank or rose"
        assert g.projected_gravity_b[:, 2].max() < -0.98, f"{g.morphology.name} tipped"
        assert not g.nonfinite.any()
    flat_scene.check_overflow()
    assert not flat_scene.overflow_seen.any()


@pytest.mark.parametrize("direction", [1.0, -1.0])
def test_wheels_drive_forward_and_back(flat_scene, direction):
    reset_all(flat_scene)
    start = [(g.root_pos_w.clone(), g.root_quat_w.clone()) for g in flat_scene.groups]
    run(flat_scene, DRIVE_STEPS, direction * WHEEL_SPEED)
    for g, (p0, q0) in zip(flat_scene.groups, start):
        along = quat_rotate_inverse(q0, g.root_pos_w - p0)[:, 0]  # in the start root frame
        assert torch.all(direction * along > MIN_DRIVE_DISTANCE), f"{g.morphology.name} moved {along.tolist()} m"
    flat_scene.check_overflow()
    assert not flat_scene.overflow_seen.any()


def test_reset_restores_given_state_and_leaves_others(flat_scene):
    reset_all(flat_scene)
    run(flat_scene, 5, WHEEL_SPEED)
    gen = torch.Generator().manual_seed(0)
    for g in flat_scene.groups:
        others = snapshot(g, 1)
        m = g.num_modules
        root_pos = torch.tensor([[0.3, -0.2, float(g.morphology.default_root_pos[2]) + 0.05]])
        yaw = 0.7
        root_quat = torch.tensor([[0.0, 0.0, math.sin(yaw / 2), math.cos(yaw / 2)]])
        joint_pos = torch.as_tensor(g.morphology.default_joint_pos, dtype=torch.float32)[None] + 0.05 * torch.randn(
            1, m, 9, generator=gen
        )
        joint_vel = 0.1 * torch.randn(1, m, 9, generator=gen)
        g.reset(torch.tensor([0]), root_pos, root_quat, joint_pos, joint_vel)
        torch.testing.assert_close(g.root_pos_w[:1], root_pos, atol=1e-5, rtol=0)
        torch.testing.assert_close(g.root_quat_w[:1], root_quat, atol=1e-6, rtol=0)
        torch.testing.assert_close(g.joint_pos[:1], joint_pos, atol=1e-6, rtol=0)
        torch.testing.assert_close(g.joint_vel[:1], joint_vel, atol=1e-6, rtol=0)
        assert torch.all(g.root_lin_vel_w[0] == 0) and torch.all(g.root_ang_vel_w[0] == 0)
        for name, value in snapshot(g, 1).items():
            assert torch.equal(value, others[name]), f"{g.morphology.name}.{name} of env 1 changed on reset of env 0"


def test_scene_reset_by_mask_resets_exactly_the_masked_robots(flat_scene):
    """One call resets robots of several groups; rows outside the mask (a zero quaternion there)
    and padding modules (NaN there) are ignored, and every other robot keeps its state exactly."""
    scene = flat_scene
    reset_all(scene)
    run(scene, 5, WHEEL_SPEED)
    mask = torch.tensor([[True, False], [False, True], [False, False]])  # [groups, worlds]
    default = scene.default_state
    root_pos = default.root_pos + torch.tensor([0.3, -0.2, 0.05])
    root_quat = torch.zeros(3, 2, 4)
    root_quat[mask] = torch.tensor([0.0, 0.0, math.sin(0.35), math.cos(0.35)])
    joint_pos = default.joint_pos + 0.05
    joint_pos[0, :, 1:] = joint_pos[1, :, 2:] = float("nan")  # Minimal's and Dragon's padding
    before = [[snapshot(g, w) for w in range(2)] for g in scene.groups]
    scene.reset(mask, root_pos=root_pos, root_quat=root_quat, joint_pos=joint_pos)
    for k, g in enumerate(scene.groups):
        for w in range(2):
            if not mask[k, w]:
                assert all(torch.equal(v, before[k][w][n]) for n, v in snapshot(g, w).items()), (g.morphology.name, w)
                continue
            torch.testing.assert_close(g.root_pos_w[w], root_pos[k, w], atol=1e-5, rtol=0)
            torch.testing.assert_close(g.root_quat_w[w], root_quat[k, w], atol=1e-6, rtol=0)
            torch.testing.assert_close(g.joint_pos[w], joint_pos[k, w, : g.num_modules], atol=1e-6, rtol=0)
            assert g.joint_vel[w].abs().max() == 0 and g.root_lin_vel_w[w].abs().max() == 0
    with pytest.raises(
        ValueError, match=r"reset mask is torch.bool of shape \(2,\); expected torch.bool of shape \(3, 2\)"
    ):
        scene.reset(torch.ones(2, dtype=torch.bool))


def test_robot_never_meets_another_layer(flat_scene):
    """Drop the dragon (layer 1) onto layer 0, right onto the minimal robot: it must fall through both."""
    scene = flat_scene
    reset_all(scene)
    dragon = scene.group("dragon")
    layer_gap = scene.spec.terrain.layer_spacing
    start = torch.tensor([[0.0, 0.0, float(dragon.morphology.default_root_pos[2]) - layer_gap]] * scene.num_worlds)
    dragon.reset(torch.arange(scene.num_worlds), root_pos=start)

    terrain_layer = {s: k for k, s in enumerate(scene.terrain_shapes)}
    shape_group = scene.model.shape_collision_group.numpy()
    shape_body = scene.model.shape_body.numpy()
    for _ in range(25):
        scene.step()
        n = int(scene.contacts.rigid_contact_count.numpy()[0])
        pairs = np.stack(
            [scene.contacts.rigid_contact_shape0.numpy()[:n], scene.contacts.rigid_contact_shape1.numpy()[:n]], 1
        )
        for a, b in pairs:
            for terrain, robot in ((a, b), (b, a)):
                if terrain in terrain_layer and shape_body[robot] >= 0:
                    assert shape_group[robot] == shape_group[terrain], (
                        f"shape {robot} touched layer {terrain_layer[terrain]}"
                    )
            if shape_body[a] >= 0 and shape_body[b] >= 0:
                assert shape_group[a] == shape_group[b], f"robots of different layers touched: shapes {a}, {b}"
    fallen = start[:, 2] - dragon.root_pos_w[:, 2]
    assert torch.all(fallen > 1.0), f"dragon was held {fallen.tolist()} m below its drop height by a foreign layer"
    minimal = scene.group("minimal")
    assert minimal.projected_gravity_b[:, 2].max() < -0.98, "the minimal robot was hit"


def test_nonfinite_env_is_reported_and_reset_others_undisturbed(flat_scene):
    scene = flat_scene
    reset_all(scene)
    run(scene, 20, WHEEL_SPEED)
    reference = [g.root_pos_w[1].clone() for g in scene.groups]

    reset_all(scene)
    coord = scene.groups[1]._coords[3]
    scene._views.joint_q[0, coord] = float("nan")  # corrupt env 0 only
    run(scene, 20, WHEEL_SPEED)
    for g, ref in zip(scene.groups, reference):
        assert g.nonfinite.tolist() == [True, False]
        assert torch.all(g.joint_pos[0] == 0) and torch.all(g.root_pos_w[0] == 0)
        torch.testing.assert_close(g.root_pos_w[1], ref, atol=1e-5, rtol=0)
        assert all(torch.isfinite(getattr(g, n)).all() for n in ("joint_pos", "root_pos_w", "joint_torque"))

    for g in scene.groups:
        g.reset(torch.tensor([0]))
        assert not g.nonfinite.any()
    run(scene, 10)
    for g in scene.groups:
        assert not g.nonfinite.any()
        assert g.projected_gravity_b[0, 2] < -0.98


def test_undesired_contact_is_reported(flat_scene):
    """Drop every robot of env 0 upside down: limbs or hub hit the ground; env 1 stands on its wheels."""
    scene = flat_scene
    reset_all(scene)
    flip = torch.tensor([[1.0, 0.0, 0.0, 0.0]])  # 180 degrees about x
    for g in scene.groups:
        g.reset(torch.tensor([0]), root_pos=torch.tensor([[0.0, 0.0, 1.5]]), root_quat=flip)
    run(scene, 50)
    for g in scene.groups:
        assert g.undesired_contact_force[0].max() > 50.0, f"{g.morphology.name} upside down reports no contact"
        assert g.undesired_contact_force[1].max() == 0.0, f"{g.morphology.name} standing reports contact"


def test_use_mujoco_cpu_refused_for_several_envs(flat_scene):
    with pytest.raises(ValueError, match="use_mujoco_cpu=True simulates only world 0"):
        make_solver(flat_scene.model, flat_scene.num_worlds, {"use_mujoco_cpu": True})


def test_wave_terrain_changes_root_height(wave_scene):
    scene = wave_scene
    reset_all(scene)
    g = scene.groups[0]
    g.set_targets(hold(g, 0.0))
    for _ in range(25):  # robots start TerrainSpec.spawn_clearance above the wave: let them land
        scene.step()
    g.set_targets(hold(g, WHEEL_SPEED))
    heights, xs = [], []
    for _ in range(DRIVE_STEPS):
        scene.step()
        heights.append(g.root_pos_w[:, 2].clone())
        xs.append(g.root_pos_w[:, 0].clone())
    heights, xs = torch.stack(heights), torch.stack(xs)
    amplitude = scene.spec.terrain.ground.amplitude
    assert torch.all(xs[-1] > MIN_DRIVE_DISTANCE)
    assert torch.all(heights.max(0).values - heights.min(0).values > amplitude), "root height did not follow the wave"
    # the wheel axle rides the analytic surface: the root height tracks h(x) at the robot's position
    origin = scene.env_origins[0]
    surface = scene.terrain.spec.height((xs + origin[:, 0]).numpy(), origin[:, 1].numpy()[None, :])
    corr = np.corrcoef(heights[:, 0].numpy(), surface[:, 0])[0, 1]
    assert corr > 0.5, f"root height correlates {corr:.2f} with the terrain below it"
    scene.check_overflow()
    assert not scene.overflow_seen.any()


def test_randomization_draws_wheel_friction_and_base_mass_per_world(presets):
    from m2oe.backends import PhysicsRandomization, SceneSpec, load

    r = PhysicsRandomization(wheel_friction=(0.5, 0.7), base_mass_scale=(1.5, 2.0))
    scene = load("newton").build(SceneSpec(presets[:1], num_worlds=3, device="cpu", randomization=r, seed=1))
    plain = load("newton").build(SceneSpec(presets[:1], num_worlds=3, device="cpu"))
    try:
        morphology, model = presets[0], scene.model
        labels, shape_body = list(model.body_label), model.shape_body.numpy()
        per_world = len(labels) // 3
        root = labels.index(morphology.root_body)
        masses = model.body_mass.numpy()[[root + w * per_world for w in range(3)]]
        authored = plain.model.body_mass.numpy()[root]
        assert np.all((masses >= 1.5 * authored - 1e-4) & (masses <= 2.0 * authored + 1e-4))
        assert len(set(np.round(masses, 4))) == 3  # drawn per world
        wheel = labels.index(morphology.modules[0].wheel_bodies[0])
        mu = model.shape_material_mu.numpy()[np.isin(shape_body, [wheel + w * per_world for w in range(3)])]
        assert np.all((mu >= 0.5) & (mu <= 0.7)) and len(set(np.round(mu, 4))) == 3
        # the draws every backend makes for this seed (the MuJoCo plugin's tests check its own)
        friction, scale = r.draw(1, 3, presets[:1])[0]
        np.testing.assert_allclose(masses, scale * authored, rtol=1e-6)
        for w in range(3):
            on_wheel = shape_body == wheel + w * per_world
            np.testing.assert_allclose(model.shape_material_mu.numpy()[on_wheel], friction[w, 0], rtol=1e-6)
        mjw_mass = scene.solver.mjw_model.body_mass.numpy()  # [worlds, bodies]: the solver simulates them
        assert mjw_mass.shape[0] == 3 and not np.allclose(mjw_mass[0], mjw_mass[1])
    finally:
        scene.close()
        plain.close()
