"""Checkpoints: their files, RNG capture, and refusing a checkpoint that belongs to another run.

A checkpoint is written all or nothing (:mod:`m2oe.core.io`: a temporary file in its own
directory, fsynced and renamed over the target), so a crash mid-write leaves the previous
checkpoint intact rather than a truncated one.
It records the policy kind, the policy config and the morphology names; loading it for a
different policy or morphology set is refused with both named, before any tensor is touched.

A write killed mid-way (``kill -9``, power loss) leaves only its temporary file
(``.model_000100.pt.<random>.tmp``); :func:`remove_interrupted_writes` deletes those when the run
starts again.  A checkpoint damaged some other way (truncated by a copy, overwritten by hand) is
found by :func:`checkpoint_problem`, which says why it cannot be resumed from.
"""

from __future__ import annotations

import math
import pickle
import random
import re
import warnings
import zipfile
from pathlib import Path
from typing import Any, Callable

import numpy as np
import torch

from m2oe.core.learn.policies import PolicyConfig, policy_config_from_dict

CHECKPOINT_PATTERN = re.compile(r"model_(\d+)\.pt$")
# The temporary files m2oe.core.io names for the files `m2oe train` writes into its run
# directory: only these are a killed run's leftovers (a user's ``.notes.20241217.tmp`` is not).
TEMP_PATTERN = re.compile(r"\.(?:model_\d+\.pt|config\.json|progress\.csv|report\.md)\.[a-z0-9_]{8}\.tmp")
DAMAGED_SUFFIX = ".damaged"  # a damaged checkpoint set aside keeps its name plus this, so it is never resumed
RESUME_KEYS = (
    "iteration",
    "policy_kind",
    "policy_config",
    "morph_names",
    "dims",
    "model",
    "normalizer",
    "ppo",
    "world_size",
    "local_states",
)


def checkpoint_path(run_dir: Path | str, iteration: int) -> Path:
    return Path(run_dir) / f"model_{iteration:06d}.pt"


def checkpoints(run_dir: Path | str) -> list[Path]:
    """Every ``model_<iteration>.pt`` in ``run_dir``, oldest iteration first."""
    found = [(int(m.group(1)), p) for p in Path(run_dir).glob("model_*.pt") if (m := CHECKPOINT_PATTERN.search(p.name))]
    return [p for _, p in sorted(found)]


def holds_run(path: Path | str) -> bool:
    """Whether ``path`` holds a training run's record (a config, a progress log or a checkpoint),
    which a new run must not write over."""
    path = Path(path)
    return (path / "config.json").exists() or (path / "progress.csv").exists() or bool(checkpoints(path))


def latest_checkpoint(run_dir: Path | str) -> Path:
    """The checkpoint of the highest iteration in ``run_dir``."""
    found = checkpoints(run_dir)
    if not found:
        raise ValueError(f"no checkpoint (model_<iteration>.pt) in run directory {str(run_dir)!r}")
    return found[-1]


def remove_interrupted_writes(run_dir: Path | str) -> list[Path]:
    """Delete the temporary files of writes that were killed before their rename; returns them.

    Only call this when no other process writes into ``run_dir`` (the run holds its lock)."""
    removed = [p for p in Path(run_dir).glob(".*.tmp") if TEMP_PATTERN.fullmatch(p.name) and p.is_file()]
    for p in removed:
        p.unlink(missing_ok=True)
    return removed


def _tensor_dict(value: Any) -> bool:
    return isinstance(value, dict) and all(isinstance(t, torch.Tensor) for t in value.values())


def _count(value: Any, positive: bool = False) -> bool:
    return isinstance(value, int) and not isinstance(value, bool) and value >= (1 if positive else 0)


DIM_KEYS = ("max_modules", "module_obs_dim", "general_obs_dim", "action_dim", "critic_obs_dim")


def network_dims(dims: dict[str, Any]) -> dict[str, int]:
    """The sizes the policy's networks are built for, from a checkpoint's ``dims`` (which also
    record the token layout: :func:`m2oe.core.task.layout.layout_from_dims`)."""
    return {k: int(dims[k]) for k in DIM_KEYS}


# What each entry of a checkpoint must be, so that a file edited or written by something else is
# refused with one line instead of failing deep inside loading.
FIELD_CHECKS: dict[str, tuple[Callable[[Any], bool], str]] = {
    "iteration": (_count, "an integer >= 0"),
    "policy_kind": (lambda v: isinstance(v, str), "a policy kind's name"),
    "policy_config": (lambda v: isinstance(v, dict), "a dict of a policy kind's config fields"),
    "morph_names": (
        lambda v: isinstance(v, list) and bool(v) and all(isinstance(m, str) for m in v),
        "a non-empty list of morphology names",
    ),
    "dims": (
        lambda v: isinstance(v, dict) and all(_count(v.get(k)) for k in DIM_KEYS),
        f"a dict of the integers {list(DIM_KEYS)}",
    ),
    "model": (_tensor_dict, "a dict of tensors (a state_dict)"),
    "normalizer": (lambda v: v is None or _tensor_dict(v), "None or a dict of tensors"),
    "ppo": (lambda v: isinstance(v, dict) and isinstance(v.get("optimizer"), dict), "a dict with the optimizer state"),
    "world_size": (lambda v: _count(v, positive=True), "an integer >= 1"),
    "local_states": (
        lambda v: (
            isinstance(v, list) and all(isinstance(s, dict) and {"rng", "env", "obs", "episodes"} <= set(s) for s in v)
        ),
        "a list of per-process states",
    ),
}


