"""Named task terms as config, as Isaac Lab's ``RewardTermCfg(func, weight, params)`` and
``DoneTermCfg``: a function named by reference, its weight (a reward) or whether it is on (a
termination), and the keyword parameters it is called with.

A term function takes the :class:`~m2oe.core.task.state.TaskState` and its parameters as keywords
and returns an ``[E]`` tensor (bool for a termination)::

    def upright_bonus(s: TaskState, threshold: float = 0.9) -> torch.Tensor:
        return (-s.robot.projected_gravity_b[:, 2] > threshold).float()

A reading the state does not gather comes from the scene's robot groups:
``s.reading("root_lin_vel_w")`` (:class:`~m2oe.core.task.state.TaskState`).

The config holds the function as ``"package.module:function"``, so a term can be named from a TOML
or YAML file or ``--set`` and is recorded in ``config.json``; a Python config may pass the function
itself (it must be importable by that name: defined at a module's top level).  A reward term may
also name a function that a package registers in the entry-point group ``m2oe.rewards``, by its
entry-point name (``func = "upright"``)::

    [project.entry-points."m2oe.rewards"]
    upright = "my_package.rewards:upright_bonus"

As for backends and terrains (:mod:`m2oe.backends.registry`), naming a reward imports that plugin
alone, anything its import raises is one ``ValueError`` line naming it, and a name two plugins
register is refused until one is uninstalled.

Parameters the config leaves out take the function's defaults, so the resolved config lists every one.  Each parameter is
checked against the function's annotation (``float``, ``int``, ``bool``, ``str``, ``tuple``,
``Literal[...]``, ``T | None``), and ``Annotated[T, validator]`` adds a validator ``(owner, name, value)`` of
:mod:`m2oe.core.validation`'s kind.
"""

from __future__ import annotations

import dataclasses
import importlib
import inspect
import types
import typing
from dataclasses import dataclass, field
from functools import lru_cache
from typing import Any, Callable

from m2oe.core.validation import check, finite, from_fields
from m2oe.plugins import registrations

REWARDS_GROUP = "m2oe.rewards"


def _registered(name: str) -> Any:
    regs = registrations(REWARDS_GROUP, "reward")
    if name in regs.refused:
        raise LookupError(regs.refused[name])
    if name not in regs.entry_points:
        raise LookupError(f"no reward is registered as {name!r} in {REWARDS_GROUP}: {sorted(regs.entry_points)}")
    return regs.entry_points[name].load()


@lru_cache(maxsize=None)
def _import(ref: str) -> Any:
    """What ``ref`` names: ``"package.module:attribute"``, or a name registered in ``m2oe.rewards``."""
    if ":" not in ref:
        return _registered(ref)
    module, _, name = ref.partition(":")
    target: Any = importlib.import_module(module)
    for part in name.split("."):
        target = getattr(target, part)
    return target


def resolve(owner: str, ref: str, registered: bool = False) -> Callable[..., Any]:
    """The function ``ref`` (``"package.module:function"``, or where ``registered`` the name of an
    ``m2oe.rewards`` entry point) names; one ``ValueError`` line if none."""
    expected = "'package.module:function', an importable function"
    if registered:
        expected += f", or the name of a function registered in {REWARDS_GROUP}"
    named = isinstance(ref, str) and registered and ref.isidentifier()
    check(owner, "func", ref, named or isinstance(ref, str) and ref.count(":") == 1 and all(ref.split(":")), expected)
    try:
        fn = _import(ref)
    except KeyboardInterrupt:
        raise
    except BaseException as exc:  # a module that fails to import, whatever it raises (SystemExit too)
        raise ValueError(
            f"{owner}.func = {ref!r} cannot be imported ({type(exc).__name__}: {exc}); expected {expected}"
        ) from None
    check(owner, "func", ref, callable(fn), expected)
    return fn


def reference(owner: str, func: Callable[..., Any] | str, registered: bool = False) -> str:
    """``func`` as the ``"module:function"`` string (or the registered name) that resolves back to it."""
    if isinstance(func, str):
        resolve(owner, func, registered)
        return func
    ref = f"{getattr(func, '__module__', '?')}:{getattr(func, '__qualname__', '?')}"
    try:
        same = _import(ref) is func
    except Exception:  # not importable by its own name (a lambda, a closure, a module that fails)
        same = False
    check(owner, "func", func, same, "a function importable by its module and name (defined at a module's top level)")
    return ref


