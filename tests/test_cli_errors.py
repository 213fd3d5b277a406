"""Every user mistake the issue found ends with one line on stderr, exit status 2, no traceback,
and before any scene is built (``build_env`` and the evaluation scene fail the test if reached)."""

from __future__ import annotations

import shutil
import warnings
from pathlib import Path

import numpy as np
import pytest
import torch
from test_reliability import SMALL

import m2oe.cli.train as train_cli
from m2oe.cli import main

pytestmark = pytest.mark.sim


@pytest.fixture
def no_scene(monkeypatch):
    """Building a scene is the work every refusal must come before."""
    monkeypatch.setattr(train_cli, "build_env", lambda *a, **k: pytest.fail("a scene was built before the refusal"))
    import m2oe.core.eval.evaluation as evaluation

    monkeypatch.setattr(evaluation, "evaluation_scene", lambda *a, **k: pytest.fail("a scene was built"))
    monkeypatch.setattr(evaluation, "build_evaluation_env", lambda *a, **k: pytest.fail("a scene was built"))


@pytest.fixture
def places(tmp_path: Path, trained_run: Path) -> dict[str, str]:
    """Paths the cases refer to: a file, a read-only directory, a run with two checkpoints."""
    (tmp_path / "file").write_text("x")
    (tmp_path / "ro").mkdir()
    (tmp_path / "ro").chmod(0o555)
    (tmp_path / "ro.usda").write_text("#usda 1.0\n")
    (tmp_path / "ro.usda").chmod(0o444)
    run = tmp_path / "run"
    shutil.copytree(trained_run, run)
    for name, make in {
        "zero": lambda p: p.write_bytes(b""),
        "garbage": lambda p: p.write_bytes(b"\x00garbage" * 100),
        "truncated": lambda p: p.write_bytes(p.read_bytes()[:300]),
    }.items():
        damaged = tmp_path / f"run_{name}"
        damaged.mkdir()
        for f in run.iterdir():
            if f.is_file():
                (damaged / f.name).write_bytes(f.read_bytes())
        make(damaged / "model_000002.pt")
    oversized = tmp_path / "run_oversized_progress"
    shutil.copytree(run, oversized)
    with (oversized / "progress.csv").open("a") as f:
        f.write("3," + "9" * 200_000 + "\n")  # a field over the csv module's 128 KiB limit
    deep = tmp_path / "deep_run"
    shutil.copytree(run, deep)
    (deep / "config.json").write_text('{"policy": ' * 100_000 + "{}" + "}" * 100_000)
    for name, text in {
        "kind.yaml": "policy:\n  kind: [1]\n",
        "kind.toml": "[policy]\nkind = [1]\n",
        "ppo.yaml": "ppo: [1]\n",
        "ppo.toml": "ppo = [1]\n",
    }.items():
        (tmp_path / name).write_text(text)
    np.save(tmp_path / "one.npy", np.zeros(3))
    with warnings.catch_warnings():  # torch deprecates TorchScript; --export-jit still writes it
        warnings.simplefilter("ignore", DeprecationWarning)
        torch.jit.trace(torch.nn.Linear(2, 2), torch.zeros(1, 2)).save(str(tmp_path / "jit.pt"))
    (tmp_path / "list_run").mkdir()
    (tmp_path / "list_run" / "config.json").write_text("[]")
    return {"tmp": str(tmp_path), "run": str(run)}


