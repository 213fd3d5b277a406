"""Sim-to-sim: the Newton backend (MuJoCo-Warp) and this one (MuJoCo C) simulate the same robots alike.

Both backends build the same three presets from the same USD stages, start from the same state and
get the same open-loop controls for 2 s, on flat ground and on the wave terrain: env 0 drives every module's wheels forward at 2 rad/s
(forward is the module's own +x, so Tricycle's reversed spoke spins the other way) while every
arm_joint1 swings ±0.2 rad at 0.5 Hz; env 1 holds its default pose.  The two are different
implementations (Warp kernels vs the C library, different collision pipelines, different contact
sets), so trajectories drift apart slowly.  Measured on the CPU (newton 1.8, mujoco 3.17), largest
gaps over the 2 s (root position / yaw / difference in distance travelled), flat and wave:

* Minimal 1.9 cm / 0.033 rad / 1.8 % of 0.88 m (its limb end drags on the ground, so friction
  decides); 2.1 mm / 0.006 rad / 0.3 % on the wave;
* Dragon 1.3 mm / 0.002 rad / 0.1 %; 3.4 mm / 0.002 rad / 0.1 %;
* Tricycle 3.6 mm / 0.001 rad / 0.2 %; 3.1 mm / 0.002 rad / 0.3 %;
* holding torques within 0.74 N·m of loads up to 97 N·m.

The tolerances are about three times the larger of each pair, and no tighter than 2 cm / 0.02 rad /
2 %.  Last, the locomotion task itself runs on both and must observe the same robots.  The two Newton scenes take ~60 s on two cores with a warm kernel cache.
"""

import math

import numpy as np
import pytest
import torch

from m2oe.backends import EARTH_GRAVITY, LUNAR_GRAVITY, SceneSpec, TerrainSpec, load
from m2oe.cli.train import build_env
from m2oe.core.task.config import ResetsConfig, TaskConfig
from m2oe.morph import DRAGON, MINIMAL, TRICYCLE
from m2oe.morph.rolling import wheel_directions

pytestmark = [pytest.mark.slow, pytest.mark.sim]

MORPHOLOGIES = (MINIMAL, DRAGON, TRICYCLE)
SECONDS = 2.0
WHEEL_SPEED, SWING, SWING_HZ = 2.0, 0.2, 0.5
WAVE_DROP = 0.1  # m: on the wave, robots start this far above their standing height and land first

# name: (root position gap (m), yaw gap (rad), travelled-distance gap (fraction)) over the 2 s run
TOLERANCE = {"minimal": (0.06, 0.10, 0.06), "dragon": (0.02, 0.02, 0.02), "tricycle": (0.02, 0.02, 0.02)}
STILL_TORQUE_TOL = 2.5  # N·m, holding the default pose (loads up to ~100 N·m)


def _forward_sign(morphology) -> torch.Tensor:
    """+1 or -1 per module: the sign along the root's +x in which a positive wheel speed rolls it."""
    return torch.tensor(np.sign(wheel_directions(morphology)[:, 7, 0]), dtype=torch.float32)


def _targets(morphology, t: float) -> torch.Tensor:
    """``[2, M, 9]``: env 0 drives and swings, env 1 holds still."""
    hold = torch.as_tensor(morphology.default_joint_pos, dtype=torch.float32)
    drive = hold.clone()
    drive[:, 0] += SWING * math.sin(2 * math.pi * SWING_HZ * t)
    drive[:, 7:] = WHEEL_SPEED * _forward_sign(morphology)[:, None]
    return torch.stack([drive, hold])


def _yaw(quat_xyzw: np.ndarray) -> np.ndarray:
    x, y, z, w = quat_xyzw[..., 0], quat_xyzw[..., 1], quat_xyzw[..., 2], quat_xyzw[..., 3]
    return np.arctan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))


