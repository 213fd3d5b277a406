"""Up-front checks of command-line values, run before any scene is built or file written.

Why up front: a wrong device, an unknown backend, an unwritable output path or a size that cannot
fit in memory used to surface only after seconds (or, for ``eval``, minutes) of simulation, and
then as a traceback.  Every check here raises ``ValueError`` with one line naming the option, the
value and what is allowed; :func:`m2oe.cli.main` prints it and exits with status 2.

:func:`validate` applies the checks by argument name (``dest``), so that an option means the same
in every sub-command: ``device``, ``backend``, ``out`` (a directory), ``record`` (a USD file),
``export_onnx`` (an ONNX file), ``export_jit`` (a TorchScript file), ``export_policy``,
``write_trajectory``, ``out_json`` and ``video`` (none replaced without ``--force`` or written
through a symbolic link), ``morphs``, ``envs`` and the other sizes, ``seed`` and the real-valued
options (finite, in range).  ``m2oe compose -o`` checks its own path, whose default depends on the
morphology; ``m2oe train`` checks its memory with its configured sizes
(:func:`m2oe.cli.memory.check_training_memory`); the memory estimates live in :mod:`m2oe.cli.memory`.
"""

from __future__ import annotations

import argparse
import math
import os
import re
import stat
from pathlib import Path
from typing import Any, Sequence

from m2oe.cli.memory import BYTES_PER_FLOAT, check_bytes, check_memory
from m2oe.core.validation import SEED_RANGE

DEVICE_PATTERN = re.compile(r"cpu|cuda(?::(\d+))?")
RECORDING_SUFFIXES = (".usd", ".usda")  # what m2oe.core.eval.recording writes
ONNX_SUFFIXES = (".onnx",)
TORCHSCRIPT_SUFFIXES = (".pt",)
POLICY_SUFFIXES = (".pt",)  # m2oe play --export-policy
TRAJECTORY_SUFFIXES = (".npz",)  # m2oe calibrate --write-trajectory
JSON_SUFFIXES = (".json",)  # m2oe calibrate --out
POSITIVE_SIZES = (
    "envs",
    "iterations",
    "steps",
    "save_every",
    "onnx_batch",
    "onnx_modules",
    "span",
    "horizon",
    "evaluations",
)
NON_NEGATIVE_SIZES = ("keep_checkpoints",)
POSITIVE_NUMBERS = ("spacing", "true_friction", "true_mass", "init_friction", "init_mass", "max_minutes", "timeout")


def flag(parser: argparse.ArgumentParser, dest: str) -> str:
    """The option string of ``dest`` in ``parser`` (``--save-every`` for ``save_every``)."""
    for action in parser._actions:
        if action.dest == dest:
            return action.option_strings[-1] if action.option_strings else dest.upper()
    return "--" + dest.replace("_", "-")


def gravity_argument(value: str) -> float:
    """``--gravity``'s type: ``moon``, ``earth`` or m/s², with the contract's message on a bad value."""
    from m2oe.backends.base import parse_gravity

    try:
        return parse_gravity(value)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


def check_device(option: str, value: str) -> str:
    """``value`` if it names a device torch can use here: ``cpu``, ``cuda``, or ``cuda:N`` that exists."""
    match = DEVICE_PATTERN.fullmatch(value)
    if match is None:
        raise ValueError(f"{option} {value!r} is not a device; expected cpu, cuda or cuda:N")
    if value == "cpu":
        return value
    import torch

    if not torch.cuda.is_available():
        why = "torch was built without CUDA" if torch.version.cuda is None else "no CUDA GPU is visible"
        raise ValueError(f"{option} {value!r}: CUDA is not available on this machine ({why}); use --device cpu")
    count = torch.cuda.device_count()
    if match.group(1) is not None and int(match.group(1)) >= count:
        raise ValueError(f"{option} {value!r}: this machine has {count} CUDA device(s), cuda:0 to cuda:{count - 1}")
    return value


