"""MultiMorphEnv on the real Newton backend (CPU): Table I sizes, module-order permutation of tokens
and of action routing, resets of only the finished envs, non-finite states, episode statistics,
and a scripted wheel controller against the tracking reward.

One scene (2 worlds, each holding Minimal, Dragon and Tricycle) serves the whole module; every
test starts with ``env.reset()``, which puts every env of the scene back to its standing state.
"""

from __future__ import annotations

import math

import pytest
import torch

from m2oe.backends import SceneSpec, load
from m2oe.backends.readings import yaw_from_quat
from m2oe.core.task.config import ActionsConfig, CommandsConfig, ResetsConfig, TaskConfig, TerminationsConfig
from m2oe.core.task.env import MultiMorphEnv
from m2oe.core.task.terminations import fallen
from m2oe.core.task.terms import TerminationTerm
from m2oe.morph import DRAGON, MINIMAL, TRICYCLE
from m2oe.morph.arm import ARM as ARM_SPEC

pytestmark = [pytest.mark.slow, pytest.mark.sim]

N = 2  # envs per morphology
DETERMINISTIC = ResetsConfig(
    yaw_range=(0.0, 0.0),
    joint_pos_noise=0.0,
    random_initial_episode_length=False,
    root_lin_vel_noise=(0.0,) * 3,
    root_ang_vel_noise=(0.0,) * 3,
)


@pytest.fixture(scope="module")
def scene():
    torch.set_num_threads(1)
    built = load("newton").build(SceneSpec([MINIMAL, DRAGON, TRICYCLE], num_worlds=N))
    yield built
    built.close()


def zeros(env: MultiMorphEnv) -> torch.Tensor:
    return torch.zeros(env.num_robots, env.max_modules, env.module_action_dim)


def test_interface_and_flattened_observation_sizes_are_table_i(scene) -> None:
    env = MultiMorphEnv(scene)
    obs = env.reset()
    assert env.morph_names == ["minimal", "dragon", "tricycle"]
    assert env.morph_ids.tolist() == [0, 0, 1, 1, 2, 2]
    dims = (env.num_robots, env.max_modules, env.module_obs_dim, env.general_obs_dim, env.module_action_dim)
    assert dims == (6, 3, 33, 12, 9)
    assert obs.tokens.shape == (6, 3, 33) and obs.general.shape == (6, 12) and obs.mask.shape == (6, 3)
    assert obs.critic is None
    for e in range(env.num_robots):
        flat = torch.cat([obs.general[e], obs.tokens[e][obs.mask[e]].flatten()])
        assert flat.numel() == {0: 45, 1: 78, 2: 111}[int(env.morph_ids[e])]
        assert int(obs.mask[e].sum()) * env.module_action_dim == {0: 9, 1: 18, 2: 27}[int(env.morph_ids[e])]
    assert torch.isfinite(obs.tokens).all() and torch.isfinite(obs.general).all()
    assert (obs.tokens[~obs.mask] == 0).all()
    obs, rewards, dones, extras = env.step(zeros(env))
    assert rewards.shape == (6,) and dones.dtype == torch.bool and extras["time_outs"].shape == (6,)
    privileged = MultiMorphEnv(scene, TaskConfig(observations={"privileged_critic": True})).reset()
    assert privileged.critic.shape == (6, 13)


