"""The MuJoCo scene fulfils the ``Scene``/``RobotGroup`` contract of ``m2oe.backends.base``."""

import math

import mujoco
import numpy as np
import pytest
import torch

from m2oe.backends.base import EARTH_GRAVITY, PhysicsRandomization, SceneSpec, TerrainSpec
from m2oe.morph import DRAGON, MINIMAL, TRICYCLE
from m2oe.terrains import Wave
from m2oe_mujoco import MujocoBackend
from m2oe_mujoco.scene import MujocoScene

pytestmark = pytest.mark.sim

E = 3

ARM, WHEELS = slice(0, 7), slice(7, 9)  # an arm module's limb joints and wheels


@pytest.fixture
def scene():
    # Earth gravity: the thresholds on speeds and contact forces below were set on its loads
    scene = MujocoBackend().build(SceneSpec([MINIMAL, DRAGON, TRICYCLE], num_worlds=E, gravity=EARTH_GRAVITY))
    yield scene
    scene.close()


def _readings(group) -> dict[str, torch.Tensor]:
    names = [
        "joint_pos",
        "joint_vel",
        "joint_torque",
        "module_base_pos_b",
        "ee_pos_b",
        "root_pos_w",
        "root_quat_w",
        "root_lin_vel_w",
        "root_ang_vel_w",
        "root_lin_vel_b",
        "root_ang_vel_b",
        "projected_gravity_b",
        "undesired_contact_force",
    ]
    return {n: getattr(group, n).clone() for n in names}


def test_tensors_have_the_contract_shapes_and_start_at_the_default_state(scene):
    for g in scene.groups:
        m, b = g.num_modules, len(g.morphology.undesired_contact_bodies)
        shapes = {
            "joint_pos": (E, m, 9),
            "joint_vel": (E, m, 9),
            "joint_torque": (E, m, 9),
            "module_base_pos_b": (E, m, 3),
            "ee_pos_b": (E, m, 3),
            "root_pos_w": (E, 3),
            "root_quat_w": (E, 4),
            "root_lin_vel_w": (E, 3),
            "root_ang_vel_w": (E, 3),
            "root_lin_vel_b": (E, 3),
            "root_ang_vel_b": (E, 3),
            "projected_gravity_b": (E, 3),
            "undesired_contact_force": (E, b),
        }
        readings = _readings(g)
        assert {n: tuple(t.shape) for n, t in readings.items()} == shapes
        assert all(t.device.type == "cpu" and t.dtype == torch.float32 for t in readings.values())
        assert g.nonfinite.shape == (E,) and g.nonfinite.dtype == torch.bool and not g.nonfinite.any()
        np.testing.assert_allclose(g.joint_pos, np.broadcast_to(g.morphology.default_joint_pos, (E, m, 9)), atol=1e-6)
        np.testing.assert_allclose(g.root_pos_w, np.broadcast_to(g.morphology.default_root_pos, (E, 3)), atol=1e-6)
        np.testing.assert_allclose(g.root_quat_w, np.broadcast_to([0, 0, 0, 1.0], (E, 4)), atol=1e-6)
        np.testing.assert_allclose(g.projected_gravity_b, np.broadcast_to([0, 0, -1.0], (E, 3)), atol=1e-6)
    assert scene.group("dragon") is scene.groups[1]
    with pytest.raises(KeyError, match="no morphology 'snake'"):
        scene.group("snake")


def test_robots_stand_and_wheels_follow_their_velocity_targets(scene):
    for g in scene.groups:
        targets = torch.as_tensor(g.morphology.default_joint_pos, dtype=torch.float32).repeat(E, 1, 1)
        targets[0, :, WHEELS] = 1.0
        g.set_targets(targets)
    for _ in range(50):  # 1 s
        scene.step()
    for g in scene.groups:
        assert not g.nonfinite.any()
        assert g.root_pos_w[:, 2].sub(g.morphology.default_root_pos[2]).abs().max() < 0.08
        assert (g.projected_gravity_b[:, 2] < -0.98).all()  # upright
        # damping-only drives: wheels that drag (Minimal's foot, Tricycle's opposed spokes) lag their target
        wheels = g.joint_vel[..., WHEELS]
        assert (wheels[0] > 0.3).all() and wheels[1:].abs().max() < 0.15
        # holding the pose against gravity loads the arm, within the drives' 150 N·m
        arm = g.joint_torque[..., ARM].abs()
        assert arm.max() > 5.0 and arm.max() <= 150.0 + 1e-3


