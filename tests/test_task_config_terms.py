"""Rewards and terminations as named terms: Table II's terms give the rewards the earlier, fixed
implementation gave on recorded states, the default terminations its terminations; old config
layouts (committed runs, shipped policies) load to the same task; a user adds, changes and switches
off terms by config, including terms that read the scene's groups.

``fixtures/task_terms_table_ii.pt`` holds 10 TaskStates of a short MuJoCo-plugin rollout (every
other one with random undesired-contact forces) and what the code before terms became config
computed on them: each reward term's weighted value under the default and under an
all-parameters-changed config, and the terminations under the default and another config (every
config in the old layout)."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path
from types import SimpleNamespace

import pytest
import torch

from m2oe.cli import overrides
from m2oe.core.eval.inference import load_trained_policy
from m2oe.core.task import rewards as rw
from m2oe.core.task.config import TaskConfig
from m2oe.core.task.state import MorphologyBatch, RobotState, TaskState
from m2oe.core.task.terminations import compute_terminations
from m2oe.core.task.terms import RewardTerm
from m2oe.core.validation import from_fields

ROOT = Path(__file__).resolve().parents[1]
FIXTURE = torch.load(Path(__file__).parent / "fixtures" / "task_terms_table_ii.pt", weights_only=True)


def state(recorded: dict) -> TaskState:
    """A recorded state; its morphologies are of ``arm`` modules (7 limb joints, then 2 wheels),
    recorded before the batch named each joint's kind or held the wheels' directions."""
    fields = {k: v for k, v in recorded.items() if k not in ("robot", "morph")}
    morph = dict(recorded["morph"])
    real, slot = morph["mask"].unsqueeze(-1), torch.arange(morph["default_joint_pos"].shape[-1])
    morph.update(limb_joint=real & (slot < 7), wheel_joint=real & (slot >= 7), module_type=real[..., :0].float())
    morph.setdefault("wheel_direction", torch.zeros(*morph["default_joint_pos"].shape, 2))
    return TaskState(RobotState(**recorded["robot"]), MorphologyBatch(**morph), **fields)


STATES = [state(s) for s in FIXTURE["states"]]


def assert_rewards(cfg: TaskConfig, recorded: list[dict[str, torch.Tensor]]) -> None:
    for s, before in zip(STATES, recorded):
        after = rw.compute_rewards(s, cfg.rewards)
        assert list(after) == list(before)
        for name in before:
            torch.testing.assert_close(after[name], before[name], atol=1e-6, rtol=0)


def test_table_ii_terms_give_the_recorded_rewards() -> None:
    assert_rewards(TaskConfig(), FIXTURE["rewards"]["default"]["terms"])


def test_the_old_layout_maps_every_parameter_to_its_terms() -> None:
    old = FIXTURE["rewards"]["strict"]["config"]  # every parameter changed, two weights too
    assert set(old) == {"weights", *rw_legacy_fields()}
    cfg = TaskConfig(rewards=old)
    assert cfg.rewards["wheel_rolling"].params == {"mode": "table"}
    assert cfg.rewards["joint_power"].params == {"leg_joints": (0, 2, 4), "absolute": False}
    assert_rewards(cfg, FIXTURE["rewards"]["strict"]["terms"])
    with pytest.raises(ValueError, match=r"old rewards layout has no field\(s\) \['sigma'\]"):
        TaskConfig(rewards={**old, "sigma": 1.0})


def rw_legacy_fields() -> list[str]:
    from m2oe.core.task.legacy import OLD_REWARD_PARAMS

    return list(OLD_REWARD_PARAMS)


@pytest.mark.parametrize("name", ["default", "other"])
def test_termination_terms_give_the_recorded_terminations(name: str) -> None:
    recorded = FIXTURE["terminations"][name]
    terms = TaskConfig(terminations=recorded["config"]).terminations.terms  # the old flat layout
    if name == "other":
        assert not terms["base_contact"].enabled and terms["undesired_contact"].params == {"force": 0.5}
    length = torch.arange(6) * 3
    fired = 0
    for s, before in zip(STATES, recorded["values"]):
        after = compute_terminations(s, terms, length, 10).as_dict()
        assert list(after) == list(before)
        for reason, value in before.items():
            assert torch.equal(after[reason], value), reason
        fired += sum(int(v.sum()) for v in before.values())
    assert fired > 0


# The runs committed before the task and policy configs took today's layout (later runs, such as
# results/zeroshot/, are written in it).
OLD_LAYOUT_RUNS = ("table3-cpu", "table3-seeds")
COMMITTED = sorted(p for runs in OLD_LAYOUT_RUNS for p in (ROOT / "results" / runs).rglob("config.json"))
SHIPPED = sorted((ROOT / "assets" / "policies").glob("*.pt"))
SIGNED_WHEEL_TERM = ("m2oe-any.pt",)  # the procedural policy, trained with wheel_rolling mode "velocity"


@pytest.mark.parametrize("path", COMMITTED + SHIPPED, ids=lambda p: str(p.relative_to(ROOT)))
def test_committed_runs_and_shipped_policies_load_to_the_same_task(path: Path) -> None:
    if path.suffix == ".json":
        record = json.loads(path.read_text())["train"]["task"]
        assert "weights" in record["rewards"] and "max_tilt" in record["terminations"]  # the old layouts
        task = from_fields(TaskConfig, record)
        polish = (path.parent / "model_001900.pt").exists()
    else:
        trained = load_trained_policy(path)
        task, polish = trained.task, trained.iteration == 1900
    assert task is not None and task.terminations == TaskConfig().terminations
    if polish:  # resumed after iteration 1500 with the polish's σ
        expected = polished(TaskConfig().rewards)
        if path.name in SIGNED_WHEEL_TERM:
            expected["wheel_rolling"] = dataclasses.replace(expected["wheel_rolling"], params={"mode": "velocity"})
        assert task.rewards == expected
        return
    assert task.rewards == TaskConfig().rewards
    assert_rewards(task, FIXTURE["rewards"]["default"]["terms"])


def polished(rewards: dict[str, RewardTerm]) -> dict[str, RewardTerm]:
    """``rewards`` with both tracking kernels at the polish's σ = 0.25 (scripts/lane.sh)."""
    sharper = dict(rewards)
    for name in ("track_lin_vel_xy", "track_ang_vel_z"):
        sharper[name] = dataclasses.replace(rewards[name], params={**rewards[name].params, "sigma": 0.25})
    return sharper