def test_tokens_and_actions_follow_the_module_order(scene, monkeypatch) -> None:
    actions_cfg = ActionsConfig(limit_targets=False)  # routing only; the limits have their own test
    env = MultiMorphEnv(scene, TaskConfig(resets=DETERMINISTIC, actions=actions_cfg))
    env.reset()
    env.module_order[2:] = torch.tensor([[1, 0, 2], [0, 1, 2], [2, 0, 1], [1, 2, 0]])  # Dragon, Tricycle rows
    received = spy_targets(scene, monkeypatch)
    rank = torch.arange(1.0, 4.0).view(1, 3, 1)  # token k carries k + 1
    actions = torch.cat([0.1 * rank.expand(6, 3, 7), 0.2 * rank.expand(6, 3, 2)], dim=-1).contiguous()
    obs, *_ = env.step(actions)

    for e in range(env.num_robots):
        g = scene.groups[int(env.morph_ids[e])]
        local, default = e % N, torch.as_tensor(g.morphology.default_joint_pos, dtype=torch.float32)
        for k in range(g.num_modules):
            m = int(env.module_order[e, k])
            target = received[g.morphology.name][local, m]
            torch.testing.assert_close(target[:7], default[m, :7] + actions_cfg.arm_scale * 0.1 * (k + 1))
            torch.testing.assert_close(target[7:], torch.full((2,), actions_cfg.wheel_scale * 0.2 * (k + 1)))
            token = obs.tokens[e, k]
            torch.testing.assert_close(token[:7], g.joint_pos[local, m, :7] - default[m, :7])
            torch.testing.assert_close(token[9:18], g.joint_vel[local, m])
            torch.testing.assert_close(token[18:21], g.module_base_pos_b[local, m])
            torch.testing.assert_close(token[21:24], g.ee_pos_b[local, m])
            torch.testing.assert_close(token[24:], actions[e, k])  # the last action, as the policy gave it


def test_module_order_is_redrawn_per_episode_with_padding_last(scene) -> None:
    env = MultiMorphEnv(scene)
    orders = []
    for _ in range(4):
        env.reset()
        orders.append(env.module_order.clone())
    orders = torch.stack(orders)  # [resets, E, M]
    assert (orders[:, :2] == torch.tensor([0, 1, 2])).all()  # Minimal: nothing to permute
    assert (orders[:, 2:4, 2] == 2).all()  # Dragon: the padding slot stays last
    tricycle = orders[:, 4:].reshape(-1, 3)
    assert (tricycle.sort(dim=1).values == torch.tensor([0, 1, 2])).all()
    assert len({tuple(row) for row in tricycle.tolist()}) > 1
    fixed = MultiMorphEnv(scene, TaskConfig(randomize_module_order=False))
    fixed.reset()
    assert (fixed.module_order == torch.arange(3)).all()


def test_resets_randomize_yaw_and_arm_joints_around_the_standing_pose(scene) -> None:
    env = MultiMorphEnv(scene)
    env.reset()
    yaws = torch.cat([yaw_from_quat(g.root_quat_w) for g in scene.groups])
    assert len({round(y, 3) for y in yaws.tolist()}) == env.num_robots
    for g in scene.groups:
        offset = g.joint_pos[..., :7] - torch.as_tensor(g.morphology.default_joint_pos[:, :7], dtype=torch.float32)
        assert 0 < offset.abs().max() <= env.cfg.resets.joint_pos_noise + 1e-5
        assert g.projected_gravity_b[:, 2].max() < -0.999  # turned about z only


def test_a_fall_terminates_and_resets_only_that_env(scene) -> None:
    env = MultiMorphEnv(scene, TaskConfig(resets=DETERMINISTIC))
    env.reset()
    for _ in range(3):
        env.step(zeros(env))
    dragon = scene.group("dragon")
    on_its_side = torch.tensor([[math.sin(math.pi / 4), 0.0, 0.0, math.cos(math.pi / 4)]])  # 90° about x
    dragon.reset(torch.tensor([1]), root_quat=on_its_side)  # env 3 of the batch
    before = {g.morphology.name: g.root_pos_w.clone() for g in scene.groups}

    obs, rewards, dones, extras = env.step(zeros(env))
    assert dones.tolist() == [False, False, False, True, False, False]
    finished = extras["finished"]
    assert torch.equal(finished["mask"], dones)
    assert finished["termination/fall"][3] == 1.0 and finished["termination/time_out"][3] == 0.0
    assert env.episode_length.tolist() == [4, 4, 4, 0, 4, 4]
    assert dragon.projected_gravity_b[1, 2] < -0.95  # standing again
    torch.testing.assert_close(obs.general[3, 9:], dragon.projected_gravity_b[1])
    for g in scene.groups:  # nobody else was moved back to the start
        others = [i for i in range(N) if not (g is dragon and i == 1)]
        torch.testing.assert_close(g.root_pos_w[others], before[g.morphology.name][others], atol=0.02, rtol=0)


