"""Fuzzing what users and files feed in (issue 23.3, 23.4): every number of every config refuses
NaN and infinities, and a trajectory file of any shape, dtype or content is either a recording
that can be fitted in bounded time or one ``ValueError`` line, never another exception.

``inf`` used to pass ``> 0``: ``ppo.learning_rate = inf`` trained a run of NaN losses."""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from m2oe.backends.spec import PhysicsRandomization
from m2oe.core.learn.config import PPOConfig, RunnerConfig
from m2oe.core.learn.policies import POLICIES
from m2oe.core.task.config import TaskConfig

EXAMPLE = Path(__file__).resolve().parents[1] / "examples" / "minimal_trajectory.npz"
FUZZ = settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])


def number_fields(cls: type, prefix: str = "") -> list[tuple[str, type, str]]:
    """``(owner, class, field)`` of every number-valued field of ``cls`` and its sub-configs."""
    found = []
    for f in dataclasses.fields(cls):
        default = f.default_factory() if f.default_factory is not dataclasses.MISSING else f.default
        if dataclasses.is_dataclass(default):
            found += number_fields(type(default), f"{prefix}{f.name}.")
        elif isinstance(default, (int, float)) and not isinstance(default, bool):
            found.append((f"{prefix}{f.name}", cls, f.name))
    return found


NUMBERS = [
    entry
    for cls in (*(spec.config for spec in POLICIES.values()), PPOConfig, RunnerConfig, TaskConfig, PhysicsRandomization)
    for entry in number_fields(cls)
]


def test_every_config_has_number_fields_to_check():
    assert {"learning_rate", "init_noise_std", "desired_kl", "clip_param", "max_grad_norm", "seed"} <= {
        name for _, _, name in NUMBERS
    } and any(key == "actions.arm_scale" for key, _, _ in NUMBERS)


@pytest.mark.parametrize("key, cls, name", NUMBERS, ids=[f"{c.__name__}.{k}" for k, c, _ in NUMBERS])
@pytest.mark.parametrize("value", [math.nan, math.inf, -math.inf])
def test_no_config_number_accepts_nan_or_infinity(key, cls, name, value):
    with pytest.raises(ValueError, match=name):
        cls(**{name: value})


@pytest.fixture(scope="module")
def recording_class():
    from m2oe.backends.newton.calibration import MAX_SAMPLE_INTERVAL, Recording

    return Recording, MAX_SAMPLE_INTERVAL


ARRAYS = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True).map(np.float64),
    st.lists(st.floats(-1e3, 1e3), min_size=0, max_size=12).map(np.array),
    st.sampled_from([np.zeros(()), np.zeros((11, 1, 9)), np.arange(11) * 100.0, np.array(["x"]), np.array([1j])]),
    st.integers(-5, 5).map(lambda n: np.full((11, 3), n)),
)
KEYS = ["time", "root_pos", "root_quat", "joint_pos", "actions", "root_vel0", "joint_vel0", "gravity", "morphology"]
KEYS += ["true_wheel_friction", "true_body_mass", "body"]


@FUZZ
@given(changes=st.dictionaries(st.sampled_from(KEYS), st.one_of(st.none(), ARRAYS), max_size=3))
def test_a_fuzzed_trajectory_loads_or_is_one_value_error(changes, recording_class, tmp_path):
    Recording, max_interval = recording_class
    data = dict(np.load(EXAMPLE))
    for key, value in changes.items():
        if value is None:
            data.pop(key, None)
        else:
            data[key] = value
    path = tmp_path / "fuzzed.npz"
    np.savez(path, **data)
    try:
        recording = Recording.load(path)
    except ValueError as exc:
        assert str(exc) and "\n" not in str(exc)
        return
    assert 0 < recording.control_dt <= max_interval  # bounded work: at most 50 physics steps per sample
    assert all(np.isfinite(getattr(recording, k)).all() for k in ("time", "root_pos", "joint_pos", "actions"))
    assert math.isfinite(recording.gravity) and recording.gravity > 0