CASES = {
    "unknown backend (train)": (["train", "--backend", "nope"], "--backend 'nope' is not an installed backend"),
    "unknown backend (eval)": (["eval", "x.pt", "--backend", "nope"], "--backend 'nope'"),
    "missing cuda device (train)": (["train", "--device", "cuda:99"], "--device 'cuda:99'"),
    "missing cuda device (eval)": (["eval", "x.pt", "--device", "cuda:99"], "--device 'cuda:99'"),
    "no such device": (["train", "--device", "tpu"], "expected cpu, cuda or cuda:N"),
    "impossible size": (
        ["train", "--device", "cpu", "--backend", "newton", "--envs", "1000000000"],
        "GiB free; use fewer --envs",
    ),
    "zero size": (["train", "--envs", "0"], "--envs 0: expected a positive integer"),
    "not an int": (["train", "--envs", "many"], "argument --envs: invalid int value: 'many'"),
    "unknown morphology": (["train", "--morphs", "arm,leg"], "--morphs 'arm,leg'"),
    "morphology named twice": (["train", "--morphs", "minimal", "minimal"], "morphology 'minimal' is named twice"),
    "more minibatches than transitions": (
        ["train", *SMALL, "--set", "ppo.num_mini_batches=100000", "--out", "{tmp}/new"],
        "ppo.num_mini_batches 100000: a rollout of 2 worlds x 1 morphologies x 24 steps holds 48 transitions",
    ),
    "policy kind a list (yaml)": (["train", "--config", "{tmp}/kind.yaml"], "policy kind [1] is unknown"),
    "policy kind a list (toml)": (["train", "--config", "{tmp}/kind.toml"], "policy kind [1] is unknown"),
    "a section a list (yaml)": (["train", "--config", "{tmp}/ppo.yaml"], "a section is set by its keys"),
    "a section a list (toml)": (["train", "--config", "{tmp}/ppo.toml"], "a section is set by its keys"),
    "torchscript file (eval)": (["eval", "{tmp}/jit.pt"], "is a TorchScript module (as `m2oe play --export-jit`"),
    "torchscript file (play)": (
        ["play", "{tmp}/jit.pt", "--export-onnx", "{tmp}/x.onnx"],
        "is a TorchScript module (as `m2oe play --export-jit` writes), not a checkpoint of `m2oe train`",
    ),
    "npy as a trajectory (calibrate)": (["calibrate", "--trajectory", "{tmp}/one.npy"], "holds one array (.npy)"),
    "checkpoint as a trajectory (calibrate)": (
        ["calibrate", "--trajectory", "{run}/model_000002.pt"],
        "is no .npy array; expected an .npz of named arrays",
    ),
    "out is a file (train)": (["train", "--out", "{tmp}/file"], "is a file; expected a directory"),
    "out is unwritable (train)": (["train", "--out", "{tmp}/ro/run"], "is not writable"),
    "out is a file (eval)": (["eval", "{run}", "--out", "{tmp}/file"], "is a file"),
    "out is unwritable (eval)": (["eval", "{run}", "--out", "{tmp}/ro"], "is not writable"),
    "out is a file (report)": (["report", "{run}", "--out", "{tmp}/file"], "is a file"),
    "record not usd (play)": (["play", "{run}", "--record", "{tmp}/x.txt"], "ending in .usd, .usda"),
    "a recording too long for memory (play)": (
        ["play", "{run}", "--record", "{tmp}/x.usda", "--steps", "1000000000000"],
        "--steps 1000000000000: recording the poses of 10 bodies for that many steps needs at least",
    ),
    "a video too long for memory (play)": (
        ["play", "{run}", "--video", "{tmp}/x.gif", "--steps", "1000000000000"],
        "GiB free; record fewer steps",
    ),
    "a training clip too long for memory": (
        [
            *["train", *SMALL, "--out", "{tmp}/new", "--video-every", "1"],
            *["--set", "runner.video_steps=1000000000000"],
        ],
        "runner.video_steps 1000000000000: recording the poses of 10 bodies for that many steps needs at least",
    ),
    "onnx into missing dir (play)": (["play", "{run}", "--export-onnx", "{tmp}/no/p.onnx"], "does not exist"),
    "resume a config that is a list": (["train", "--resume", "{tmp}/list_run"], "config.json holds a list"),
    "resume with a zero-byte checkpoint": (["train", "--resume", "{tmp}/run_zero"], "empty (0 bytes)"),
    "resume with a garbage checkpoint": (["train", "--resume", "{tmp}/run_garbage"], "cannot be read"),
    "resume with a truncated checkpoint": (["train", "--resume", "{tmp}/run_truncated"], "cannot be read"),
    "resume a config nested 100,000 deep": (
        ["train", "--resume", "{tmp}/deep_run"],
        "config.json is not valid JSON (maximum recursion depth exceeded",
    ),
    "resume with other envs": (["train", "--resume", "{run}", "--envs", "3"], "--envs 3: the run"),
    "resume with a privileged critic": (
        ["train", "--resume", "{run}", "--set", "task.observations.privileged_critic=true"],
        "task.observations.privileged_critic True: this run's critic would take 13 privileged inputs, but checkpoint",
    ),
    "resume with the rolling direction": (
        ["train", "--resume", "{run}", "--set", "task.observations.rolling_direction=true"],
        "task.observations.rolling_direction True: checkpoint {run}/model_000002.pt's tokens lack the rolling",
    ),
    "resume without the normalizer": (
        ["train", "--resume", "{run}", "--set", "runner.empirical_normalization=false"],
        "runner.empirical_normalization False: checkpoint {run}/model_000002.pt was trained with an observation",
    ),
    "resume with an oversized progress field": (
        ["train", "--resume", "{tmp}/run_oversized_progress"],
        "run_oversized_progress/progress.csv' is not a progress log of `m2oe train` (field larger than field limit",
    ),
    "resume with another out": (["train", "--resume", "{run}", "--out", "{tmp}/elsewhere"], "conflicts with --resume"),
    "out onto an existing run": (
        ["train", "--backend", "newton", "--out", "{run}"],
        "already holds a run; continue it with --resume",
    ),
    "compose into a missing dir": (["compose", "arm", "-o", "{tmp}/no/x.usda"], "does not exist"),
    "compose onto a directory": (["compose", "arm", "-o", "{tmp}"], "{tmp}"),
    "compose as usdz": (["compose", "arm", "-o", "{tmp}/x.usdz"], "x.usdz"),
    "compose as txt": (["compose", "arm", "-o", "{tmp}/x.txt"], "x.txt"),
    "compose with no extension": (["compose", "arm", "-o", "{tmp}/noext"], "noext"),
    "compose to an empty path": (["compose", "arm", "-o", ""], "''"),
    "compose onto a read-only file": (["compose", "arm", "-o", "{tmp}/ro.usda"], "read-only"),
}