def test_a_non_finite_world_is_reset_and_counted_without_poisoning_the_batch(scene) -> None:
    env = MultiMorphEnv(scene)
    env.reset()
    scene.group("dragon").reset(torch.tensor([1]), joint_vel=torch.full((1, 2, 9), float("inf")))
    actions = zeros(env)
    actions[0, 0, 0] = float("nan")  # a broken action is ignored, too
    obs, rewards, dones, extras = env.step(actions)
    assert extras["nonfinite_resets"] == 3  # world 1 holds env 1 of every morphology
    assert dones.tolist() == [False, True, False, True, False, True]
    finished = extras["finished"]
    assert finished["termination/nonfinite"][finished["mask"]].tolist() == [1.0, 1.0, 1.0]
    assert rewards[[1, 3, 5]].eq(0).all() and torch.isfinite(rewards).all()
    assert torch.isfinite(obs.tokens).all() and torch.isfinite(obs.general).all()
    obs, rewards, dones, extras = env.step(zeros(env))
    assert extras["nonfinite_resets"] == 0 and not dones.any() and torch.isfinite(rewards).all()


def test_time_outs_end_every_episode_with_consistent_statistics(scene) -> None:
    """Standing still under a standing command: the episode sums show the state terms at their best."""
    cfg = TaskConfig(
        commands=CommandsConfig(rel_standing_envs=1.0),
        terminations=TerminationsConfig(episode_length_s=0.2),
        resets=DETERMINISTIC,
    )
    env = MultiMorphEnv(scene, cfg)
    env.reset()
    total = torch.zeros(env.num_robots)
    for step in range(10):
        obs, rewards, dones, extras = env.step(zeros(env))
        total += rewards
        assert dones.all() == (step == 9)
    assert extras["time_outs"].all()
    finished = extras["finished"]
    assert finished["mask"].all() and finished["length"].eq(10).all()
    torch.testing.assert_close(finished["return"], total)
    terms = sum(v for k, v in finished.items() if k.startswith("reward/"))
    torch.testing.assert_close(terms, finished["return"])
    seconds = 10 * env.dt
    assert (finished["reward/initial_pose"] > 0.95 * 5.0 * seconds).all()  # the backend holds the standing pose
    assert (finished["reward/track_lin_vel_xy"] > 0.9 * 6.0 * seconds).all()
    assert (finished["reward/projected_gravity"] > -0.01 * seconds).all()
    assert (finished["lin_vel_mae"] < 0.1).all() and (finished["ang_vel_mae"] < 0.1).all()
    assert env.episode_length.eq(0).all()


def test_constant_wheel_speed_earns_more_tracking_reward_for_the_matching_command(scene) -> None:
    """Minimal's wheels turn about +y of its root, so positive spin rolls it along +x."""
    returns, speeds = {}, {}
    for vx in (0.5, -0.5):
        cfg = TaskConfig(commands=CommandsConfig(fixed_command=(vx, 0.0, 0.0)), resets=DETERMINISTIC)
        env = MultiMorphEnv(scene, cfg)
        env.reset()
        actions = zeros(env)
        actions[:N, 0, 7:] = 0.5 / MINIMAL.modules[0].wheel_radius / env.cfg.actions.wheel_scale  # rim speed 0.5 m/s
        total = torch.zeros(env.num_robots)
        for _ in range(40):
            obs, rewards, *_ = env.step(actions)
            total += rewards
        returns[vx], speeds[vx] = total[:N], obs.general[:N, 0]
    assert (speeds[0.5] > 0.25).all()  # it does drive forward
    assert (returns[0.5] > returns[-0.5] + 0.5).all()


