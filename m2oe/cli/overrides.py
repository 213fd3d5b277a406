"""Config overrides without editing code: dotted ``--set`` overrides and ``--config`` files.

Isaac Lab users set any field with Hydra (``env.rewards.x.weight=…``), mjlab users with tyro; here
OmegaConf does the same over the config dataclasses (the policy kind's own config, ``PPOConfig``,
``RunnerConfig``, ``TaskConfig``).  The dataclasses stay the schema and the validators: a section
is the dataclass's fields as a struct-mode OmegaConf tree (so a key it lacks is refused, naming the
keys it has), OmegaConf parses values (``0.1``, ``true``, ``null``, ``[64, 64]``, ``${ppo.gamma}``)
and merges the layers in order, and the merged dict is handed back to the dataclass, whose
``__post_init__`` refuses a bad value in one line naming the field, the value and what is allowed.

Not ``OmegaConf.structured``: its type system has no ``NamedTuple`` (``CommandsConfig.fixed_command``)
and would check types with multi-line messages of its own, before the dataclasses' better ones.

Config files are TOML (``.toml``) or YAML (``.yaml``/``.yml``), one table per section::

    [ppo]
    entropy_coef = 0.001
    [task.actions]
    arm_scale = 0.1

TOML has no null: switch physics randomization off with ``--set task.randomization=null``.

``task.rewards`` is a mapping of named terms (:mod:`m2oe.core.task.terms`): ``--set
task.rewards.lin_vel_z.weight=0`` switches a term off, ``task.rewards.track_lin_vel_xy.params.sigma=0.3``
changes a parameter, and ``task.rewards.NAME.func=package.module:function`` (with ``.weight`` and
``.params.…``) adds a term.
"""

from __future__ import annotations

import dataclasses
import difflib
import json
import sys
import types
import typing
from collections.abc import Mapping
from pathlib import Path
from typing import Any, Sequence

import yaml
from omegaconf import DictConfig, OmegaConf
from omegaconf.errors import ConfigKeyError, OmegaConfBaseException

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover - Python 3.10
    import tomli as tomllib

CONFIG_SUFFIXES = (".toml", ".yaml", ".yml")
Layer = tuple[str, dict[str, Any]]
"""One source of overrides: its name in error messages (``--set ppo.lam=0.9``, ``--config run.toml``)
and the nested dict it sets."""


def _one_line(exc: BaseException) -> str:
    return str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__


def read_config_file(path: Path) -> Layer:
    """The sections a TOML or YAML file sets, refused in one line if it cannot be read as such."""
    source = f"--config {str(path)!r}"
    if path.suffix not in CONFIG_SUFFIXES:
        raise ValueError(f"{source}: expected a {', '.join(CONFIG_SUFFIXES)} file")
    if not path.is_file():
        raise ValueError(f"{source}: no such file")
    try:
        if path.suffix == ".toml":
            data: Any = tomllib.loads(path.read_text())
        else:
            data = OmegaConf.to_container(OmegaConf.load(path))
    except (tomllib.TOMLDecodeError, yaml.YAMLError, OmegaConfBaseException, UnicodeDecodeError) as exc:
        raise ValueError(f"{source} cannot be parsed: {' '.join(str(exc).split())}") from exc
    if not isinstance(data, dict):
        raise ValueError(f"{source} holds a {type(data).__name__}; expected a table of sections")
    return source, data


def parse_dotlist(items: Sequence[str]) -> list[Layer]:
    """One layer per ``KEY=VALUE`` item, in order (a later item wins), the value parsed by OmegaConf."""
    layers = []
    for item in items:
        source = f"--set {item}"
        key, sep, _ = item.partition("=")
        if not sep or "" in key.split("."):
            raise ValueError(f"--set {item!r}: expected KEY=VALUE, e.g. ppo.entropy_coef=0.001")
        try:
            layers.append((source, OmegaConf.to_container(OmegaConf.from_dotlist([item]))))
        except (yaml.YAMLError, OmegaConfBaseException) as exc:
            raise ValueError(f"--set {item!r}: the value cannot be parsed ({' '.join(str(exc).split())})") from exc
    return layers


def _tree(configs: dict[str, Any]) -> DictConfig:
    """``{section: dataclass}`` as an OmegaConf tree of the values config.json holds (a JSON round
    trip: OmegaConf takes no NamedTuple such as ``FixedCommand``; every tuple becomes a list)."""
    return OmegaConf.create(json.loads(json.dumps({name: dataclasses.asdict(cfg) for name, cfg in configs.items()})))


def _unknown_key(source: str, exc: ConfigKeyError) -> str:
    parent = exc.parent_node
    known = list(parent.keys()) if isinstance(parent, DictConfig) else []
    where = exc.full_key.rpartition(".")[0] or "the config"
    close = difflib.get_close_matches(str(exc.key), [str(k) for k in known], n=1)
    hint = f"; did you mean {close[0]!r}?" if close else ""
    return f"{source}: unknown key {exc.full_key!r}; {where} has the keys {known}{hint}"