def test_velocities_in_world_and_root_frames_agree(scene):
    g = scene.group("minimal")
    yaw = torch.tensor([0.0, 1.0, 2.5])
    quat = torch.stack([torch.zeros(E), torch.zeros(E), torch.sin(yaw / 2), torch.cos(yaw / 2)], dim=1)
    g.reset(torch.arange(E), root_quat=quat)
    g.set_targets(
        torch.cat(
            [
                torch.as_tensor(MINIMAL.default_joint_pos, dtype=torch.float32)[None, :, :7].repeat(E, 1, 1),
                torch.full((E, 1, 2), 3.0),
            ],
            dim=-1,
        )
    )
    for _ in range(20):
        scene.step()
    c, s = torch.cos(yaw), torch.sin(yaw)
    lin_w, lin_b = g.root_lin_vel_w, g.root_lin_vel_b
    # yaw-only orientation: the root frame is the world frame turned by yaw about z
    torch.testing.assert_close(lin_b[:, 0], c * lin_w[:, 0] + s * lin_w[:, 1], atol=0.02, rtol=0.05)
    torch.testing.assert_close(g.root_ang_vel_b[:, 2], g.root_ang_vel_w[:, 2], atol=0.02, rtol=0.05)
    assert (lin_b[:, 0] > 0.3).all()  # wheels forward drive the robot along its own +x


def test_reset_touches_only_the_given_envs_and_takes_the_given_state(scene):
    g = scene.group("dragon")
    g.set_targets(g.joint_pos.clone().index_fill_(2, torch.tensor([7, 8]), 2.0))
    for _ in range(10):
        scene.step()
    before = _readings(g)
    q = torch.as_tensor(DRAGON.default_joint_pos, dtype=torch.float32)[None] + 0.1
    pos = torch.tensor([[0.5, -0.5, 0.3]])
    g.reset(torch.tensor([1]), root_pos=pos, joint_pos=q)
    after = _readings(g)
    for name in before:
        torch.testing.assert_close(after[name][[0, 2]], before[name][[0, 2]])
    torch.testing.assert_close(after["root_pos_w"][1], pos[0])
    torch.testing.assert_close(after["joint_pos"][1], q[0])
    assert after["joint_vel"][1].abs().max() == 0 and after["root_lin_vel_w"][1].abs().max() == 0
    with pytest.raises(ValueError, match=r"joint_pos .* shape \(1, 9\); expected \(1, 2, 9\)"):
        g.reset(torch.tensor([0]), joint_pos=torch.zeros(1, 9))
    with pytest.raises(ValueError, match=r"env_ids must lie in \[0, 3\)"):
        g.reset(torch.tensor([3]))


def test_scene_reset_by_mask_resets_exactly_the_masked_robots(scene):
    """One call resets robots of several groups; rows outside the mask (a zero quaternion there)
    and padding modules (NaN there) are ignored, and every other robot keeps its state exactly."""
    for g in scene.groups:
        g.set_targets(g.joint_pos.clone().index_fill_(2, torch.tensor([7, 8]), 2.0))
    for _ in range(5):
        scene.step()
    mask = torch.tensor([[True, False, True], [False, True, False], [False, False, False]])  # [groups, worlds]
    default = scene.default_state
    root_pos = default.root_pos + torch.tensor([0.3, -0.2, 0.05])
    root_quat = torch.zeros(3, E, 4)
    root_quat[mask] = torch.tensor([0.0, 0.0, math.sin(0.35), math.cos(0.35)])
    joint_pos = default.joint_pos + 0.05
    joint_pos[0, :, 1:] = joint_pos[1, :, 2:] = float("nan")  # Minimal's and Dragon's padding
    before = [_readings(g) for g in scene.groups]
    scene.reset(mask, root_pos=root_pos, root_quat=root_quat, joint_pos=joint_pos)
    for k, g in enumerate(scene.groups):
        after, kept = _readings(g), ~mask[k]
        for name, value in after.items():
            assert torch.equal(value[kept], before[k][name][kept]), (g.morphology.name, name)
        torch.testing.assert_close(g.root_pos_w[mask[k]], root_pos[k, mask[k]])
        torch.testing.assert_close(g.root_quat_w[mask[k]], root_quat[k, mask[k]])
        torch.testing.assert_close(g.joint_pos[mask[k]], joint_pos[k, mask[k], : g.num_modules])
        assert (g.joint_vel[mask[k]] == 0).all() and (g.root_lin_vel_w[mask[k]] == 0).all()
    with pytest.raises(ValueError, match=r"reset joint_pos has shape \(3, 3, 9\); expected \(3, 3, 3, 9\)"):
        scene.reset(mask, joint_pos=torch.zeros(3, E, 9))