class NonFiniteStateError(ValueError):
    """A checkpoint about to be written holds a non-finite number (a diverged run)."""


def nonfinite_entry(value: Any, where: str) -> tuple[str, str] | None:
    """The first entry of ``value`` (nested dicts, lists and tuples of tensors and numbers), named
    by its dotted path under ``where``, that holds a non-finite number (NaN, inf) or a tensor that
    is not a dense one of real numbers (meta, sparse): ``(path, what is wrong)``, or None."""
    if isinstance(value, torch.Tensor):
        if value.layout != torch.strided or value.is_meta or value.is_quantized:
            return where, f"is a {'meta' if value.is_meta else str(value.layout)} tensor, not a dense one"
        if not (value.is_floating_point() or value.is_complex()):
            return None
        bad = int((~torch.isfinite(value)).sum())
        return (where, f"holds {bad:,} non-finite values (NaN or inf: the run diverged)") if bad else None
    if isinstance(value, float):
        return None if math.isfinite(value) else (where, f"is {value!r}")
    if isinstance(value, dict):
        items: Any = value.items()
    elif isinstance(value, (list, tuple)):
        items = enumerate(value)
    else:
        return None
    for key, item in items:
        found = nonfinite_entry(item, f"{where}.{key}" if where else str(key))
        if found is not None:
            return found
    return None


def contents_problem(ckpt: Any, keys: tuple[str, ...]) -> str | None:
    """Why the loaded ``ckpt`` is not what ``m2oe train`` writes (for the entries ``keys``), or None;
    a non-finite number anywhere in them (weights, optimizer state, learning rate, normalizer, env
    state: a diverged run) counts as damage too, named by its entry."""
    if not isinstance(ckpt, dict):
        return f"it is not a checkpoint of `m2oe train` (it holds a {type(ckpt).__name__}, not a dict)"
    missing = [k for k in keys if k not in ckpt]
    if missing:
        return f"it is not a checkpoint of `m2oe train` (it lacks {missing})"
    for key in keys:
        ok, expected = FIELD_CHECKS[key]
        if not ok(ckpt[key]):
            shown = repr(ckpt[key])
            return f"its {key!r} is {shown if len(shown) < 60 else shown[:57] + '...'}; expected {expected}"
    found = nonfinite_entry({k: ckpt[k] for k in keys}, "")
    if found is not None:
        return f"its {found[0]} {found[1]}"
    return None


def checkpoint_problem(path: Path | str) -> str | None:
    """Why the checkpoint at ``path`` cannot be resumed from, or None if it reads whole."""
    path = Path(path)
    try:
        size = path.stat().st_size
        if size == 0:
            return "it is empty (0 bytes)"
        ckpt = load_checkpoint(path)
    except UnsafeCheckpointError as exc:
        return exc.reason
    except Exception as exc:  # truncated zip, garbage, unpickling: all mean "cannot be read"
        first_line = (str(exc).strip().splitlines() or [""])[0]
        return f"it cannot be read ({type(exc).__name__}: {first_line})"
    return contents_problem(ckpt, RESUME_KEYS)


def newest_intact_checkpoint(run_dir: Path | str) -> tuple[Path | None, list[tuple[Path, str]]]:
    """The newest checkpoint of ``run_dir`` that reads whole (None if none does), and each newer
    damaged one with why it is damaged, newest first."""
    damaged = []
    for path in reversed(checkpoints(run_dir)):
        problem = checkpoint_problem(path)
        if problem is None:
            return path, damaged
        damaged.append((path, problem))
    return None, damaged


def set_aside(path: Path) -> Path:
    """Rename a damaged checkpoint so that no later resume picks it (it is kept, not deleted)."""
    target = path.with_name(path.name + DAMAGED_SUFFIX)
    path.replace(target)
    return target


def prune_checkpoints(run_dir: Path | str, keep: int) -> None:
    """Delete all but the ``keep`` newest checkpoints (``keep`` 0: delete none)."""
    if keep > 0:
        for old in checkpoints(run_dir)[:-keep]:
            old.unlink(missing_ok=True)


