"""The README's "Using it" block against the code, so that the two cannot drift apart.

The Python snippet runs line by line, and every result its comments state (``# == morph.TRICYCLE``,
``# (111, 27)``) is checked; the ``m2oe compose`` and ``m2oe backends`` commands run as written;
every other command line must parse with today's options (they train or roll out for minutes, so
they are not run here; tests/test_eval_sim.py and tests/test_runner.py run them at small sizes).
"""

from __future__ import annotations

import ast
import re
import shlex
from pathlib import Path

import pytest

from m2oe.cli import build_parser, main

README = (Path(__file__).resolve().parents[1] / "README.md").read_text()
USING_IT = README.split("## Using it", 1)[1].split("\n## ", 1)[0]
PYTHON_BLOCK = re.search(r"```python\n(.*?)```", USING_IT, re.S).group(1)
COMMANDS = [
    line.split("  #")[0].strip()
    for line in re.search(r"```bash\n(.*?)```", USING_IT, re.S).group(1).splitlines()
    if line.startswith("m2oe ")
]
RUN_AS_WRITTEN = ("m2oe compose", "m2oe backends")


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
    assert {p.name for p in tmp_path.iterdir()} >= {"tricycle.usda"}


@pytest.mark.parametrize("command", [c for c in COMMANDS if c.startswith(RUN_AS_WRITTEN)])
def test_compose_and_backends_commands_run_as_written(command, tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    assert main(shlex.split(command)[1:]) == 0, capsys.readouterr().err


@pytest.mark.parametrize("command", [c for c in COMMANDS if not c.startswith(RUN_AS_WRITTEN)])
def test_every_other_command_parses_with_todays_options(command):
    args = build_parser().parse_args([word.replace("…", "x") for word in shlex.split(command)[1:]])
    assert callable(args.func)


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
