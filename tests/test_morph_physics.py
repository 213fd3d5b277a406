"""The composed stages are physically right: Newton's own USD importer loads them with the
counts and masses the layout states, and on a ground plane under lunar gravity (the training
default) each preset stands for 5 s on the bodies its design says (wheels; Minimal also on its
limb end), its arm drives holding the pose with less torque than the real HERO's 36 N·m.

All three presets share one model (placed apart on one plane) so the solver compiles once.
"""

import newton
import numpy as np
import pytest
import warp as wp

from m2oe.backends.base import LUNAR_GRAVITY
from m2oe.morph import PRESETS
from m2oe.morph.arm import ARM_EFFORT_LIMIT_REAL, ARM_JOINTS

pytestmark = [pytest.mark.slow, pytest.mark.sim]

SPACING = 4.0
SECONDS, DT = 5.0, 0.005


def _set_default_pose(model: newton.Model, morphology, offset: np.ndarray, q: np.ndarray) -> None:
    labels = list(model.joint_label)
    q_start = model.joint_q_start.numpy()
    for module, angles in zip(morphology.modules, morphology.default_joint_pos):
        for path, angle in zip(module.joint_paths, angles):
            q[q_start[labels.index(path)]] = angle
    root_joint = model.body_label.index(morphology.root_body)
    free = [j for j in range(model.joint_count) if model.joint_child.numpy()[j] == root_joint][0]
    q[q_start[free] : q_start[free] + 3] = morphology.default_root_pos + offset


@pytest.fixture(scope="module")
def standing():
    """Simulate the three presets holding their default pose with wheels still."""
    builder = newton.ModelBuilder()
    newton.solvers.SolverMuJoCo.register_custom_attributes(builder)
    counts = {}
    for i, morphology in enumerate(PRESETS.values()):
        bodies, joints, dofs = builder.body_count, builder.joint_count, builder.joint_dof_count
        builder.add_usd(
            morphology.stage, xform=wp.transform((i * SPACING, 0, 0), wp.quat_identity()), enable_self_collisions=False
        )
        counts[morphology.name] = (
            builder.body_count - bodies,
            builder.joint_count - joints,
            builder.joint_dof_count - dofs,
        )
    builder.add_ground_plane()
    model = builder.finalize(device="cpu")
    model.set_gravity((0.0, 0.0, -LUNAR_GRAVITY))
    q = model.joint_q.numpy()
    for i, morphology in enumerate(PRESETS.values()):
        _set_default_pose(model, morphology, np.array([i * SPACING, 0, 0]), q)
    model.joint_q.assign(q)
    state, next_state = model.state(), model.state()
    newton.eval_fk(model, model.joint_q, model.joint_qd, state)
    control = model.control()
    control.joint_target_q.assign(model.joint_q)
    solver = newton.solvers.SolverMuJoCo(model, njmax=400, nconmax=200)
    start = state.body_q.numpy().copy()
    heights = []
    for step in range(int(SECONDS / DT)):
        solver.step(state, next_state, control, None, DT)
        state, next_state = next_state, state
        if step % 10 == 0:
            heights.append(state.body_q.numpy()[:, 2].copy())
    pipeline = newton.CollisionPipeline(model)
    contacts = pipeline.contacts()
    pipeline.collide(state, contacts)
    final = state.body_q.numpy()
    # the position drives' torque at rest: stiffness times the angle the load pushes each joint off target
    lag = control.joint_target_q.numpy() - state.joint_q.numpy()
    torque = {}
    for label, q0, d0 in zip(model.joint_label, model.joint_q_start.numpy(), model.joint_qd_start.numpy()):
        if label.rsplit("/", 1)[-1] in ARM_JOINTS:
            torque[label] = abs(model.joint_target_ke.numpy()[d0] * lag[q0])
    return model, counts, start, np.array(heights), final, _ground_contacts(model, contacts, final), torque