@pytest.mark.parametrize("argv, expected", CASES.values(), ids=CASES.keys())
def test_one_line_exit_2_no_traceback(argv, expected, places, no_scene, capsys):
    argv = [a.format(**places) for a in argv]
    before = set(Path(places["tmp"]).rglob("*"))
    try:
        status = main(argv)
    except SystemExit as exc:  # argparse's own errors exit from inside parse_args
        status = exc.code
    captured = capsys.readouterr()
    lines = captured.err.strip().splitlines()
    assert status == 2, captured
    assert len(lines) == 1 and "Traceback" not in captured.err, lines
    assert lines[0].startswith("m2oe"), lines
    assert expected.format(**places) in lines[0]
    assert set(Path(places["tmp"]).rglob("*")) == before  # no half-made run directory or output


def test_ctrl_c_before_training_is_one_line_and_leaves_no_directory(tmp_path, monkeypatch, capsys):
    def interrupted(*args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr(train_cli, "build_env", interrupted)  # Ctrl-C while the scene builds
    assert main(["train", *SMALL, "--out", str(tmp_path / "run")]) == 130
    assert capsys.readouterr().err.strip().splitlines() == ["m2oe train: interrupted"]
    assert not (tmp_path / "run").exists()
    monkeypatch.setattr("m2oe.cli.parse", interrupted)  # Ctrl-C while torch and the command's modules import
    assert main(["train", *SMALL]) == 130
    assert capsys.readouterr().err.strip().splitlines() == ["m2oe: interrupted"]


def test_debug_shows_the_traceback_and_the_default_does_not(monkeypatch, capsys):
    argv = ["train", "--device", "tpu"]
    assert main(argv) == 2
    assert capsys.readouterr().err.strip().splitlines() == [
        "m2oe train: error: --device 'tpu' is not a device; expected cpu, cuda or cuda:N"
    ]
    monkeypatch.setenv("M2OE_DEBUG", "1")
    with pytest.raises(ValueError, match="--device 'tpu' is not a device"):  # Python prints its traceback
        main(argv)
    assert capsys.readouterr().err == ""