def capture_rng_state() -> dict[str, Any]:
    """Python, NumPy, torch CPU and (if used) the current CUDA device's generator states, as plain
    data and tensors only (NumPy's key becomes a list of ints), so that a checkpoint loads with
    ``torch.load(weights_only=True)``."""
    numpy_state = np.random.get_state(legacy=False)
    numpy_state["state"] = {**numpy_state["state"], "key": numpy_state["state"]["key"].tolist()}
    state: dict[str, Any] = {
        "python": random.getstate(),
        "numpy": numpy_state,
        "torch": torch.get_rng_state(),
    }
    if torch.cuda.is_available() and torch.cuda.is_initialized():
        state["cuda"] = torch.cuda.get_rng_state()
    return state


def restore_rng_state(state: dict[str, Any]) -> None:
    """Undo :func:`capture_rng_state`; NumPy's state may also be the legacy tuple of older checkpoints."""
    random.setstate(state["python"])
    numpy_state = state["numpy"]
    if isinstance(numpy_state, dict):
        key = np.asarray(numpy_state["state"]["key"], dtype=np.uint32)
        numpy_state = {**numpy_state, "state": {**numpy_state["state"], "key": key}}
    np.random.set_state(numpy_state)
    torch.set_rng_state(state["torch"])
    if "cuda" in state and torch.cuda.is_available():
        torch.cuda.set_rng_state(state["cuda"])


def check_compatible(checkpoint: dict[str, Any], policy_cfg: PolicyConfig, morph_names: list[str], path: Any) -> None:
    """Refuse a checkpoint of another policy kind, policy config or morphology set."""
    theirs_kind, ours_kind = checkpoint["policy_kind"], policy_cfg.kind
    if theirs_kind != ours_kind:
        raise ValueError(
            f"checkpoint {path} holds a {theirs_kind!r} policy, but this run trains a {ours_kind!r} policy"
        )
    if list(checkpoint["morph_names"]) != list(morph_names):
        raise ValueError(
            f"checkpoint {path} was trained on morphologies {list(checkpoint['morph_names'])}, "
            f"but this run has {list(morph_names)}"
        )
    theirs = policy_config_from_dict(dict(checkpoint["policy_config"]))
    diff = {
        k: (getattr(theirs, k), getattr(policy_cfg, k))
        for k in vars(policy_cfg)
        if getattr(theirs, k) != getattr(policy_cfg, k)
    }
    if diff:
        detail = ", ".join(f"{k}: checkpoint {a!r} vs this run {b!r}" for k, (a, b) in diff.items())
        raise ValueError(f"checkpoint {path} has another policy configuration ({detail})")


class UnsafeCheckpointError(ValueError):
    """A file holds pickled objects beyond plain data and tensors (a class, a function: code)."""

    def __init__(self, path: Path | str, what: str) -> None:
        self.reason = (
            f"it holds {what}, which is code, not data; m2oe reads checkpoints with "
            "torch.load(weights_only=True) and runs nothing from a file (a checkpoint of `m2oe train` "
            "holds only tensors and plain data)"
        )
        super().__init__(f"{str(path)!r} is no checkpoint m2oe loads: {self.reason}")


# What checkpoints of earlier m2oe versions hold beyond plain data: NumPy's RNG key as an array.
# Rebuilding an array calls no code of the file's choosing (its type must itself be allowed).
LEGACY_SAFE_GLOBALS = [np._core.multiarray._reconstruct, np.ndarray, np.dtype, np.dtypes.UInt32DType]


def _torchscript_archive(path: Path | str) -> bool:
    """Whether ``path`` is a zip of TorchScript code (``torch.jit.save``'s ``code/`` and
    ``constants.pkl``), which ``torch.load`` would hand to ``torch.jit.load``."""
    try:
        with zipfile.ZipFile(path) as archive:
            return any(name.endswith("/constants.pkl") for name in archive.namelist())
    except (OSError, zipfile.BadZipFile):
        return False


def load_checkpoint(path: Path | str) -> Any:
    """Read a checkpoint or exported policy with ``torch.load(weights_only=True)``: plain data and
    tensors only, so a file that holds code (a pickle whose ``__reduce__`` calls ``os.system``) is
    refused, before anything in it runs, with :class:`UnsafeCheckpointError`."""
    if _torchscript_archive(path):
        raise ValueError(
            f"{str(path)!r} is a TorchScript module (as `m2oe play --export-jit` writes), not a checkpoint "
            "of `m2oe train`; load it with torch.jit.load"
        )
    try:
        with torch.serialization.safe_globals(LEGACY_SAFE_GLOBALS), warnings.catch_warnings():
            warnings.filterwarnings("ignore", message="Detected pickle protocol")  # a plain pickle: refused below
            return torch.load(path, map_location="cpu", weights_only=True)
    except pickle.UnpicklingError as exc:
        text = str(exc)
        if "weights_only" not in text:
            raise
        code = re.search(r"GLOBAL ([\w.]+)", text)
        if code is not None:
            raise UnsafeCheckpointError(path, code.group(1)) from None
        why = re.search(r"WeightsUnpickler error:\s*([^\n]+)", text)  # garbage, or what plain data never needs
        raise pickle.UnpicklingError(
            f"not a file of tensors and plain data ({why.group(1).strip() if why else 'unreadable pickle'})"
        ) from None