def test_a_nonfinite_env_reads_zeros_until_reset_and_spares_the_others(scene, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)  # MuJoCo logs its instability warning to ./MUJOCO_LOG.TXT
    g = scene.group("tricycle")
    bad_vel = torch.zeros(1, 3, 9)
    bad_vel[0, 0, 0] = math.nan
    g.reset(torch.tensor([2]), joint_vel=bad_vel)
    scene.step()
    assert g.nonfinite.tolist() == [False, False, True]
    for name, value in _readings(g).items():
        assert torch.isfinite(value).all(), name
        assert value[2].abs().max() == 0, name
    assert g.root_pos_w[0, 2] > 0.3
    g.reset(torch.tensor([2]))
    scene.step()
    assert not g.nonfinite.any() and g.root_pos_w[2, 2] > 0.3


def test_undesired_contact_force_is_the_net_of_mj_contact_force(scene):
    """Topple Minimal and put it back at rest where it fell: the sensor reading equals the sum of
    ``mj_contactForce`` over each undesired body's contacts, evaluated here at the same state."""
    g = scene.group("minimal")
    pitched = torch.tensor([[0.0, math.sin(math.pi / 4), 0.0, math.cos(math.pi / 4)]])  # 90 degrees about y
    g.reset(torch.tensor([0]), root_pos=torch.tensor([[0.0, 0.0, 0.6]]), root_quat=pitched)
    for _ in range(50):
        scene.step()
    g.reset(
        torch.tensor([0]),
        root_pos=g.root_pos_w[:1].clone(),
        root_quat=g.root_quat_w[:1].clone(),
        joint_pos=g.joint_pos[:1].clone(),
    )
    model, data = g.model, g.mjdata(0)
    net = {b: np.zeros(3) for b in MINIMAL.undesired_contact_bodies}
    force = np.zeros(6)
    for i in range(data.ncon):
        contact = data.contact[i]
        mujoco.mj_contactForce(model, data, i, force)
        world = contact.frame.reshape(3, 3).T @ force[:3]
        for side_sign, geom in ((-1.0, contact.geom[0]), (1.0, contact.geom[1])):
            body = model.body(model.geom_bodyid[geom]).name
            if body in net:
                net[body] += side_sign * world
    expected = torch.tensor([np.linalg.norm(net[b]) for b in MINIMAL.undesired_contact_bodies], dtype=torch.float32)
    assert expected.max() > 10.0  # the wheel-module body lies on the ground
    torch.testing.assert_close(g.undesired_contact_force[0], expected, rtol=1e-4, atol=1e-3)


def test_wave_terrain_scene_starts_each_env_on_its_patch():
    terrain = TerrainSpec(Wave(amplitude=0.08))
    scene = MujocoBackend().build(SceneSpec([MINIMAL], num_worlds=4, terrain=terrain))
    g = scene.groups[0]
    for _ in range(25):
        scene.step()
    assert not g.nonfinite.any()
    assert (g.root_pos_w[:, 2] - MINIMAL.default_root_pos[2]).abs().max() < 0.1
    assert g.origins.shape == (4, 3)
    scene.close()


@pytest.mark.parametrize(
    "change, message",
    [
        (dict(device="cuda:0"), "runs on the CPU only; got device 'cuda:0'"),
        (dict(solver={"warp_speed": 9}), "solver option 'warp_speed' is not a MuJoCo option"),
        (
            dict(solver={"integrator": "leapfrog"}),
            r"integrator='leapfrog' is unknown; expected one of \[.*'implicitfast'",
        ),
    ],
)
def test_what_cannot_be_honoured_is_refused_clearly(change, message):
    with pytest.raises(ValueError, match=message):
        MujocoBackend().build(SceneSpec([MINIMAL], **change))


def test_solver_options_reach_the_model():
    scene = MujocoBackend().build(SceneSpec([MINIMAL], dt=0.002, solver={"iterations": 7, "cone": "elliptic"}))
    model = scene.groups[0].model
    assert model.opt.timestep == 0.002 and model.opt.iterations == 7
    assert model.opt.cone == mujoco.mjtCone.mjCONE_ELLIPTIC
    assert model.opt.integrator == mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    with pytest.raises(ValueError, match=r"targets of 'minimal' have shape \(1, 9\); expected \(1, 1, 9\)"):
        scene.groups[0].set_targets(torch.zeros(1, 9))
    scene.close()


