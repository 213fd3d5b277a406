"""Run directories of ``m2oe train``: which one a run writes into, and refusing to mix two runs.

Why: a run directory is the run's whole record (config, progress, checkpoints, report), and a new
run written over an old one used to truncate its ``progress.csv`` and leave its checkpoints for a
later ``--resume`` to pick up under the new config.  So:

* a new run (``--out DIR`` or the default ``runs/<policy>-<time>``) needs a directory that is new
  or empty; ``--force`` moves an existing one aside (``DIR.old-<time>``), it never deletes;
* ``--resume DIR`` checks ``DIR`` holds a readable run (``config.json`` an object with its
  sections, an intact checkpoint that fits the resumed settings, a ``progress.csv`` that reads
  back) before anything is built;
* while a run trains, its directory is locked (``.lock``, an advisory ``flock``), so a second
  ``m2oe train`` into the same directory is refused instead of interleaving its files.  The lock
  dies with the process, ``kill -9`` included.
"""

from __future__ import annotations

import fcntl
import json
import os
import time
from contextlib import ExitStack, contextmanager
from pathlib import Path
from typing import IO, Any, Iterator

from m2oe.core.learn.checkpoint import (
    TEMP_PATTERN,
    check_compatible,
    holds_run,
    load_checkpoint,
    newest_intact_checkpoint,
    set_aside,
)

LOCK_NAME = ".lock"
CONFIG_SECTIONS = ("policy", "ppo", "runner")


def _stamp() -> str:
    return time.strftime("%Y%m%d-%H%M%S")


def _unused(base: Path) -> Path:
    """``base``, or ``base-2``, ``base-3`` … whichever does not exist yet."""
    candidate, n = base, 1
    while candidate.exists():
        n += 1
        candidate = base.with_name(f"{base.name}-{n}")
    return candidate


def default_run_dir(policy: str) -> Path:
    """``runs/<policy>-<time>``, with a suffix when a run started in the same second."""
    return _unused(Path("runs") / f"{policy}-{_stamp()}")


def _contents(path: Path) -> list[Path]:
    """What a directory holds apart from a run lock and interrupted writes (neither is a run)."""
    return [p for p in path.iterdir() if p.name != LOCK_NAME and not TEMP_PATTERN.fullmatch(p.name)]


def check_new_run_dir(path: Path, force: bool) -> None:
    """Refuse ``--out path`` when it already holds something, unless ``force`` will move it aside."""
    if force or not path.is_dir() or not _contents(path):
        return
    if holds_run(path):
        raise ValueError(
            f"--out {str(path)!r} already holds a run; continue it with --resume {path}, or pass --force "
            "to move it aside and start a new run there"
        )
    raise ValueError(f"--out {str(path)!r} is not empty; choose a new directory, or pass --force to move it aside")


def move_aside(path: Path) -> Path | None:
    """Rename a non-empty ``path`` to ``<path>.old-<time>`` (never deleting anything); returns where
    it went, or None when there was nothing to move."""
    if not path.is_dir() or not _contents(path):
        return None
    target = _unused(path.with_name(f"{path.name}.old-{_stamp()}"))
    path.rename(target)
    return target


def load_run_config(run_dir: Path) -> dict[str, Any]:
    """The run's ``config.json``, refused with one line when it is missing, unreadable or not the
    object ``m2oe train`` writes."""
    if not run_dir.is_dir():
        raise ValueError(f"--resume {str(run_dir)!r} is not a run directory (no such directory)")
    config_path = run_dir / "config.json"
    if not config_path.exists():
        raise ValueError(f"--resume {str(run_dir)!r} is not a run directory (no config.json)")
    try:
        saved = json.loads(config_path.read_text())
    except (UnicodeDecodeError, json.JSONDecodeError, RecursionError) as exc:
        raise ValueError(f"--resume {str(run_dir)!r}: config.json is not valid JSON ({exc})") from exc
    if not isinstance(saved, dict):
        raise ValueError(
            f"--resume {str(run_dir)!r}: config.json holds a {type(saved).__name__}, "
            "expected the object `m2oe train` writes"
        )
    bad = [k for k in (*CONFIG_SECTIONS, "train") if not isinstance(saved.get(k, {}), dict)]
    missing = [k for k in CONFIG_SECTIONS if k not in saved]
    if bad or missing:
        raise ValueError(f"--resume {str(run_dir)!r}: config.json lacks the sections {missing + bad} as objects")
    return saved


def resume_checkpoint(run_dir: Path, from_intact: bool, set_aside_damaged: bool = True) -> Path:
    """The checkpoint to resume ``run_dir`` from: its latest, if intact.  A damaged latest one is
    refused, naming it and why, unless ``from_intact``: then the newest intact one is used and
    every damaged newer one is set aside (renamed ``*.damaged``) when ``set_aside_damaged`` (the
    main rank only, so that ranks do not rename under each other)."""
    intact, damaged = newest_intact_checkpoint(run_dir)
    if intact is None and not damaged:
        raise ValueError(
            f"--resume {str(run_dir)!r}: no checkpoint (model_<iteration>.pt) in the run directory; "
            f"it stopped before its first one: start it again with --out {run_dir} --force"
        )
    if damaged and not from_intact:
        latest, why = damaged[0]
        offer = (
            f"pass --resume-from-intact to resume from {intact.name}, the newest intact one"
            if intact
            else "no older checkpoint is intact either"
        )
        raise ValueError(f"--resume {str(run_dir)!r}: the latest checkpoint {latest.name} is damaged: {why}; {offer}")
    if intact is None:
        raise ValueError(
            f"--resume {str(run_dir)!r}: every checkpoint is damaged ({damaged[-1][0].name}: {damaged[-1][1]})"
        )
    for path, why in damaged if set_aside_damaged else []:
        print(f"set aside damaged checkpoint {set_aside(path).name} ({why})")
    return intact


