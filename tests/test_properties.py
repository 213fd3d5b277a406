"""Property tests: arbitrary input to compose, morphology_from_string, the task and PPO configs
and the CLI parser either works as documented or is refused with a ValueError (argparse: exit 2
with one line), never anything else."""

from __future__ import annotations

import dataclasses

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from m2oe.cli import checks, parse
from m2oe.core.learn.config import PPOConfig, from_dict, to_dict
from m2oe.core.task.config import TaskConfig
from m2oe.core.task.observations import obs_dim
from m2oe.morph import compose, morphology_from_string
from m2oe.morph.compose import TOPOLOGIES

FAST = settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
anything = st.one_of(
    st.none(),
    st.booleans(),
    st.integers(-(10**12), 10**12),
    st.floats(allow_nan=True),
    st.text(max_size=8),
    st.lists(st.floats(-5, 5), max_size=4),
)


@FAST
@given(
    names=st.lists(st.sampled_from(["arm", "arm", "leg", "", "ARM"]), max_size=10),
    topology=st.one_of(st.none(), st.sampled_from([*TOPOLOGIES, "ring"])),
)
def test_compose_builds_what_it_documents_or_refuses(names, topology):
    try:
        m = compose(names, topology)
    except ValueError:
        valid_names = 1 <= len(names) <= 8 and set(names) == {"arm"}
        assert not valid_names or topology is not None  # only a topology that does not fit may refuse valid modules
        return
    assert set(names) == {"arm"} and 1 <= len(names) <= 8
    assert m.num_modules == len(names) and m.action_dim == 9 * len(names)
    assert obs_dim(m) == obs_dim(morphology_from_string(",".join(names) + (f":{m.topology}")))


@FAST
@given(text=st.text(alphabet="arm,:chainstrsgle ", max_size=30))
def test_morphology_from_string_returns_a_morphology_or_a_value_error(text):
    try:
        m = morphology_from_string(text)
    except ValueError as exc:
        assert str(exc)
        return
    assert m.num_modules >= 1


def _fields(cls: type) -> list[str]:
    return [f.name for f in dataclasses.fields(cls)]


@pytest.mark.slow
@FAST
@given(data=st.data())
def test_ppo_config_accepts_or_names_the_field(data):
    name = data.draw(st.sampled_from(_fields(PPOConfig)))
    value = data.draw(anything)
    try:
        cfg = PPOConfig(**{name: value})
    except ValueError as exc:
        assert f"PPOConfig.{name}" in str(exc) or name in str(exc)
        return
    assert from_dict(PPOConfig, to_dict(cfg)) == cfg  # what is accepted round-trips through config.json


@FAST
@given(data=st.data())
def test_task_config_accepts_or_refuses_with_a_value_error(data):
    section = data.draw(st.sampled_from(_fields(TaskConfig)))
    default = getattr(TaskConfig(), section)
    if dataclasses.is_dataclass(default):
        field = data.draw(st.sampled_from(_fields(type(default))))
        value = {field: data.draw(anything)}
    else:
        value = data.draw(anything)
    try:
        cfg = TaskConfig(**{section: value})
    except (ValueError, TypeError) as exc:  # TypeError: a field that takes no such value at all
        assert str(exc)
        return
    assert TaskConfig(**dataclasses.asdict(cfg)) == cfg


OPTIONS = [
    "--envs",
    "--iterations",
    "--device",
    "--backend",
    "--out",
    "--seed",
    "--save-every",
    "--policy",
    "--morphs",
    "--keep-checkpoints",
    "--max-minutes",
    "--resume",
    "--force",
    "--steps",
    "--terrain",
]
VALUES = st.one_of(
    st.integers(-5, 10**10).map(str),
    st.sampled_from(
        [
            "cpu",
            "cuda:7",
            "tpu",
            "newton",
            "nope",
            "",
            "m2oe",
            "minimal",
            "arm,arm",
            "flat",
            "/nonexistent/x",
            "nan",
            "-1",
        ]
    ),
)


@FAST
@given(
    command=st.sampled_from(["train", "eval", "report", "play", "compose", "backends"]),
    tokens=st.lists(st.one_of(st.sampled_from(OPTIONS), VALUES), max_size=8),
)
def test_the_parser_and_the_checks_accept_or_refuse_in_one_line(command, tokens, capsys):
    argv = [command, *(["x.pt"] if command in ("eval", "play") else ["r"] if command == "report" else []), *tokens]
    try:
        parser, args = parse(argv)
    except SystemExit as exc:
        err = capsys.readouterr().err.strip().splitlines()
        assert exc.code == 2 and len(err) == 1 and err[0].startswith(f"m2oe {command}: error:"), err
        return
    try:
        checks.validate(args, parser.subcommands[command])
    except ValueError as exc:
        assert "\n" not in str(exc) and str(exc)


def test_the_property_tests_can_fail():
    """A refusal that is not a ValueError would escape the handlers above."""
    parser, args = parse(["train", "--envs", "-1"])
    with pytest.raises(ValueError, match="--envs -1: expected a positive integer"):
        checks.validate(args, parser.subcommands["train"])