def upright(s: TaskState, threshold: float = 0.99) -> torch.Tensor:
    """1 while the root's z axis is within acos(threshold) of vertical."""
    return (-s.robot.projected_gravity_b[:, 2] > threshold).to(s.command.dtype)


def planar_speed_w(s: TaskState) -> torch.Tensor:
    """The root's planar speed in the world frame, read from the scene's groups."""
    return torch.linalg.vector_norm(s.reading("root_lin_vel_w")[:, :2], dim=-1)


def test_a_term_is_added_changed_and_switched_off_by_config() -> None:
    layers = overrides.parse_dotlist(
        [
            f"task.rewards.upright.func={__name__}:upright",
            "task.rewards.upright.weight=2",
            "task.rewards.upright.params.threshold=0.5",
            "task.rewards.track_lin_vel_xy.params.sigma=0.25",
            "task.rewards.lin_vel_z.weight=0",
            "task.terminations.terms.undesired_contact.enabled=true",
            "task.terminations.terms.fall.params.max_tilt=0.5",
        ]
    )
    cfg = overrides.apply({"task": TaskConfig()}, layers)["task"]
    assert cfg.rewards["upright"] == RewardTerm(upright, 2.0, {"threshold": 0.5})
    assert cfg.terminations.terms["undesired_contact"].enabled
    assert cfg.terminations.terms["fall"].params == {"max_tilt": 0.5, "min_height_fraction": 0.5}
    s = STATES[-1]
    out = rw.compute_rewards(s, cfg.rewards)
    assert "lin_vel_z" not in out
    torch.testing.assert_close(out["upright"], 2.0 * s.dt * (-s.robot.projected_gravity_b[:, 2] > 0.5).float())
    tracked = torch.exp(-(s.command[:, :2] - s.robot.root_lin_vel_b[:, :2]).square().sum(-1) / 0.25**2)
    torch.testing.assert_close(out["track_lin_vel_xy"], 6.0 * s.dt * tracked)
    assert TaskConfig(**json.loads(json.dumps(dataclasses.asdict(cfg)))) == cfg  # as config.json records it


def test_a_term_reads_what_the_batch_does_not_gather_from_the_groups() -> None:
    s = STATES[0]
    per_group = s.command.shape[0] // 3
    velocities = torch.randn(3, per_group, 3)
    groups = tuple(
        (SimpleNamespace(root_lin_vel_w=v), slice(i * per_group, (i + 1) * per_group)) for i, v in enumerate(velocities)
    )
    s = dataclasses.replace(s, groups=groups)
    terms = {"speed": RewardTerm(planar_speed_w, 0.5)}
    expected = 0.5 * s.dt * torch.linalg.vector_norm(velocities.flatten(0, 1)[:, :2], dim=-1)
    torch.testing.assert_close(rw.compute_rewards(s, terms)["speed"], expected)


@pytest.mark.parametrize(
    "item, message",
    [
        ("task.rewards.lin_vel_zz.weight=0", r"lin_vel_zz names no func: it is none of the terms \['track_lin_vel_xy'"),
        ("task.rewards.lin_vel_z.weight=fast", r"lin_vel_z: RewardTerm.weight = 'fast' is invalid; expected a finite"),
        ("task.rewards.track_ang_vel_z.params.sigma=0", r"params.sigma = 0.0 is invalid; expected a finite number > 0"),
        ("task.rewards.upright.func=no_such_module:fn", r"'no_such_module:fn' cannot be imported"),
        ("task.rewards.lin_vel_z.wieght=1", r"unknown key 'task.rewards.lin_vel_z.wieght'.*did you mean 'weight'"),
    ],
)
def test_bad_terms_are_one_line_errors(item: str, message: str) -> None:
    with pytest.raises(ValueError, match=message) as info:
        overrides.apply({"task": TaskConfig()}, overrides.parse_dotlist([item]))
    assert "\n" not in str(info.value)
