"""Writing a morphology's stage to a USD file: the path checked before any work is done, module
references made relative to the file (or the stage flattened), the file written atomically with a
normal file's mode."""

from __future__ import annotations

import os
import tempfile
from pathlib import Path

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


def _relative_asset_path(asset: str, directory: Path) -> str:
    """An absolute asset path rewritten relative to ``directory`` (``./`` or ``../`` anchored, as
    USD reads relative references); other paths unchanged."""
    if not os.path.isabs(asset):
        return asset
    relative = os.path.relpath(asset, directory.resolve())
    return relative if relative.startswith("..") else f"./{relative}"


def write_stage(stage: Usd.Stage, path: str | os.PathLike, flatten: bool = False) -> Path:
    """:meth:`m2oe.morph.Morphology.save`'s work: see its docstring."""
    path = check_usd_output(path)
    if flatten:
        layer = stage.Flatten()
    else:
        layer = Sdf.Layer.CreateAnonymous(".usda")
        layer.TransferContent(stage.GetRootLayer())
        UsdUtils.ModifyAssetPaths(layer, lambda asset: _relative_asset_path(asset, path.parent))
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.stem}-", suffix=path.suffix)
    umask = os.umask(0)
    os.umask(umask)
    os.fchmod(fd, 0o666 & ~umask)  # mkstemp makes the file private; give it a normal file's mode
    os.close(fd)
    try:
        if not layer.Export(tmp):
            raise OSError(f"USD could not write {path}")
        os.replace(tmp, path)
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)
    return path