def check_backend(option: str, name: str) -> str:
    """``name`` if a backend of that name is installed (nothing is imported to find out)."""
    from m2oe.backends.registry import available

    names = available()
    if name not in names:
        raise ValueError(
            f"{option} {name!r} is not an installed backend; expected one of {names} (see `m2oe backends`)"
        )
    return name


def _read_only(path: Path) -> bool:
    """No write bit at all (``chmod a-w``) counts as read-only even for root, who could write anyway:
    the owner marked it so, and overwriting it would be a surprise."""
    return not os.access(path, os.W_OK) or not path.stat().st_mode & (stat.S_IWUSR | stat.S_IWGRP | stat.S_IWOTH)


def _writable_directory(option: str, value: Any, directory: Path) -> None:
    if not directory.is_dir():
        raise ValueError(f"{option} {str(value)!r}: {str(directory)!r} is not a directory")
    if _read_only(directory) or not os.access(directory, os.X_OK):
        raise ValueError(f"{option} {str(value)!r}: directory {str(directory)!r} is not writable")


def check_output_dir(option: str, value: Path | str) -> Path:
    """``value`` if it is a writable directory, or one that can be created (its nearest existing
    ancestor is a writable directory)."""
    if str(value) == "":
        raise ValueError(f"{option} '': expected a directory path")
    path = Path(value)
    if path.exists() and not path.is_dir():
        raise ValueError(f"{option} {str(value)!r} is a file; expected a directory (existing or to be created)")
    existing = path
    while not existing.exists():
        existing = existing.parent
    _writable_directory(option, value, existing)
    return path


def check_new_file(option: str, value: Path | str, force: bool) -> Path:
    """``value`` unless it is a symbolic link (writing would change the file it points to, which
    may lie anywhere) or, without ``force``, a file that exists: no command replaces a file it did
    not create unless told to."""
    path = Path(value)
    if path.is_symlink():
        raise ValueError(f"{option} {str(value)!r} is a symbolic link; m2oe writes no file through a link")
    if path.exists() and not force:
        raise ValueError(f"{option} {str(value)!r} exists; choose another name, or pass --force to replace it")
    return path


def check_output_file(option: str, value: Path | str, suffixes: Sequence[str], force: bool) -> Path:
    """``value`` if it names a file with one of ``suffixes`` in an existing writable directory,
    and is not a directory, a read-only file, a symbolic link or (unless ``force``) an existing file."""
    allowed = ", ".join(suffixes)
    if str(value) == "":
        raise ValueError(f"{option} '': expected a file name ending in {allowed}")
    path = Path(value)
    if path.is_dir():
        raise ValueError(f"{option} {str(value)!r} is a directory; expected a file name ending in {allowed}")
    if path.suffix.lower() not in suffixes:
        raise ValueError(f"{option} {str(value)!r}: expected a file name ending in {allowed}")
    if not path.parent.exists():
        raise ValueError(f"{option} {str(value)!r}: directory {str(path.parent)!r} does not exist")
    _writable_directory(option, value, path.parent)
    check_new_file(option, path, force)
    if path.exists() and _read_only(path):
        raise ValueError(f"{option} {str(value)!r} is read-only; make it writable or choose another name")
    return path


def check_distinct_outputs(outputs: Sequence[tuple[str, Path]], inputs: Sequence[Path]) -> None:
    """Refuse output files of one command that name one file (one would be lost), the file the
    command reads, or a checkpoint's name in a run directory (the run's next resume would take it)."""
    from m2oe.core.learn.checkpoint import CHECKPOINT_PATTERN, holds_run

    read = {Path(p).resolve(): p for p in inputs}
    seen: dict[Path, str] = {}
    for option, value in outputs:
        path = Path(value).resolve()
        if path in seen:
            raise ValueError(f"{option} {str(value)!r} is also {seen[path]}'s file; give each output its own name")
        seen[path] = option
        if path in read:
            raise ValueError(f"{option} {str(value)!r} is the file this command reads; choose another name")
        if CHECKPOINT_PATTERN.fullmatch(path.name) and holds_run(path.parent):
            raise ValueError(
                f"{option} {str(value)!r} is named as a checkpoint of the run in {str(path.parent)!r}, which "
                "a resume would take for the run's own; choose another name"
            )