def test_state_dict_restores_the_random_streams(scene) -> None:
    env = MultiMorphEnv(scene)
    env.reset()
    saved = env.state_dict()
    env.reset()
    order, command = env.module_order.clone(), env.commands.command.clone()
    env.load_state_dict(saved)
    env.reset()
    assert torch.equal(env.module_order, order) and torch.equal(env.commands.command, command)


def test_a_robot_on_its_side_reports_the_undesired_contact_its_reward_term_counts(scene) -> None:
    falls_never = TerminationTerm(fallen, params={"max_tilt": math.pi, "min_height_fraction": 0.0})
    never_ends = TerminationsConfig(terms={"fall": falls_never})  # and no base contact
    env = MultiMorphEnv(scene, TaskConfig(terminations=never_ends, resets=DETERMINISTIC))
    env.reset()
    on_its_side = torch.tensor([[math.sin(math.pi / 4), 0.0, 0.0, math.cos(math.pi / 4)]])
    scene.group("minimal").reset(torch.tensor([1]), root_quat=on_its_side)
    for _ in range(150):  # under lunar gravity it lands on its side within about 2 s
        env.step(zeros(env))
    assert scene.group("minimal").undesired_contact_force[1].max() > 1.0
    assert scene.group("minimal").undesired_contact_force[0].max() <= 1.0  # the standing one: only its feet touch


def test_broken_and_huge_actions_reach_the_backend_as_targets_within_the_drive_limits(scene, monkeypatch) -> None:
    env = MultiMorphEnv(scene, TaskConfig(resets=DETERMINISTIC))
    env.reset()
    received = spy_targets(scene, monkeypatch)
    actions = torch.full((env.num_robots, env.max_modules, env.module_action_dim), 1e38)
    actions[0] = float("nan")
    actions[1, :, 7] = -float("inf")
    _, _, _, extras = env.step(actions)
    assert extras["nonfinite_actions"][0] > 0 and extras["nonfinite_actions"][2] == 0
    # env 0's NaN actions became zeros, which ask for nothing beyond the limits; every other env did
    assert extras["limited_targets"][0] == 0 and (extras["limited_targets"][1:] > 0).all()
    check_targets_within_limits(scene, received, env.dt)


def test_a_zero_quaternion_at_reset_is_refused(scene) -> None:
    with pytest.raises(ValueError, match="zero or non-finite quaternion"):
        scene.group("minimal").reset(torch.tensor([0]), root_quat=torch.zeros(1, 4))


def spy_targets(scene, monkeypatch) -> dict[str, torch.Tensor]:
    """The targets each group receives, by morphology name."""
    received: dict[str, torch.Tensor] = {}
    for g in scene.groups:

        def spy(targets: torch.Tensor, name: str = g.morphology.name, send=g.set_targets) -> None:
            received[name] = targets.clone()
            send(targets)

        monkeypatch.setattr(g, "set_targets", spy)
    return received


def check_targets_within_limits(scene, received: dict[str, torch.Tensor], dt: float) -> None:
    """Finite targets, arm ones within their joint range and one control step's velocity limit of
    the standing pose (the last targets after the deterministic reset), wheels within ±5 rad/s."""
    spec = ARM_SPEC
    limit = torch.tensor([link.limit for link in spec.links])
    for g in scene.groups:
        t = received[g.morphology.name]
        default = torch.as_tensor(g.morphology.default_joint_pos, dtype=torch.float32)
        assert torch.isfinite(t).all()
        assert (t[..., :7].abs() <= limit + 1e-6).all()
        assert ((t[..., :7] - default[..., :7]).abs() <= spec.arm_velocity_limit * dt + 1e-5).all()
        assert (t[..., 7:].abs() <= spec.wheel_velocity_limit + 1e-6).all()
