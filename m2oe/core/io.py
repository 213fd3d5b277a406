"""Files written all or nothing: a reader (or a crash) sees the old file or the new one, never half.

Every file m2oe writes (checkpoints, configs, logs, tables, plots, exports, videos) goes through a
temporary file in the target's own directory (``.<name>.<random>.tmp``), fsynced and renamed
over the target, and is given a normal file's mode (the process's umask), not the private one
``mkstemp`` makes.  A read-only target is refused: its owner marked it as not to be changed.  A
write that fails (a full disk: ``OSError``, which torch's writer raises as ``RuntimeError``) is one
``OSError`` naming the file, its temporary file removed and the target unchanged; any other error
of the writer is its own, raised as it is.
"""

from __future__ import annotations

import os
import tempfile
from contextlib import contextmanager
from pathlib import Path
from typing import IO, Any, Callable, Iterator

import torch


@contextmanager
def atomic_path(path: Path | str) -> Iterator[Path]:
    """A temporary path beside ``path`` for the block to write, renamed over ``path`` when the block
    ends, removed when it raises.  For writers that take a file name (ffmpeg)."""
    path = Path(path)
    if path.exists() and not path.stat().st_mode & 0o222:
        raise PermissionError(f"{str(path)!r} is read-only; refusing to replace it")
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    umask = os.umask(0)
    os.umask(umask)
    os.fchmod(fd, 0o666 & ~umask)
    os.close(fd)
    try:
        yield Path(tmp)
        with open(tmp, "rb") as written:
            os.fsync(written.fileno())
        os.replace(tmp, path)
    except OSError as exc:  # a full disk or file-size limit
        Path(tmp).unlink(missing_ok=True)
        why = (str(exc).strip().splitlines() or [type(exc).__name__])[-1][:200]
        raise OSError(
            f"could not write {str(path)!r} ({why}; is the disk full?); the file there before, if any, is unchanged"
        ) from exc
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    dir_fd = os.open(path.parent, os.O_RDONLY)  # make the rename itself durable
    try:
        os.fsync(dir_fd)
    finally:
        os.close(dir_fd)


def atomic_write(path: Path | str, write: Callable[[IO[bytes]], None]) -> None:
    """Write ``path`` with ``write(file)`` through :func:`atomic_path`."""
    with atomic_path(path) as tmp, open(tmp, "wb") as f:
        write(f)


def atomic_write_text(path: Path | str, text: str) -> None:
    """Write ``text`` (UTF-8) to ``path``, all or nothing."""
    atomic_write(path, lambda f: f.write(text.encode("utf-8")))


def atomic_torch_save(obj: Any, path: Path | str) -> None:
    """``torch.save`` with the same all-or-nothing guarantee."""

    def write(f: IO[bytes]) -> None:
        try:
            torch.save(obj, f)
        except RuntimeError as exc:  # torch's writer reports a full disk as a RuntimeError
            raise OSError(str(exc)) from exc

    atomic_write(path, write)