def check_morphs(option: str, values: Sequence[str]) -> list[Any]:
    """The composed morphologies of ``values``, each failure naming the option and the value."""
    from m2oe.morph import morphology_from_string

    out = []
    for value in values:
        try:
            morphology = morphology_from_string(value)
        except ValueError as exc:
            raise ValueError(f"{option} {value!r}: {exc}") from exc
        if morphology.name in [m.name for m in out]:
            raise ValueError(f"{option} {value!r}: morphology {morphology.name!r} is named twice; name each once")
        out.append(morphology)
    return out


def validate(args: argparse.Namespace, parser: argparse.ArgumentParser) -> None:
    """Every check that applies to the parsed ``args`` of the sub-command ``parser``."""
    values = vars(args)
    for dest in POSITIVE_SIZES:
        if values.get(dest) is not None and values[dest] < 1:
            raise ValueError(f"{flag(parser, dest)} {values[dest]}: expected a positive integer")
    for dest in NON_NEGATIVE_SIZES:
        if values.get(dest) is not None and values[dest] < 0:
            raise ValueError(f"{flag(parser, dest)} {values[dest]}: expected an integer >= 0")
    for dest in POSITIVE_NUMBERS:
        if values.get(dest) is not None and not (math.isfinite(values[dest]) and values[dest] > 0):
            raise ValueError(f"{flag(parser, dest)} {values[dest]!r}: expected a finite number > 0")
    low, high = SEED_RANGE
    if values.get("seed") is not None and not low <= values["seed"] <= high:
        raise ValueError(f"{flag(parser, 'seed')} {values['seed']}: expected an integer in [{low}, {high}]")
    if values.get("device") is not None:
        check_device(flag(parser, "device"), values["device"])
    if values.get("backend") is not None:
        check_backend(flag(parser, "backend"), values["backend"])
    if values.get("out") is not None:
        check_output_dir(flag(parser, "out"), values["out"])
    outputs = (
        ("record", RECORDING_SUFFIXES),
        ("export_onnx", ONNX_SUFFIXES),
        ("export_jit", TORCHSCRIPT_SUFFIXES),
        ("export_policy", POLICY_SUFFIXES),
        ("write_trajectory", TRAJECTORY_SUFFIXES),
        ("out_json", JSON_SUFFIXES),
    )
    for dest, suffixes in outputs:
        if values.get(dest) is not None:
            check_output_file(flag(parser, dest), values[dest], suffixes, force=bool(values.get("force")))
    if values.get("video") is not None:  # its formats are the video writer's to check
        video = check_new_file(flag(parser, "video"), values["video"], force=bool(values.get("force")))
        _writable_directory(flag(parser, "video"), video, video.parent)
    given = [
        (flag(parser, dest), values[dest]) for dest, _ in (*outputs, ("video", ())) if values.get(dest) is not None
    ]
    if given:
        read = values.get("checkpoints") or [values[k] for k in ("checkpoint", "trajectory") if values.get(k)]
        check_distinct_outputs(given, read)
    drawn = any(m.startswith("random:") for m in values.get("morphs") or ())  # drawn, then checked, by train
    morphs = check_morphs(flag(parser, "morphs"), values["morphs"]) if values.get("morphs") and not drawn else None
    if values.get("onnx_batch") is not None:  # its inputs alone, a lower bound: 10^9 robots once ran out of memory
        from m2oe.core.task.observations import GENERAL_OBS_DIM

        floats = values["onnx_batch"] * (values.get("onnx_modules") or 1) * (GENERAL_OBS_DIM + 1)
        check_bytes(flag(parser, "onnx_batch"), values["onnx_batch"], floats * BYTES_PER_FLOAT, "cpu")
    if values.get("envs") is not None and args.command != "train":  # train checks with its configured sizes
        from m2oe.morph import PRESETS

        device = values.get("device") or _default_device()
        check_memory(flag(parser, "envs"), values["envs"], morphs or list(PRESETS.values()), device, 0)


def _default_device() -> str:
    import torch

    return "cuda" if torch.cuda.is_available() else "cpu"