def check_resumable(
    checkpoint: Path, configs: dict[str, Any], morphologies: list[Any], world_size: int, run_dir: Path
) -> None:
    """Refuse, before a scene is built, what Runner.load and the resumed progress log would refuse
    only after: another policy, morphology set or process count, a setting that changes the
    networks' shapes against the checkpoint's, weights and a normalizer that do not fit the policy
    the checkpoint's own config describes, or a ``progress.csv`` that cannot be read back."""
    from m2oe.core.eval.inference import load_trained_policy
    from m2oe.core.learn.log import read_progress
    from m2oe.core.task.observations import CRITIC_OBS_DIM

    ckpt = load_checkpoint(checkpoint)
    check_compatible(ckpt, configs["policy"], [m.name for m in morphologies], checkpoint)
    if ckpt["world_size"] != world_size:
        raise ValueError(
            f"checkpoint {checkpoint} was written by {ckpt['world_size']} process(es), but this run has "
            f"{world_size}; resume with the same number"
        )
    trained = load_trained_policy(checkpoint)
    privileged = configs["task"].observations.privileged_critic
    critic_inputs = CRITIC_OBS_DIM if privileged else 0
    if int(trained.dims["critic_obs_dim"]) != critic_inputs:
        raise ValueError(
            f"task.observations.privileged_critic {privileged}: this run's critic would take {critic_inputs} "
            f"privileged inputs, but checkpoint {checkpoint}'s takes {trained.dims['critic_obs_dim']}; a resumed "
            "run keeps its networks' shapes: drop the override"
        )
    rolling = configs["task"].observations.rolling_direction
    if trained.layout.rolling_direction != rolling:
        raise ValueError(
            f"task.observations.rolling_direction {rolling}: checkpoint {checkpoint}'s tokens "
            f"{'hold' if trained.layout.rolling_direction else 'lack'} the rolling direction, and a resumed run "
            "keeps its networks' shapes: drop the override"
        )
    normalized = configs["runner"].empirical_normalization
    if (ckpt["normalizer"] is not None) != normalized:
        raise ValueError(
            f"runner.empirical_normalization {normalized}: checkpoint {checkpoint} was trained "
            f"{'with' if ckpt['normalizer'] is not None else 'without'} an observation normalizer, and a resumed "
            "run keeps it; drop the override"
        )
    read_progress(run_dir / "progress.csv")


class RunLock:
    """An exclusive advisory lock on a run directory for as long as the run trains.

    The lock file is opened without following a symbolic link (a ``.lock`` that points elsewhere
    is refused, so nothing outside the run is written), and a directory the lock created that
    still holds nothing else when the lock is released (the run failed before writing anything)
    is removed again."""

    def __init__(self, run_dir: Path) -> None:
        self.path = run_dir / LOCK_NAME
        self._file: IO[str] | None = None
        self._created_dir = False

    def __enter__(self) -> "RunLock":
        self._created_dir = not self.path.parent.exists()
        self.path.parent.mkdir(parents=True, exist_ok=True)
        try:
            fd = os.open(self.path, os.O_RDWR | os.O_CREAT | os.O_NOFOLLOW, 0o666)
        except OSError as exc:
            if self.path.is_symlink():
                raise ValueError(
                    f"{str(self.path)!r} is a symbolic link; a run's lock must be a file of its own "
                    "directory (remove the link)"
                ) from exc
            raise
        f = os.fdopen(fd, "r+")
        try:
            fcntl.flock(f, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            holder = f.read().strip() or "another process"
            f.close()
            raise ValueError(
                f"run directory {str(self.path.parent)!r} is in use by another `m2oe train` "
                f"({holder}); wait for it to end"
            )
        f.seek(0)
        f.truncate()
        f.write(f"pid {os.getpid()}\n")
        f.flush()
        self._file = f
        return self

    def __exit__(self, *exc: Any) -> None:
        assert self._file is not None
        run_dir = self.path.parent
        if self._created_dir and [p.name for p in run_dir.iterdir()] == [LOCK_NAME]:
            self.path.unlink()  # still locked: no other run can have claimed the directory meanwhile
            run_dir.rmdir()
        self._file.close()  # closing releases the flock
        self._file = None


@contextmanager
def locked_tree(path: Path) -> Iterator[None]:
    """Hold the lock of every run directory in ``path`` (``path`` included, links not followed)
    for the duration: a run that another process trains anywhere in it is refused, naming it,
    before ``--force`` moves ``path`` aside."""
    with ExitStack() as locks:
        for folder, _, files in os.walk(path):
            if LOCK_NAME in files:
                locks.enter_context(RunLock(Path(folder)))
        yield
