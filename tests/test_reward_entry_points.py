"""Reward terms named by an entry point of the group ``m2oe.rewards``: found by name, recorded by
name, and a missing, doubly registered or broken plugin refused in one line naming it."""

from __future__ import annotations

from pathlib import Path
from types import SimpleNamespace

import pytest
import torch

from m2oe.core.task.config import TaskConfig
from m2oe.core.task.terms import RewardTerm, TerminationTerm, _import


def register(site: Path, monkeypatch, distribution: str, entry_points: str) -> None:
    """What ``pip install`` leaves for the entry points: a dist-info with ``entry_points.txt``, on sys.path."""
    info = site / f"{distribution}-0.1.0.dist-info"
    info.mkdir(parents=True)
    (info / "METADATA").write_text(f"Metadata-Version: 2.1\nName: {distribution}\nVersion: 0.1.0\n")
    (info / "entry_points.txt").write_text(f"[m2oe.rewards]\n{entry_points}\n")
    monkeypatch.syspath_prepend(str(site))
    _import.cache_clear()


@pytest.fixture
def plugins(tmp_path, monkeypatch):
    """Two plugin packages: ``speed`` a real reward, ``broken`` one whose import raises."""
    (tmp_path / "src").mkdir()
    (tmp_path / "src" / "my_rewards.py").write_text(
        "def forward_speed(s, scale: float = 1.0):\n    return scale * s.robot.root_lin_vel_b[:, 0]\n"
    )
    (tmp_path / "src" / "broken_rewards.py").write_text("raise RuntimeError('no GPU here')\n")
    monkeypatch.syspath_prepend(str(tmp_path / "src"))
    register(tmp_path / "site", monkeypatch, "my_rewards", "speed = my_rewards:forward_speed")
    register(tmp_path / "site", monkeypatch, "broken_rewards", "broken = broken_rewards:anything")
    yield
    _import.cache_clear()


def test_a_registered_reward_is_found_by_name_and_responds_to_the_state(plugins):
    term = RewardTerm("speed", weight=0.5, params={"scale": 2.0})
    assert term.func == "speed" and term.params == {"scale": 2.0}
    s = SimpleNamespace(robot=SimpleNamespace(root_lin_vel_b=torch.tensor([[0.3, 0, 0], [-1.0, 0, 0]])))
    assert term(s).tolist() == pytest.approx([0.6, -2.0])
    task = TaskConfig(rewards={**TaskConfig().rewards, "speed": {"func": "speed", "weight": 0.1}})
    assert task.rewards["speed"].params == {"scale": 1.0}


@pytest.mark.parametrize(
    "func, message",
    [
        (
            "nope",
            r"RewardTerm.func = 'nope' cannot be imported \(LookupError: no reward is registered as 'nope' "
            r"in m2oe.rewards: \['broken', 'speed'\]\)",
        ),
        ("broken", r"RewardTerm.func = 'broken' cannot be imported \(RuntimeError: no GPU here\)"),
        ("not a name", r"RewardTerm.func = 'not a name' is invalid"),
    ],
)
def test_a_missing_or_broken_reward_is_refused_in_one_line(plugins, func, message):
    with pytest.raises(ValueError, match=message):
        RewardTerm(func)


def test_a_name_two_plugins_register_is_refused(plugins, tmp_path, monkeypatch):
    register(tmp_path / "other", monkeypatch, "other_rewards", "speed = other_rewards:speed")
    with pytest.raises(ValueError, match=r"reward name 'speed' is registered twice.*uninstall one"):
        RewardTerm("speed")


def test_a_termination_is_named_by_its_module_only(plugins):
    with pytest.raises(ValueError, match=r"TerminationTerm.func = 'speed' is invalid; expected 'package.module"):
        TerminationTerm("speed")
