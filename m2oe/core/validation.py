"""Validators for config dataclasses: each raises ``ValueError`` naming the owner, the field, the
value and what was expected, so a typo on the command line fails before a scene is built."""

from __future__ import annotations

from typing import Any


def check(owner: str, name: str, value: Any, ok: bool, expected: str) -> None:
    if not ok:
        raise ValueError(f"{owner}.{name} = {value!r} is invalid; expected {expected}")


def integer(owner: str, name: str, value: Any) -> None:
    check(owner, name, value, isinstance(value, int) and not isinstance(value, bool), "an integer")


def positive_int(owner: str, name: str, value: Any) -> None:
    ok = isinstance(value, int) and not isinstance(value, bool) and value >= 1
    check(owner, name, value, ok, "a positive integer")


def positive(owner: str, name: str, value: Any) -> None:
    ok = isinstance(value, (int, float)) and not isinstance(value, bool) and value > 0
    check(owner, name, value, ok, "a number > 0")


def non_negative(owner: str, name: str, value: Any) -> None:
    ok = isinstance(value, (int, float)) and not isinstance(value, bool) and value >= 0
    check(owner, name, value, ok, "a number >= 0")


def unit_interval(owner: str, name: str, value: Any) -> None:
    ok = isinstance(value, (int, float)) and not isinstance(value, bool) and 0 <= value <= 1
    check(owner, name, value, ok, "a number in [0, 1]")