def _run(backend: str, terrain: str) -> dict:
    # Earth gravity: the open-loop tolerances below were set on the six times larger wheel loads,
    # under which neither solver's contact slips at these wheel speeds
    spec = SceneSpec(list(MORPHOLOGIES), num_worlds=2, terrain=TerrainSpec(terrain), gravity=EARTH_GRAVITY)
    scene = load(backend).build(spec)
    if terrain == "wave":
        # The env origin sits on the wave but the wheels, a metre away, would start up to 6 cm
        # inside it, and how a solver resolves a deep initial overlap is no fair comparison.
        for g in scene.groups:
            lifted = torch.as_tensor(g.morphology.default_root_pos, dtype=torch.float32) + torch.tensor(
                [0, 0, WAVE_DROP]
            )
            g.reset(torch.arange(2), root_pos=lifted.repeat(2, 1))
    steps = round(SECONDS / scene.control_dt)
    traj = {m.name: [] for m in MORPHOLOGIES}
    for k in range(steps):
        for g in scene.groups:
            g.set_targets(_targets(g.morphology, k * scene.control_dt))
        scene.step()
        for g in scene.groups:
            traj[g.morphology.name].append(torch.cat([g.root_pos_w[0], g.root_quat_w[0]]).numpy().copy())
    result = {
        "traj": {n: np.array(v) for n, v in traj.items()},
        "still_torque": {g.morphology.name: g.joint_torque[1].clone() for g in scene.groups},
        "nonfinite": any(bool(g.nonfinite.any()) for g in scene.groups),
    }
    # Put env 1 into an unusual pose; both backends must place the module bodies alike.
    fk = {}
    for g in scene.groups:
        offsets = 0.05 * torch.arange(1, 10, dtype=torch.float32) * torch.tensor([1, -1, 1, -1, 1, -1, 1, 0, 0])
        q = torch.as_tensor(g.morphology.default_joint_pos, dtype=torch.float32) + offsets
        g.reset(torch.tensor([1]), joint_pos=q[None])
        fk[g.morphology.name] = (
            g.joint_pos[1].clone(),
            g.module_base_pos_b[1].clone(),
            g.ee_pos_b[1].clone(),
            g.body_pose_w[1].clone(),
        )
    result["fk"] = fk
    result["counts"] = _counts(backend, scene)
    scene.close()
    return result


def _counts(backend: str, scene) -> tuple[float, int, int]:
    """(total robot mass per env, revolute joints per env, velocity DoFs per env) from the simulator's own model."""
    if backend == "newton":
        import newton

        model, e = scene.model, scene.num_worlds
        revolute = int((model.joint_type.numpy() == int(newton.JointType.REVOLUTE)).sum())
        return float(model.body_mass.numpy().sum()) / e, revolute // e, model.joint_dof_count // e
    import mujoco

    models = [g.model for g in scene.groups]
    hinges = sum(int((m.jnt_type == mujoco.mjtJoint.mjJNT_HINGE).sum()) for m in models)
    return float(sum(m.body_mass.sum() for m in models)), hinges, sum(m.nv for m in models)


@pytest.fixture(scope="module")
def runs():
    return {name: _run(name, "flat") for name in ("newton", "mujoco")}


@pytest.fixture(scope="module")
def wave_runs():
    return {name: _run(name, "wave") for name in ("newton", "mujoco")}


def test_models_agree_on_mass_joints_and_dofs(runs):
    newton_counts, mujoco_counts = runs["newton"]["counts"], runs["mujoco"]["counts"]
    assert mujoco_counts[0] == pytest.approx(sum(m.total_mass for m in MORPHOLOGIES), rel=1e-6)
    assert newton_counts[0] == pytest.approx(mujoco_counts[0], rel=1e-6)
    assert (
        newton_counts[1:]
        == mujoco_counts[1:]
        == (sum(9 * m.num_modules for m in MORPHOLOGIES), sum(9 * m.num_modules + 6 for m in MORPHOLOGIES))
    )


@pytest.mark.parametrize("name", [m.name for m in MORPHOLOGIES])
def test_joint_order_and_forward_kinematics_agree(runs, name):
    (q_n, base_n, ee_n, pose_n), (q_m, base_m, ee_m, pose_m) = runs["newton"]["fk"][name], runs["mujoco"]["fk"][name]
    torch.testing.assert_close(q_m, q_n, atol=1e-5, rtol=0)
    torch.testing.assert_close(base_m, base_n, atol=1e-4, rtol=0)
    torch.testing.assert_close(ee_m, ee_n, atol=1e-4, rtol=0)
    # every body's pose (q and -q are one rotation)
    torch.testing.assert_close(pose_m[:, :3], pose_n[:, :3], atol=1e-4, rtol=0)
    sign = torch.sign((pose_m[:, 3:] * pose_n[:, 3:]).sum(-1, keepdim=True))
    torch.testing.assert_close(pose_m[:, 3:] * sign, pose_n[:, 3:], atol=1e-4, rtol=0)


