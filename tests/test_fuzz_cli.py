"""Seeded fuzzing of what a user or a damaged disk hands the commands: ``--set`` keys and values,
checkpoint entries and run-directory files.  Each case must end in one line and exit status 2
(or, where the fuzzed input happens to be valid, get as far as building a scene, which is
replaced here), and no command may write a file outside the run it was given.

The ``--set`` keys are read from the config dataclasses' defaults, so the test follows the
configs as they change."""

from __future__ import annotations

import dataclasses
import json
import math
import os
import random
from pathlib import Path
from typing import Any

import pytest
import torch
from test_reliability import small_env_of

import m2oe.cli.train as train_cli
import m2oe.core.eval.evaluation as evaluation
from m2oe.cli import main
from m2oe.core.learn.checkpoint import checkpoint_path, load_checkpoint
from m2oe.core.learn.config import PPOConfig, RunnerConfig
from m2oe.core.learn.policies import policy_config
from m2oe.core.task.config import TaskConfig
from m2oe.morph.distribution import MorphDistribution

CASES = 25
VALUES = ["nan", "inf", "-inf", "-1", "0", "1e30", "1e308", "[1]", "{a: 1}", "null", "true", "x", "''", "[[[]]]",
          str(10**30), "1e-300", "${ppo.gamma}", "${nope}", "0.5", "3"]  # fmt: skip
JUNK = [math.nan, math.inf, -1, 0, 10**30, None, "x", [], [1, "a"], {}, {"a": None}, True, 1e308]


class SceneReached(Exception):
    """The input passed every check: building the scene is where the fuzzed case ends."""


def _reached(*args: Any, **kwargs: Any) -> Any:
    raise SceneReached


def leaves(value: Any, prefix: str) -> list[str]:
    """The dotted key of every leaf of a nested dict."""
    if isinstance(value, dict) and value:
        return [key for k, v in value.items() for key in leaves(v, f"{prefix}.{k}")]
    return [prefix]


def set_keys() -> list[str]:
    sections = {
        "policy": policy_config("m2oe"),
        "ppo": PPOConfig(),
        "runner": RunnerConfig(),
        "task": TaskConfig(),
        "morphs": MorphDistribution(),
    }
    return [key for name, cfg in sections.items() for key in leaves(dataclasses.asdict(cfg), name)]


def files(root: Path, skip: Path | None = None) -> set[str]:
    return {str(p) for p in root.rglob("*") if skip is None or skip not in p.parents and p != skip}


def one_line_or_scene(argv: list[str], capsys) -> None:
    try:
        status = main(argv)
    except SceneReached:
        capsys.readouterr()
        return
    err = [line for line in capsys.readouterr().err.splitlines() if not line.startswith(("m2oe: building", "train:"))]
    assert status == 2 and len(err) == 1 and "Traceback" not in err[0], (argv, status, err)


def test_fuzzed_set_overrides_print_a_config_or_one_line(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    keys, rng = set_keys(), random.Random(0)
    assert "ppo.learning_rate" in keys and "task.actions.arm_scale" in keys  # the configs' own fields
    for _ in range(CASES):
        items = [f"{rng.choice(keys)}={rng.choice(VALUES)}" for _ in range(rng.randint(1, 3))]
        status = main(["train", "--device", "cpu", "--print-config", "--set", *items])
        out, err = capsys.readouterr()
        if status == 0:
            assert out.startswith("policy:"), items
        else:
            assert status == 2 and len(err.strip().splitlines()) == 1 and "Traceback" not in err, (items, err)
    assert files(tmp_path) == set()


@pytest.fixture(scope="module")
def finished_run(tmp_path_factory) -> Path:
    run = tmp_path_factory.mktemp("fuzz") / "run"
    patch = pytest.MonkeyPatch()
    patch.setattr(train_cli, "build_env", small_env_of)
    try:
        argv = [
            "train",
            "--policy",
            "jointmlp",
            "--morphs",
            "minimal",
            "--envs",
            "2",
            "--device",
            "cpu",
            "--threads",
            "1",
        ]
        assert main([*argv, "--backend", "newton", "--iterations", "1", "--out", str(run)]) == 0
    finally:
        patch.undo()
    return run


def mutate(value: Any, rng: random.Random, depth: int = 0) -> Any:
    """``value`` with one entry somewhere in it replaced by junk."""
    if isinstance(value, dict) and value and depth < 6 and rng.random() < 0.8:
        key = rng.choice(list(value))
        return {**value, key: mutate(value[key], rng, depth + 1)}
    if isinstance(value, list) and value and depth < 6 and rng.random() < 0.8:
        i = rng.randrange(len(value))
        return [*value[:i], mutate(value[i], rng, depth + 1), *value[i + 1 :]]
    if isinstance(value, torch.Tensor) and value.is_floating_point() and value.numel() and rng.random() < 0.5:
        return torch.full_like(value, rng.choice([math.nan, math.inf]))
    return rng.choice(JUNK)


def test_fuzzed_checkpoints_and_run_files_are_one_line(finished_run, tmp_path, monkeypatch, capsys):
    monkeypatch.setattr(train_cli, "build_env", _reached)
    monkeypatch.setattr(evaluation, "evaluation_scene", _reached)
    monkeypatch.chdir(tmp_path)
    original = load_checkpoint(checkpoint_path(finished_run, 1))
    config = json.loads((finished_run / "config.json").read_text())
    rng = random.Random(1)
    for case in range(CASES // 3):
        run = tmp_path / f"run{case}"
        os.makedirs(run)
        for name in ("config.json", "progress.csv"):
            (run / name).write_bytes((finished_run / name).read_bytes())
        target = rng.choice(["checkpoint", "config", "progress"])
        if target == "checkpoint":
            torch.save(mutate(original, rng), checkpoint_path(run, 1))
        else:
            torch.save(original, checkpoint_path(run, 1))
        if target == "config":
            (run / "config.json").write_text(json.dumps(mutate(config, rng)))
        if target == "progress":
            (run / "progress.csv").write_text(rng.choice(["", "iteration\n" + "x" * 200_000, "\x00", "a,b\n1"]))
        before = files(tmp_path, skip=run)
        one_line_or_scene(["train", "--resume", str(run), "--device", "cpu", "--iterations", "2"], capsys)
        one_line_or_scene(["eval", str(run), "--device", "cpu", "--out", str(run)], capsys)
        if target != "checkpoint":
            status = main(["report", str(run), "--no-gates", "--out", str(run)])
            err = capsys.readouterr().err.strip().splitlines()
            assert status == 0 or (status == 2 and len(err) == 1 and "Traceback" not in err[0]), (target, err)
        assert files(tmp_path, skip=run) == before, target
