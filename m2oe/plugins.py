"""Loading what other packages register through entry points (backends, terrains, rewards, policy
kinds, module types): one import guard and one check of what was loaded, for every registry, and
one rule for a name registered twice (:func:`registrations`).

It imports nothing of m2oe, so every room may use it (``morph`` too, the lowest).
"""

from __future__ import annotations

from dataclasses import dataclass
from importlib import metadata
from typing import Any


def is_builtin(ep: metadata.EntryPoint) -> bool:
    """Whether ``ep`` is m2oe's own registration (its module lives in the ``m2oe`` package)."""
    module = ep.value.partition(":")[0].strip()
    return module == "m2oe" or module.startswith("m2oe.")


@dataclass(frozen=True)
class Registrations:
    """The usable entry point of each name, the names refused as ambiguous (with why), and
    warnings about duplicates that were resolved in favour of the built-in registration."""

    entry_points: dict[str, metadata.EntryPoint]
    refused: dict[str, str]
    warnings: list[str]


def registrations(group: str, what: str) -> Registrations:
    """Every name registered in the entry-point ``group`` (of ``what``: "backend", "terrain",
    "reward"), with duplicates resolved (built-in wins) or refused."""
    by_name: dict[str, dict[str, metadata.EntryPoint]] = {}
    for ep in metadata.entry_points(group=group):
        by_name.setdefault(ep.name, {}).setdefault(ep.value, ep)  # one package seen twice is not a clash
    found: dict[str, metadata.EntryPoint] = {}
    refused: dict[str, str] = {}
    warnings: list[str] = []
    for name, eps in by_name.items():
        if len(eps) == 1:
            found[name] = next(iter(eps.values()))
            continue
        builtin = [ep for ep in eps.values() if is_builtin(ep)]
        if builtin:
            found[name] = builtin[0]
            others = sorted(v for v in eps if v != builtin[0].value)
            warnings.append(
                f"{what} name {name!r} is also registered by {others}; "
                f"the built-in {builtin[0].value!r} is used (uninstall or rename the other)"
            )
        else:
            refused[name] = f"{what} name {name!r} is registered twice, by {sorted(eps)}; uninstall one of them"
    return Registrations(found, refused, warnings)


def _shown(value: Any) -> str:
    if isinstance(value, type):
        return f"the class {value.__qualname__}"
    kind = type(value).__name__
    return f"{'an' if kind[0].lower() in 'aeiou' else 'a'} {kind}"


def load_plugin(
    ep: metadata.EntryPoint,
    expected: type,
    noun: str,
    error: type[Exception] = ImportError,
    subclass: bool = False,
    name_attr: str | None = None,
) -> Any:
    """What ``ep`` holds: an instance of ``expected`` (with ``subclass``, a subclass of it) whose
    ``name_attr``, if given, is the entry point's name.  Anything else, and anything the plugin's
    import raises (``SystemExit`` too: a plugin must not end the process; only the user's
    ``KeyboardInterrupt`` goes through), is one ``error`` line naming the ``noun`` and the plugin."""
    try:
        value = ep.load()
    except KeyboardInterrupt:
        raise
    except BaseException as exc:
        raise error(f"{noun} {ep.name!r} ({ep.value}) failed to import: {type(exc).__name__}: {exc}") from exc
    fits = isinstance(value, type) and issubclass(value, expected) if subclass else isinstance(value, expected)
    if not fits:
        wanted = f"a {expected.__name__} subclass" if subclass else f"a {expected.__name__}"
        raise error(f"{noun} {ep.name!r} points at {ep.value}, which is {_shown(value)}, not {wanted}")
    if name_attr is not None and getattr(value, name_attr) != ep.name:
        raise error(
            f"{noun} {ep.name!r} points at {ep.value}, whose {name_attr} is {getattr(value, name_attr)!r}; "
            "they must agree"
        )
    return value