def test_a_saturated_drive_on_a_light_link_stays_physical(scene):
    """A 3 rad step on every arm joint saturates the 150 N·m drives; the wrist roll (0.0023 kg·m²)
    must then turn at about kp·error/kv (60 rad/s), not chatter and spin up."""
    g = scene.group("minimal")
    targets = g.joint_pos.clone()
    targets[..., :7] += 3.0
    targets[..., 7:] = 0.0
    g.set_targets(targets)
    fastest, strongest = 0.0, 0.0
    for _ in range(25):
        scene.step()
        fastest = max(fastest, float(g.joint_vel[..., :7].abs().max()))
        strongest = max(strongest, float(g.joint_torque[..., :7].abs().max()))
    assert fastest < 80.0
    assert 140.0 < strongest <= 150.0 + 1e-3


def test_results_do_not_depend_on_the_thread_count():
    """Every world is stepped alone, so 1 thread (the calling one) and 2 give the same physics to the
    last bit: the full float64 state and the sensors, randomized models (one per env) included."""
    finals = []
    for threads in (1, 2):
        spec = SceneSpec([MINIMAL, TRICYCLE], num_worlds=4, randomization=PhysicsRandomization(), threads=threads)
        scene = MujocoBackend().build(spec)
        start = scene.groups[0]._state.copy()
        generator = torch.Generator().manual_seed(0)
        for _ in range(10):
            for g in scene.groups:
                noise = 0.3 * torch.randn(4, g.num_modules, 9, generator=generator)
                g.set_targets(torch.as_tensor(g.morphology.default_joint_pos, dtype=torch.float32) + noise)
            scene.step()
        assert not np.isclose(scene.groups[0]._state, start).all()  # the robots moved
        finals.append([(g._state.copy(), g._sensordata.copy()) for g in scene.groups])
        scene.close()
    one, two = finals
    for (state_1, sensors_1), (state_2, sensors_2) in zip(one, two):
        assert np.array_equal(state_1, state_2)
        assert np.array_equal(sensors_1, sensors_2)


def test_the_scene_steps_on_the_threads_its_spec_names():
    assert MujocoScene(SceneSpec([MINIMAL], num_worlds=4, threads=1))._pool.nthread == 0  # the calling thread
    assert MujocoScene(SceneSpec([MINIMAL], num_worlds=4, threads=2))._pool.nthread == 2
    assert MujocoScene(SceneSpec([MINIMAL], num_worlds=2, threads=8))._pool.nthread == 2  # no more than worlds
    with pytest.raises(ValueError, match="threads must be a positive integer"):
        SceneSpec([MINIMAL], threads=0)


def test_the_task_keeps_broken_actions_and_quaternions_out_of_the_plugin(monkeypatch):
    """As on Newton: NaN, inf and huge actions reach the plugin as finite targets within the drive
    limits, and a zero quaternion at reset is refused."""
    from m2oe.core.task.config import TaskConfig
    from m2oe.core.task.env import MultiMorphEnv
    from m2oe.morph.arm import ARM as SPEC

    scene = MujocoBackend().build(SceneSpec([MINIMAL, TRICYCLE], num_worlds=2))
    env = MultiMorphEnv(scene, TaskConfig(randomization=None))
    env.reset()
    received = {}
    for g in scene.groups:

        def spy(targets: torch.Tensor, name: str = g.morphology.name, send=g.set_targets) -> None:
            received[name] = targets.clone()
            send(targets)

        monkeypatch.setattr(g, "set_targets", spy)
    actions = torch.full((env.num_robots, env.max_modules, 9), 1e38)
    actions[0], actions[3, :, 8] = float("nan"), -float("inf")
    env.step(actions)
    limit = torch.tensor([link.limit for link in SPEC.links])
    for t in received.values():
        assert torch.isfinite(t).all() and (t[..., ARM].abs() <= limit + 1e-6).all()
        assert (t[..., WHEELS].abs() <= SPEC.wheel_velocity_limit + 1e-6).all()
    with pytest.raises(ValueError, match="zero or non-finite quaternion"):
        scene.group("minimal").reset(torch.tensor([0]), root_quat=torch.zeros(1, 4))
    scene.close()
