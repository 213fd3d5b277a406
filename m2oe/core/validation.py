"""Validators for config dataclasses: each raises ``ValueError`` naming the owner, the field, the
value and what was expected, so a typo on the command line fails before a scene is built.

Every number must be finite: ``inf`` passed ``> 0`` once and trained a run of NaN losses."""

from __future__ import annotations

import dataclasses
import math
from typing import Any

SEED_RANGE = (0, 2**32 - 1)  # what NumPy's seed accepts (torch's and Warp's take more)


def check(owner: str, name: str, value: Any, ok: bool, expected: str) -> None:
    if not ok:
        raise ValueError(f"{owner}.{name} = {value!r} is invalid; expected {expected}")


def integer(owner: str, name: str, value: Any) -> None:
    check(owner, name, value, isinstance(value, int) and not isinstance(value, bool), "an integer")


def positive_int(owner: str, name: str, value: Any) -> None:
    ok = isinstance(value, int) and not isinstance(value, bool) and value >= 1
    check(owner, name, value, ok, "a positive integer")


def finite(value: Any) -> bool:
    """A real number (no bool) that is neither NaN nor infinite."""
    return isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)


def positive(owner: str, name: str, value: Any) -> None:
    check(owner, name, value, finite(value) and value > 0, "a finite number > 0")


def positive_at_most(owner: str, name: str, value: Any, high: float) -> None:
    """``value`` in (0, ``high``]: where physics or the method bounds a number, a value far past
    the bound (a learning rate of 1e30, gravity of 1e308) is a typo, not an experiment."""
    ok = finite(value) and 0 < value <= high
    check(owner, name, value, ok, f"a finite number in (0, {high:g}]")


def non_negative(owner: str, name: str, value: Any) -> None:
    check(owner, name, value, finite(value) and value >= 0, "a finite number >= 0")


def valid_seed(owner: str, name: str, value: Any) -> None:
    low, high = SEED_RANGE
    ok = isinstance(value, int) and not isinstance(value, bool) and low <= value <= high
    check(owner, name, value, ok, f"an integer in [{low}, {high}]")


def unit_interval(owner: str, name: str, value: Any) -> None:
    ok = isinstance(value, (int, float)) and not isinstance(value, bool) and 0 <= value <= 1
    check(owner, name, value, ok, "a number in [0, 1]")


def from_fields(cls: type, data: Any) -> Any:
    """``cls(**data)`` for a config dataclass, refusing a value that is no dict of its fields and
    unknown field names (a typo or a file of another version) with one line."""
    if not isinstance(data, dict):
        raise ValueError(f"expected a dict of {cls.__name__} fields, got {data!r}")
    known = {f.name for f in dataclasses.fields(cls)}
    unknown = sorted(map(str, set(data) - known))
    if unknown:
        raise ValueError(f"{cls.__name__} has no field(s) {unknown}; known fields are {sorted(known)}")
    return cls(**data)