def _check_sections(cls: type, data: Any, path: str) -> None:
    """A sub-config may not be replaced by a plain value (its dataclass would not name the key);
    ``null`` is allowed where the field admits None (``task.randomization``)."""
    if not isinstance(data, dict):
        raise ValueError(
            f"{path} is a section with the keys {[f.name for f in dataclasses.fields(cls)]}, "
            f"got {data!r}; set one of its keys, e.g. {path}.{dataclasses.fields(cls)[0].name}=…"
        )
    hints = typing.get_type_hints(cls)
    for f in dataclasses.fields(cls):
        if typing.get_origin(hints[f.name]) is dict:  # a mapping of named terms: its owner checks each
            continue
        options = typing.get_args(hints[f.name]) or (hints[f.name],)
        sub = next((t for t in options if dataclasses.is_dataclass(t)), None)
        if sub is None and isinstance(data[f.name], (list, dict)) and not _container(hints[f.name]):
            raise ValueError(
                f"{path}.{f.name} = {data[f.name]!r} is invalid; expected a single value, not a "
                f"{type(data[f.name]).__name__}"
            )
        if sub is None or (data[f.name] is None and type(None) in options):
            continue
        _check_sections(sub, data[f.name], f"{path}.{f.name}")


def _open_mappings(cfg: Any, node: DictConfig) -> None:
    """Let the mappings of named terms (``task.rewards``) take new names, while each term keeps
    its own keys: ``task.rewards.mine.func=…`` adds a term, ``task.rewards.lin_vel_z.wieght`` is refused.
    A mapping of plain values (``task.commands.morph_ranges``) takes any keys; its owner checks them."""
    hints = typing.get_type_hints(type(cfg))
    for f in dataclasses.fields(cfg):
        value = getattr(cfg, f.name)
        if typing.get_origin(hints[f.name]) is dict and not dataclasses.is_dataclass(typing.get_args(hints[f.name])[1]):
            OmegaConf.set_struct(node[f.name], False)
        elif isinstance(value, dict) and value and all(dataclasses.is_dataclass(v) for v in value.values()):
            OmegaConf.set_struct(node[f.name], False)
            for key in value:
                OmegaConf.set_struct(node[f.name][key], True)
        elif dataclasses.is_dataclass(value):
            _open_mappings(value, node[f.name])


def _container(hint: Any) -> bool:
    """Whether a field of type ``hint`` may hold a list, tuple or mapping (or anything)."""
    kind = typing.get_origin(hint) or hint
    if kind is typing.Union or kind is types.UnionType:
        return any(map(_container, typing.get_args(hint)))
    return hint is Any or (isinstance(kind, type) and issubclass(kind, (list, tuple, dict, Mapping)))


def apply(configs: dict[str, Any], layers: Sequence[Layer]) -> dict[str, Any]:
    """``configs`` (``{section: dataclass instance}``) with every layer merged over it in order,
    rebuilt (and so validated) by the dataclasses.  Every refusal is one ``ValueError`` line."""
    merged = _tree(configs)
    OmegaConf.set_struct(merged, True)  # a key the dataclass lacks is an error, not a new field
    for name, cfg in configs.items():
        _open_mappings(cfg, merged[name])
    for source, layer in layers:
        try:
            merged = OmegaConf.merge(merged, layer)
        except ConfigKeyError as exc:
            raise ValueError(_unknown_key(source, exc)) from exc
        except OmegaConfBaseException as exc:
            raise ValueError(f"{source}: {_one_line(exc)}") from exc
        except TypeError as exc:  # a list where a section goes (`ppo=[1]`): OmegaConf cannot merge them
            raise ValueError(
                f"{source}: {_one_line(exc)}; a section is set by its keys, e.g. ppo.entropy_coef=0.001"
            ) from exc
    try:
        plain = OmegaConf.to_container(merged, resolve=True)
    except OmegaConfBaseException as exc:  # a ${...} that names no key
        raise ValueError(f"{exc.full_key}: {_one_line(exc)}") from exc
    assert isinstance(plain, dict)
    for name, cfg in configs.items():
        _check_sections(type(cfg), plain[name], name)
    return {name: _build(name, type(cfg), plain[name]) for name, cfg in configs.items()}


def _build(name: str, cls: type, data: dict[str, Any]) -> Any:
    """The dataclass of section ``name``; its validator's message is prefixed with the section,
    which it does not know (``task: ActionsConfig.arm_scale = -1 is invalid; …``)."""
    try:
        return cls(**data)
    except ValueError as exc:
        raise ValueError(f"{name}: {exc}") from exc


def to_yaml(configs: dict[str, Any]) -> str:
    """``configs`` as YAML, which ``--config FILE.yaml`` reads back."""
    return OmegaConf.to_yaml(_tree(configs))