def _checked(owner: str, name: str, value: Any, hint: Any) -> Any:
    """``value`` checked against the annotation ``hint`` (lists become tuples; ``T | None`` takes
    None or a ``T``)."""
    if typing.get_origin(hint) in (typing.Union, types.UnionType) and type(None) in typing.get_args(hint):
        if value is None:
            return None
        (hint,) = [a for a in typing.get_args(hint) if a is not type(None)]
    validators: tuple[Any, ...] = ()
    if typing.get_origin(hint) is typing.Annotated:
        hint, *extra = typing.get_args(hint)
        validators = tuple(extra)
    origin, args = typing.get_origin(hint), typing.get_args(hint)
    if origin is typing.Literal:
        check(owner, name, value, value in args, f"one of {args}")
    elif hint is bool:
        check(owner, name, value, isinstance(value, bool), "True or False")
    elif hint is int:
        check(owner, name, value, isinstance(value, int) and not isinstance(value, bool), "an integer")
    elif hint is float:
        check(owner, name, value, finite(value), "a finite number")
        value = float(value)
    elif hint is str:
        check(owner, name, value, isinstance(value, str), "a string")
    elif hint is tuple or origin is tuple:
        value = tuple(value) if isinstance(value, list) else value
        check(owner, name, value, isinstance(value, tuple), "a list")
    for validate in validators:
        validate(owner, name, value)
    return value


def term_params(owner: str, fn: Callable[..., Any], params: Any) -> dict[str, Any]:
    """``params`` for ``fn``: every keyword parameter after the state, the function's default where
    not given, each checked against its annotation; unknown or missing ones refused in one line."""
    check(owner, "params", params, isinstance(params, dict), "a mapping of parameter names to values")
    signature = inspect.signature(fn)
    names = list(signature.parameters)[1:]
    unknown = sorted(set(params) - set(names))
    if unknown:
        raise ValueError(f"{owner}.params has no parameter(s) {unknown}; the function's parameters are {names}")
    hints = typing.get_type_hints(fn, include_extras=True)
    out = {}
    for name in names:
        default = signature.parameters[name].default
        if name not in params and default is inspect.Parameter.empty:
            raise ValueError(f"{owner}.params lacks {name!r}, which the function requires; its parameters are {names}")
        out[name] = _checked(f"{owner}.params", name, params.get(name, default), hints.get(name, Any))
    return out


def _function_and_params(
    owner: str, func: str | Callable[..., Any], params: Any, registered: bool = False
) -> tuple[str, dict[str, Any]]:
    ref = reference(owner, func, registered)
    return ref, term_params(owner, resolve(owner, ref, registered), params)


@dataclass
class RewardTerm:
    """One reward term: ``weight · func(state, **params) · dt``.  A zero weight switches it off (it is
    then neither computed nor reported).  ``func`` may be the name of an ``m2oe.rewards`` entry point."""

    func: str | Callable[..., Any]
    weight: float = 1.0
    params: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        o = "RewardTerm"
        self.func, self.params = _function_and_params(o, self.func, self.params, registered=True)
        check(o, "weight", self.weight, finite(self.weight), "a finite number")
        self.weight = float(self.weight)

    def __call__(self, state: Any) -> Any:
        """The unweighted term for ``state``."""
        return _import(self.func)(state, **self.params)


@dataclass
class TerminationTerm:
    """One reason to end an episode: ``func(state, **params)``, ``[E]`` bool.  A term that is not
    ``enabled`` ends nothing (and is reported as never having fired)."""

    func: str | Callable[..., Any]
    enabled: bool = True
    params: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        o = "TerminationTerm"
        self.func, self.params = _function_and_params(o, self.func, self.params)
        check(o, "enabled", self.enabled, isinstance(self.enabled, bool), "True or False")

    def __call__(self, state: Any) -> Any:
        return _import(self.func)(state, **self.params)


def named_terms(owner: str, cls: type, value: Any) -> dict[str, Any]:
    """A ``{name: term}`` mapping from terms or dicts of their fields, a bad one refused in one line
    naming it (``TaskConfig.rewards.lin_vel_z: RewardTerm.weight = 'x' is invalid; …``)."""
    if not isinstance(value, dict):
        raise ValueError(f"{owner} = {value!r} is invalid; expected a mapping of term names to {cls.__name__}s")
    known = [f.name for f in dataclasses.fields(cls)]
    terms = {}
    for name, term in value.items():
        where = f"{owner}.{name}"
        if isinstance(term, dict):
            if "func" not in term:
                others = [str(n) for n in value if n != name]
                raise ValueError(
                    f"{where} names no func: it is none of the terms {others}, and a new term needs "
                    "func='package.module:function'"
                )
            try:
                term = from_fields(cls, term)
            except ValueError as exc:
                raise ValueError(f"{where}: {exc}") from None
        elif not isinstance(term, cls):
            raise ValueError(
                f"{where} = {term!r} is invalid; expected a {cls.__name__} or a dict of its fields {known}"
            )
        terms[str(name)] = term
    return terms
