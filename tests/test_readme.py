"""The README's "Using it" block against the code, so that the two cannot drift apart.

The Python snippet runs line by line, and every result its comments state (``# == morph.TRICYCLE``,
``# (111, 27)``) is checked; the ``m2oe compose`` and ``m2oe backends`` commands run as written;
every other command runs in the order written, at CPU sizes: the size options it names are made
small (``--envs 2``, one iteration, a few steps, ``random:2``; the suite on the MuJoCo plugin) and
placeholders such as ``CKPT`` or ``runs/m2oe-…`` become what the commands before it wrote.
"""

from __future__ import annotations

import ast
import re
import shlex
from pathlib import Path
from typing import Any, Callable

import pytest

from m2oe.cli import main

ROOT = Path(__file__).resolve().parents[1]
README = (ROOT / "README.md").read_text()
USING_IT = README.split("## Using it", 1)[1].split("\n## ", 1)[0]
PYTHON_BLOCK = re.search(r"```python\n(.*?)```", USING_IT, re.S).group(1)
COMMANDS = [
    line.split("  #")[0].strip()
    for line in re.search(r"```bash\n(.*?)```", USING_IT, re.S).group(1).splitlines()
    if line.startswith("m2oe ")
]
RUN_AS_WRITTEN = ("m2oe compose", "m2oe backends", "m2oe terrains")


def test_python_snippet_runs_and_its_comments_hold(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    scope: dict = {}
    checked = 0
    for line in PYTHON_BLOCK.splitlines():
        code, _, comment = line.partition("#")
        if not code.strip():
            continue
        exec(code, scope)
        expression = code.strip()
        if "=" in expression.split("(")[0]:  # an assignment: its comment is about the assigned name
            expression = expression.split("=")[0].strip()
        claim = comment.strip()
        if claim.startswith("=="):
            assert eval(expression, scope) == eval(claim[2:].split("(")[0].strip(), scope), line
            checked += 1
        elif claim.startswith("("):
            assert eval(expression, scope) == ast.literal_eval(claim[: claim.index(")") + 1]), line
            checked += 1
    assert checked >= 2
    assert {p.name for p in tmp_path.iterdir()} >= {"tricycle.usda", "tricycle_assets"}


@pytest.mark.parametrize("command", [c for c in COMMANDS if c.startswith(RUN_AS_WRITTEN)])
def test_compose_and_backends_commands_run_as_written(command, tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    assert main(shlex.split(command)[1:]) == 0, capsys.readouterr().err


# Per sub-command: the options set to CPU sizes (replacing the README's values or added).
CPU_SIZES = {
    "train": {"--envs": "2", "--iterations": "1", "--device": "cpu", "--threads": "1"},  # one process
    "eval": {"--envs": "2", "--steps": "3"},
    "report": {"--envs": "2", "--steps": "3"},
    "play": {"--steps": "3"},
    "calibrate": {"--evaluations": "2"},
}


def at_cpu_size(words: list[str], places: dict[str, str]) -> list[str]:
    """``words`` with their placeholders filled in and their size options set to CPU sizes."""
    words = [places.get(w, w) for w in words]
    words = ["random:2" if w.startswith("random:") else w for w in words]  # two trees to check and train
    sizes = dict(CPU_SIZES[words[0]])
    if "--resume" in words:  # a resumed run keeps its worlds; one more iteration
        sizes = {"--iterations": "2", "--device": "cpu"}
    elif words[0] == "train":
        words += ["--set", "runner.num_steps_per_env=4"]
    if words[0] == "calibrate" and "--trajectory" not in words:
        sizes["--horizon"] = "3"
    if "--suite" in words:  # 19 trees and the presets: the plugin builds their scenes far faster than Newton
        sizes["--backend"] = "mujoco"
    for option, value in sizes.items():
        if option in words:
            words[words.index(option) + 1] = value
        else:
            words += [option, value]
    return words


def run_dir_of(policy: str) -> str:
    (run,) = [p for p in Path("runs").iterdir() if p.name.startswith(f"{policy}-")]
    return str(run)


def probed_once(fastest: Callable) -> Callable:
    """``fastest`` that probes the installed backends on its first call and answers the same after."""
    answers: dict[str, Any] = {}

    def once(device: str, *args: Any, **kwargs: Any) -> Any:
        if device not in answers:
            answers[device] = fastest(device, *args, **kwargs)
        return answers[device]

    return once


@pytest.mark.slow
@pytest.mark.sim
def test_every_other_command_runs_at_cpu_size(tmp_path, monkeypatch, capsys):
    import m2oe.backends.registry as registry

    monkeypatch.chdir(tmp_path)
    monkeypatch.setattr(registry, "fastest", probed_once(registry.fastest))  # a subprocess per backend, once
    Path("run.toml").write_text("[ppo]\nentropy_coef = 0.002\n")
    places = {
        "examples/minimal_trajectory.npz": str(ROOT / "examples" / "minimal_trajectory.npz"),
        "assets/policies/m2oe.pt": str(ROOT / "assets" / "policies" / "m2oe.pt"),
    }
    for command in [c for c in COMMANDS if not c.startswith(RUN_AS_WRITTEN)]:
        words = at_cpu_size(shlex.split(command)[1:], places)
        assert main(words) == 0, f"{command}\n{capsys.readouterr().err}"
        if (
            words[0] == "train" and "CKPT" not in places and "runs/m2oe-…" not in places
        ):  # the first run: what later commands name
            m2oe_run = run_dir_of("m2oe")
            places.update({"runs/m2oe-20261213-230000": m2oe_run, "runs/m2oe-…": m2oe_run})
            for policy in ("jointmlp", "transformer"):  # the report compares all three
                assert main(at_cpu_size(["train", "--policy", policy], places)) == 0, capsys.readouterr().err
                places[f"runs/{policy}-…"] = run_dir_of(policy)
        if "--resume" in words:
            checkpoint = sorted(Path(m2oe_run).glob("model_*.pt"))[-1]
            places.update({"CKPT": str(checkpoint), "runs/m2oe-…/model_010000.pt": str(checkpoint)})
    written = {"rollout.usd", "policy.onnx", "rollout.mp4", "policy_jit.pt", "policy.pt"}
    assert written <= {p.name for p in tmp_path.iterdir()}


def test_the_block_has_the_commands_it_promises():
    assert len(COMMANDS) >= 10 and {c.split()[1] for c in COMMANDS} >= {
        "compose",
        "backends",
        "train",
        "eval",
        "report",
        "play",
        "calibrate",
    }
