"""Writing a morphology's stage to a USD file: the path checked before any work is done, the module
assets copied beside the file and referenced there relatively (or the stage flattened), every file
written atomically with a normal file's mode."""

from __future__ import annotations

import os
import shutil
import tempfile
from pathlib import Path
from typing import Callable

from pxr import Sdf, Usd, UsdUtils

USD_EXTENSIONS = (".usda", ".usd", ".usdc")


def check_usd_output(path: str | os.PathLike) -> Path:
    """``path`` as a :class:`Path` if a USD layer can be written there, else a one-line ``ValueError``
    naming it: checked before any work is spent on what would be written."""
    given = os.fspath(path)
    path = Path(path)
    if not given or path.suffix not in USD_EXTENSIONS:
        raise ValueError(f"output path {given!r} must end in one of {', '.join(USD_EXTENSIONS)}")
    if path.is_dir():
        raise ValueError(
            f"output path {given!r} is a directory; expected a file name such as {str(path / 'robot.usda')!r}"
        )
    directory = path.parent
    if not directory.is_dir():
        raise ValueError(f"output directory {str(directory)!r} of {given!r} does not exist; create it first")
    if not os.access(directory, os.W_OK | os.X_OK):
        raise ValueError(f"output directory {str(directory)!r} of {given!r} is not writable")
    if path.exists() and not (os.access(path, os.W_OK) and path.stat().st_mode & 0o222):  # root passes access()
        raise ValueError(f"output file {given!r} is read-only; remove it or choose another path")
    return path


def assets_folder(path: Path) -> Path:
    """Where :func:`write_stage` copies the module assets a referencing ``path`` needs: beside it,
    named after it (``tricycle.usda`` -> ``tricycle_assets/``), so the two move together."""
    return path.with_name(f"{path.stem}_assets")


def _check_assets_folder(path: Path) -> Path:
    folder = assets_folder(path)
    if folder.is_symlink():
        raise ValueError(
            f"module asset folder {str(folder)!r} of {str(path)!r} is a symbolic link; m2oe writes no file through a link"
        )
    if folder.exists() and not folder.is_dir():
        raise ValueError(f"{str(folder)!r} is a file, but {str(path)!r} needs it as the folder of its module assets")
    if folder.is_dir() and not os.access(folder, os.W_OK | os.X_OK):
        raise ValueError(f"module asset folder {str(folder)!r} of {str(path)!r} is not writable")
    return folder


def _single_file(asset: str) -> Path:
    """``asset`` as an absolute path, refused if it needs other files (a copy alone would not open)."""
    source = Path(os.path.abspath(asset))
    layers, others, unresolved = UsdUtils.ComputeAllDependencies(str(source))
    if len(layers) != 1 or others or unresolved:
        raise ValueError(f"module asset {str(source)!r} references other files; save with flatten=True instead")
    return source


def _write_atomically(path: Path, write: Callable[[str], object]) -> None:
    """``write(tmp)`` into a temporary file beside ``path``, then renamed over it: a reader sees the
    old file or the new one, never a part; the file gets a normal file's mode."""
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.stem}-", suffix=path.suffix)
    umask = os.umask(0)
    os.umask(umask)
    os.fchmod(fd, 0o666 & ~umask)  # mkstemp makes the file private; give it a normal file's mode
    os.close(fd)
    try:
        if write(tmp) is False:
            raise OSError(f"USD could not write {path}")
        os.replace(tmp, path)
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)


def _check_asset_copy(target: Path, replace: bool) -> None:
    if target.is_symlink():
        raise ValueError(f"module asset copy {str(target)!r} is a symbolic link; m2oe writes no file through a link")
    if target.exists() and not replace:
        raise ValueError(
            f"module asset copy {str(target)!r} exists; choose another name, or pass --force to replace it"
        )


def write_stage(stage: Usd.Stage, path: str | os.PathLike, flatten: bool = False, replace: bool = True) -> Path:
    """:meth:`m2oe.morph.Morphology.save`'s work: see its docstring."""
    path = check_usd_output(path)
    if flatten:
        _write_atomically(path, stage.Flatten().Export)
        return path
    folder = _check_assets_folder(path)
    layer = Sdf.Layer.CreateAnonymous(".usda")
    layer.TransferContent(stage.GetRootLayer())
    copies: dict[str, Path] = {}  # file name in the folder -> the module asset copied there

    def localize(asset: str) -> str:
        source = _single_file(asset)
        if copies.setdefault(source.name, source) != source:
            raise ValueError(f"module assets {str(copies[source.name])!r} and {str(source)!r} share a file name")
        return f"./{folder.name}/{source.name}"

    UsdUtils.ModifyAssetPaths(layer, localize)
    for name in copies:  # every check done before any file is written
        _check_asset_copy(folder / name, replace)
    if copies:
        folder.mkdir(exist_ok=True)
    for name, source in copies.items():
        _write_atomically(folder / name, lambda tmp, source=source: shutil.copyfile(source, tmp))
    _write_atomically(path, layer.Export)
    return path