@pytest.mark.parametrize("terrain", ["flat", "wave"])
@pytest.mark.parametrize("name", [m.name for m in MORPHOLOGIES])
def test_open_loop_root_trajectories_agree_for_two_seconds(request, terrain, name):
    runs = request.getfixturevalue("runs" if terrain == "flat" else "wave_runs")
    assert not runs["newton"]["nonfinite"] and not runs["mujoco"]["nonfinite"]
    a, b = runs["newton"]["traj"][name], runs["mujoco"]["traj"][name]
    pos_tol, yaw_tol, travel_tol = TOLERANCE[name]
    gap = np.linalg.norm(a[:, :3] - b[:, :3], axis=1)
    yaw_gap = np.abs(np.angle(np.exp(1j * (_yaw(a[:, 3:]) - _yaw(b[:, 3:])))))
    travel = np.linalg.norm(a[-1, :2] - a[0, :2]), np.linalg.norm(b[-1, :2] - b[0, :2])
    print(
        f"{name} on {terrain}: max root gap {gap.max():.4f} m, max yaw gap {yaw_gap.max():.4f} rad, travel {travel[0]:.3f} / {travel[1]:.3f} m"
    )
    assert travel[0] > 0.5  # the run is a real drive, not a robot standing still
    assert gap.max() < pos_tol
    assert yaw_gap.max() < yaw_tol
    assert abs(travel[0] - travel[1]) < travel_tol * travel[0]


@pytest.mark.parametrize("name", [m.name for m in MORPHOLOGIES])
def test_holding_torques_agree(runs, name):
    a, b = runs["newton"]["still_torque"][name], runs["mujoco"]["still_torque"][name]
    print(f"{name}: max holding-torque gap {(a - b).abs().max():.2f} N·m of {a.abs().max():.1f}")
    torch.testing.assert_close(b, a, atol=STILL_TORQUE_TOL, rtol=0)


@pytest.fixture(scope="module")
def task_observations():
    """The locomotion task, unchanged, on both backends: observations at reset and after 0.5 s of
    zero actions (holding the standing pose), same seed, so the same reset noise and commands."""
    out = {}
    for backend in ("newton", "mujoco"):
        # The authored physics, no randomization (whose draws, alike on both, the plugin's
        # test_mujoco_randomization.py checks).  Arm offsets of 0.05 rad
        # instead of the training's 0.3: larger ones drop the robots onto their wheels in the first
        # 0.5 s, a phase of hard contacts where any two solvers part ways.
        task = TaskConfig(seed=0, randomization=None, resets=ResetsConfig(joint_pos_noise=0.05))
        env = build_env([m.name for m in MORPHOLOGIES], 2, backend, "cpu", task, LUNAR_GRAVITY)
        first = env.reset()
        zeros = torch.zeros(env.num_robots, env.max_modules, env.module_action_dim)
        for _ in range(25):
            obs, reward, _, _ = env.step(zeros)
        out[backend] = (first, obs, reward)
        env.close()
    return out


def test_the_task_sees_the_same_robots_on_both_backends(task_observations):
    """Measured: identical at reset (3e-6); after 0.5 s, module tokens within 0.013 and the general
    observation within 0.002 (the largest gaps were 0.086 / 0.066 in the first control step, while
    the robots settle onto their wheels)."""
    (first_n, obs_n, _), (first_m, obs_m, reward_m) = task_observations["newton"], task_observations["mujoco"]
    torch.testing.assert_close(first_m.tokens, first_n.tokens, atol=1e-4, rtol=0)
    torch.testing.assert_close(first_m.general, first_n.general, atol=1e-4, rtol=0)
    assert torch.isfinite(obs_m.tokens).all() and torch.isfinite(reward_m).all()
    torch.testing.assert_close(obs_m.tokens, obs_n.tokens, atol=0.04, rtol=0)
    torch.testing.assert_close(obs_m.general, obs_n.general, atol=0.01, rtol=0)
