"""Every config field can be set without editing code: ``m2oe train --set KEY=VALUE``, ``--config
FILE`` (TOML or YAML) and ``--print-config`` (:mod:`m2oe.cli.overrides`).

The configs are checked through the parser and :func:`m2oe.cli.train_config.build_configs`, so no scene is
built; the run that checks config.json trains test_runner's small env for two iterations."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
import yaml
from test_reliability import SMALL, small_env_of

import m2oe.cli.train as train_cli
import m2oe.cli.train_config as train_config
from m2oe.cli import main, parse
from m2oe.core.task.config import FixedCommand

ISSUE_EXAMPLE = [
    "task.actions.arm_scale=0.2",
    "ppo.entropy_coef=0.002",
    "runner.save_interval=50",
    "policy.gate_temperature=0.5",
]


def configs_of(*argv: str) -> dict:
    """The configs ``m2oe train ARGV`` would train with (a new run, as on a GPU: no CPU defaults)."""
    _, args = parse(["train", *argv])
    return train_config.build_configs(args, {}, on_cpu=False)


@pytest.fixture
def no_scene(monkeypatch):
    monkeypatch.setattr(train_cli, "build_env", lambda *a, **k: pytest.fail("a scene was built"))


def test_dotted_overrides_reach_every_section():
    c = configs_of(
        "--set",
        *ISSUE_EXAMPLE,
        "--set",
        "task.randomization=null",
        "task.commands.fixed_command=[0.8,0,0]",
        "policy.expert_hidden=[32,32,32]",
        "task.commands.morph_ranges.tricycle.ang_vel_z=[0,0]",
    )
    assert c["task"].actions.arm_scale == 0.2
    assert c["ppo"].entropy_coef == 0.002
    assert c["runner"].save_interval == 50
    assert c["policy"].gate_temperature == 0.5
    assert c["task"].randomization is None
    assert c["task"].commands.fixed_command == FixedCommand(0.8, 0.0, 0.0)
    assert c["policy"].expert_hidden == (32, 32, 32)  # the dataclass's own types, not OmegaConf's lists
    assert c["task"].commands.morph_ranges == {"tricycle": {"ang_vel_z": (0.0, 0.0)}}  # a mapping takes new keys
    untouched = configs_of()
    assert c["ppo"].gamma == untouched["ppo"].gamma and c["task"].rewards == untouched["task"].rewards


def test_overrides_win_over_named_options_and_name_the_run():
    c = configs_of(
        "--policy",
        "m2oe",
        "--iterations",
        "7",
        "--seed",
        "3",
        "--set",
        "runner.max_iterations=9",
        "policy.kind=jointmlp",
    )
    assert (c["runner"].max_iterations, c["policy"].kind) == (9, "jointmlp")
    assert c["runner"].seed == c["task"].seed == 3  # --seed sets both


def test_toml_and_yaml_files_and_set_over_them(tmp_path: Path):
    toml = tmp_path / "run.toml"
    toml.write_text(
        "[ppo]\nentropy_coef = 0.003\nlearning_rate = 5e-4\n\n"
        "[task.actions]\narm_scale = 0.15\n\n[task.rewards.initial_pose]\nweight = 2.5\n"
    )
    c = configs_of("--config", str(toml), "--set", "ppo.learning_rate=2e-4")
    assert c["ppo"].entropy_coef == 0.003
    assert c["ppo"].learning_rate == 2e-4  # --set is applied after the file
    assert c["task"].actions.arm_scale == 0.15
    assert c["task"].rewards["initial_pose"].weight == 2.5
    yml = tmp_path / "run.yaml"
    yml.write_text("runner:\n  num_steps_per_env: 12\ntask:\n  pushes:\n    enabled: false\n")
    c = configs_of("--config", str(yml))
    assert c["runner"].num_steps_per_env == 12 and c["task"].pushes.enabled is False


def test_print_config_parses_and_reads_back(tmp_path: Path, capsys, no_scene):
    assert main(["train", "--device", "cpu", "--print-config", "--set", *ISSUE_EXAMPLE]) == 0
    printed = capsys.readouterr().out
    data = yaml.safe_load(printed)
    assert sorted(data) == ["morphs", "policy", "ppo", "runner", "task"]
    assert data["task"]["actions"]["arm_scale"] == 0.2 and data["policy"]["gate_temperature"] == 0.5
    assert data["runner"]["max_iterations"] == train_config.CPU_ITERATIONS  # resolved: the CPU run's defaults too
    (tmp_path / "printed.yaml").write_text(printed)
    assert main(["train", "--device", "cpu", "--print-config", "--config", str(tmp_path / "printed.yaml")]) == 0
    assert capsys.readouterr().out == printed  # what it prints is a config file that reproduces the run


def _bad_files(tmp: Path) -> None:
    (tmp / "bad.toml").write_text("[ppo\nentropy_coef = 1\n")
    (tmp / "section.toml").write_text("[optimizer]\nlr = 1\n")
    (tmp / "list.yaml").write_text("- 1\n- 2\n")
    (tmp / "run.json").write_text("{}")


BAD = {
    "unknown key": (
        ["--set", "ppo.entropy_cof=0.1"],
        "--set ppo.entropy_cof=0.1: unknown key 'ppo.entropy_cof'; ppo has the keys ['num_learning_epochs'",
    ),
    "did you mean": (["--set", "ppo.entropy_cof=0.1"], "did you mean 'entropy_coef'?"),
    "unknown nested key": (
        ["--set", "task.actions.arm=0.1"],
        "unknown key 'task.actions.arm'; task.actions has the keys ['arm_scale', 'wheel_scale', 'limit_targets']",
    ),
    "unknown section": (
        ["--set", "optim.lr=1"],
        "unknown key 'optim'; the config has the keys ['policy', 'ppo', 'runner', 'task', 'morphs']",
    ),
    "bad value": (["--set", "ppo.gamma=1.5"], "ppo: PPOConfig.gamma = 1.5 is invalid; expected a number in [0, 1]"),
    "not a number": (
        ["--set", "runner.max_iterations=lots"],
        "runner: RunnerConfig.max_iterations = 'lots' is invalid; expected a positive integer",
    ),
    "bad choice": (
        ["--set", "policy.kind=mlp"],
        "--set policy.kind=mlp: policy kind 'mlp' is unknown; expected one of ['m2oe', 'jointmlp', 'transformer']",
    ),
    "field of another kind": (
        ["--set", "policy.transformer_dim=32"],
        "unknown key 'policy.transformer_dim'; policy has the keys ['kind', 'init_noise_std', 'critic_hidden',",
    ),
    "section as value": (["--set", "task.actions=3"], "task.actions is a section with the keys ['arm_scale'"),
    "bad morphology range": (
        ["--set", "task.commands.morph_ranges.tricycle.heading=[0,0]"],
        "task: CommandsConfig.morph_ranges['tricycle'] key = 'heading' is invalid; expected one of",
    ),
    "no equals sign": (["--set", "ppo.gamma"], "--set 'ppo.gamma': expected KEY=VALUE"),
    "unparsable value": (["--set", "ppo.gamma=[1,"], "--set 'ppo.gamma=[1,': the value cannot be parsed"),
    "dangling interpolation": (["--set", "ppo.lam=${ppo.nope}"], "ppo.lam: Interpolation key 'ppo.nope' not found"),
    "no such file": (["--config", "{tmp}/missing.toml"], "missing.toml': no such file"),
    "bad toml": (["--config", "{tmp}/bad.toml"], "bad.toml' cannot be parsed"),
    "unknown section in a file": (["--config", "{tmp}/section.toml"], "section.toml': unknown key 'optimizer'"),
    "not a table": (["--config", "{tmp}/list.yaml"], "list.yaml' holds a list; expected a table of sections"),
    "unknown suffix": (["--config", "{tmp}/run.json"], "run.json': expected a .toml, .yaml, .yml file"),
}


@pytest.mark.parametrize("argv, message", BAD.values(), ids=BAD.keys())
def test_bad_keys_and_values_are_one_line(argv, message, tmp_path: Path, capsys, no_scene):
    _bad_files(tmp_path)
    code = main(["train", "--device", "cpu", *(a.replace("{tmp}", str(tmp_path)) for a in argv)])
    err = capsys.readouterr().err
    assert code == 2, err
    assert len(err.strip().splitlines()) == 1 and "Traceback" not in err, err
    assert err.startswith("m2oe train: error: ") and message in err, err


def test_overrides_are_recorded_and_resume_keeps_the_policy(tmp_path: Path, capsys, monkeypatch):
    monkeypatch.setattr(train_cli, "build_env", small_env_of)
    run = tmp_path / "run"
    toml = tmp_path / "run.toml"
    toml.write_text("[task.actions]\narm_scale = 0.2\n")
    argv = [
        "train",
        *SMALL,
        "--iterations",
        "2",
        "--out",
        str(run),
        "--config",
        str(toml),
        "--set",
        "ppo.entropy_coef=0.005",
        "policy.mlp_hidden=[32,32]",
    ]
    assert main(argv) == 0
    saved = json.loads((run / "config.json").read_text())
    assert saved["ppo"]["entropy_coef"] == 0.005
    assert saved["policy"]["mlp_hidden"] == [32, 32]
    assert saved["train"]["task"]["actions"]["arm_scale"] == 0.2
    capsys.readouterr()

    assert main(["train", "--resume", str(run), "--set", "policy.mlp_hidden=[64,64]"]) == 2
    err = capsys.readouterr().err
    assert "--set policy.mlp_hidden=[64,64]: a resumed run keeps its checkpoint's policy config" in err

    assert main(["train", "--resume", str(run), "--set", "runner.max_iterations=3", "ppo.entropy_coef=0.01"]) == 0
    resumed = json.loads((run / "config.json").read_text())
    assert resumed["runner"]["max_iterations"] == 3 and resumed["ppo"]["entropy_coef"] == 0.01
    assert resumed["policy"] == saved["policy"]
    assert resumed["train"]["task"]["actions"]["arm_scale"] == 0.2  # the run's own overrides carry over