def _ground_contacts(model: newton.Model, contacts: newton.Contacts, body_q: np.ndarray) -> set[str]:
    """Bodies whose contact point with the ground plane is within 1 cm of it.

    The collision pipeline reports candidate pairs up to its detection gap (10 cm) away, so the
    contact point on the robot's surface (core point plus the radius offset, for capsules) is
    moved to the world frame and its height checked."""
    n = int(contacts.rigid_contact_count.numpy()[0])
    shape_body = model.shape_body.numpy()
    touching = set()
    for side, other in ((0, 1), (1, 0)):
        shapes = getattr(contacts, f"rigid_contact_shape{side}").numpy()[:n]
        others = getattr(contacts, f"rigid_contact_shape{other}").numpy()[:n]
        points = (
            getattr(contacts, f"rigid_contact_point{side}").numpy()[:n]
            + getattr(contacts, f"rigid_contact_offset{side}").numpy()[:n]
        )
        for shape, other_shape, point in zip(shapes, others, points):
            body = shape_body[shape]
            if body < 0 or shape_body[other_shape] >= 0:  # keep robot-versus-ground pairs only
                continue
            world = body_q[body, :3] + _rotate(body_q[body, 3:7], point)
            if world[2] < 0.01:
                touching.add(model.body_label[body])
    return touching


def _rotate(quat_xyzw: np.ndarray, v: np.ndarray) -> np.ndarray:
    u, w = quat_xyzw[:3], quat_xyzw[3]
    return v + 2 * np.cross(u, np.cross(u, v) + w * v)


@pytest.mark.parametrize("name", list(PRESETS))
def test_importer_counts_and_mass_match_layout(standing, name):
    model, counts, *_ = standing
    morphology = PRESETS[name]
    bodies, joints, dofs = counts[name]
    docks = 0 if morphology.topology == "single" else morphology.num_modules - (morphology.topology == "chain")
    assert bodies == len(morphology.body_paths)
    assert joints == 9 * morphology.num_modules + docks + 1  # + the floating base
    assert dofs == 9 * morphology.num_modules + 6
    mass = sum(model.body_mass.numpy()[model.body_label.index(b)] for b in morphology.body_paths)
    assert mass == pytest.approx(morphology.total_mass, rel=1e-5)
    assert morphology.total_mass == pytest.approx(44.0 * morphology.num_modules + (4.0 if morphology.hub_body else 0))


@pytest.mark.parametrize("name", list(PRESETS))
def test_preset_stands_for_five_seconds(standing, name):
    model, _, start, heights, final, *_ = standing
    morphology = PRESETS[name]
    root = model.body_label.index(morphology.root_body)
    assert np.isfinite(heights).all() and np.isfinite(final).all()
    # root height band: within 10 cm of the designed standing height the whole time (under lunar gravity
    # with the original's 800 N·m/rad arm drives the tricycle's hub settles about 9 cm in 5 s)
    assert np.abs(heights[:, root] - morphology.default_root_pos[2]).max() < 0.10
    # upright: the root's z axis stays within 10 degrees of vertical
    qx, qy, qz, qw = final[root, 3:7]
    assert 1 - 2 * (qx * qx + qy * qy) > np.cos(np.radians(10))
    # no sinking: wheels stay on the ground at their radius, no body goes below it
    for module in morphology.modules:
        for wheel in module.wheel_bodies:
            assert final[model.body_label.index(wheel), 2] == pytest.approx(module.wheel_radius, abs=0.01)
    bodies = [model.body_label.index(b) for b in morphology.body_paths]
    assert (heights[:, bodies] > -0.01).all()
    # it stood still: the root moved less than 10 cm horizontally
    assert np.linalg.norm(final[root, :2] - start[root, :2]) < 0.10


@pytest.mark.parametrize("name", list(PRESETS))
def test_contacts_are_where_the_design_says(standing, name):
    *_, touching, _ = standing  # bodies touching the ground
    morphology = PRESETS[name]
    mine = {b for b in touching if b.startswith(morphology.root_prim + "/")}
    assert mine <= set(morphology.foot_bodies), f"unexpected contacts on {sorted(mine - set(morphology.foot_bodies))}"
    wheels = {w for m in morphology.modules for w in m.wheel_bodies}
    assert wheels <= mine, f"wheels off the ground: {sorted(wheels - mine)}"
    if morphology.topology == "single":
        assert morphology.modules[0].ee_body in mine  # the tripod's third foot


@pytest.mark.parametrize("name", list(PRESETS))
def test_arm_drives_hold_the_pose_within_the_real_robots_limit_under_lunar_gravity(standing, name):
    *_, torque = standing
    morphology = PRESETS[name]
    mine = {k: v for k, v in torque.items() if k.startswith(morphology.root_prim + "/")}
    assert len(mine) == 7 * morphology.num_modules
    worst = max(mine, key=mine.get)
    print(f"{name}: largest holding torque {mine[worst]:.1f} N·m at {worst}")
    assert 0.5 < mine[worst] < ARM_EFFORT_LIMIT_REAL
