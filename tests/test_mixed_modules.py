"""A run that mixes module types: the HERO ``arm`` (9 joints), carts of ``wheel`` modules (2) and
``limb``s (7), padded to 9 joint slots with a 3-way type one-hot in every token.  On both
backends a cart of two wheel modules carrying a limb stands still under zero action, the joint
slots a module lacks never reach the simulator or the observations, and every policy kind trains
2 iterations and saves a checkpoint that records its module types."""

from __future__ import annotations

import pytest
import torch

from m2oe.backends import LUNAR_GRAVITY, SceneSpec, load
from m2oe.cli.train import build_env
from m2oe.core.eval.inference import load_trained_policy
from m2oe.core.learn.config import PPOConfig, RunnerConfig
from m2oe.core.learn.policies import policy_config
from m2oe.core.learn.runner import Runner
from m2oe.core.task.config import TaskConfig
from m2oe.core.task.layout import TokenLayout
from m2oe.morph import morphology_from_string

pytestmark = [pytest.mark.slow, pytest.mark.sim]

MORPHS = ["minimal", "wheel,wheel,limb:cart", "limb,wheel:cart"]
BACKENDS = ["newton", "mujoco"]
STAND_STEPS = 100  # 2 s at 50 Hz


@pytest.fixture(scope="module", params=BACKENDS)
def env(request):
    torch.set_num_threads(1)
    env = build_env(MORPHS, 2, request.param, "cpu", TaskConfig(seed=1), LUNAR_GRAVITY)
    yield env
    env.close()


@pytest.mark.parametrize("backend", BACKENDS)
def test_a_cart_carrying_a_limb_stands_still_under_zero_action(backend: str) -> None:
    cart = morphology_from_string("wheel,wheel,limb:cart")
    scene = load(backend).build(SceneSpec([cart], num_worlds=1))
    try:
        (group,) = scene.groups
        limb, _ = group.joint_masks()
        targets = torch.zeros(1, 3, group.num_joints)
        targets[0][torch.as_tensor(limb)] = torch.as_tensor(cart.default_joint_pos, dtype=torch.float32)[
            torch.as_tensor(limb)
        ]
        group.set_targets(targets)
        start = group.root_pos_w.clone()
        for _ in range(STAND_STEPS):
            scene.step()
        drift = torch.linalg.vector_norm(group.root_pos_w - start).item()
        assert drift < 0.02, f"{backend}: the cart moved {drift:.3f} m in 2 s"
        assert group.projected_gravity_b[0, 2].item() < -0.999  # level
        assert group.joint_pos.shape == (1, 3, 7) and (group.joint_pos[0, :2, 2:] == 0).all()  # wheel modules: 2 of 7
    finally:
        scene.close()


def _padding(env) -> torch.Tensor:
    """``[E, M, J]`` in token order: the joint slots no module has."""
    return ~env.morph.joint_mask.gather(1, env.module_order.unsqueeze(-1).expand(-1, -1, env.num_joints))


def test_tokens_carry_the_module_type_and_padding_stays_out(env) -> None:
    assert env.layout == TokenLayout(("arm", "wheel", "limb"), 9) and env.module_obs_dim == 3 * 9 + 6 + 3
    obs = env.reset()
    assert torch.equal(obs.tokens[..., 33:].sum(-1), obs.mask.float())  # one type per real module
    padding = _padding(env)
    actions = 5.0 * padding  # only the slots that no module has (a wheel module's 7, a limb's 2)
    assert padding[obs.mask].any() and (env._route(actions) == 0).all()  # never reaches the drives
    obs, _, _, _ = env.step(actions)
    padding = _padding(env)
    for name, start in (("joint_pos", 0), ("joint_vel", 9), ("last_action", 24)):
        assert (obs.tokens[..., start : start + 9][padding] == 0).all(), name


@pytest.mark.parametrize("kind", ["m2oe", "transformer", "jointmlp"])
def test_every_policy_kind_trains_on_mixed_module_types(env, kind: str, tmp_path) -> None:
    torch.manual_seed(0)
    runner = Runner(
        env,
        policy_config(kind, init_noise_std=0.3),
        PPOConfig(num_learning_epochs=1),
        RunnerConfig(max_iterations=2, num_steps_per_env=8, seed=0),
        tmp_path,
    )
    rows = [runner.iterate() for _ in range(2)]
    assert all(torch.isfinite(torch.tensor(v)).all() for row in rows for v in row.values() if isinstance(v, float))
    runner.save(tmp_path / "model_000002.pt")
    trained = load_trained_policy(tmp_path / "model_000002.pt")
    assert trained.layout == env.layout
    obs = env.reset()
    action = trained.act(obs).mean
    assert action.shape == (env.num_robots, env.max_modules, 9) and torch.isfinite(action).all()
