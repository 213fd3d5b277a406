"""m2oe installs like a normal package: the wheel carries the module asset and py.typed, and an
installed copy (not the source checkout) composes and saves a Tricycle."""

from __future__ import annotations

import shutil
import subprocess
import sys
import sysconfig
from pathlib import Path

import pytest

from m2oe.morph.arm import ASSET_PATH

pytestmark = [pytest.mark.slow, pytest.mark.subprocess]

ROOT = Path(__file__).resolve().parents[1]
PACKAGE_ASSET = ROOT / "m2oe" / "morph" / "arm.usda"
DESIGN_CARD_ASSET = ROOT / "assets" / "usd" / "arm.usda"

INSTALLED_USE = """
import sys
from importlib import resources
from pathlib import Path
import m2oe, m2oe.morph as morph
from pxr import Usd, UsdPhysics
assert Path(m2oe.__file__).is_relative_to(sys.prefix), m2oe.__file__
assert resources.files("m2oe").joinpath("py.typed").is_file()
assert morph.ARM and Path(morph.module_type("arm").asset_path).is_relative_to(sys.prefix)
tricycle = morph.compose(["arm"] * 3)
assert tricycle == morph.TRICYCLE
path = tricycle.save("tricycle.usda")
stage = Usd.Stage.Open(str(path))
print(sum(p.HasAPI(UsdPhysics.RigidBodyAPI) for p in stage.Traverse()))
"""


def test_the_design_card_asset_is_the_package_asset():
    assert ASSET_PATH.read_bytes() == PACKAGE_ASSET.read_bytes() == DESIGN_CARD_ASSET.read_bytes()


def _source_tree(dest: Path) -> Path:
    """What a wheel is built from (pyproject, README, the package, the assets it links to), links kept."""
    for name in ("pyproject.toml", "README.md"):
        shutil.copy(ROOT / name, dest / name)
    ignore = shutil.ignore_patterns("__pycache__", "*.egg-info")
    for name in ("m2oe", "assets"):
        shutil.copytree(ROOT / name, dest / name, symlinks=True, ignore=ignore)
    return dest


def test_an_installed_wheel_composes_and_saves_a_tricycle(tmp_path):
    (tmp_path / "src").mkdir()
    src = _source_tree(tmp_path / "src")
    build = subprocess.run(
        [
            sys.executable,
            "-m",
            "pip",
            "wheel",
            "--no-deps",
            "--no-build-isolation",
            "-q",
            "-w",
            str(tmp_path / "dist"),
            str(src),
        ],
        capture_output=True,
        text=True,
    )
    assert build.returncode == 0, build.stderr
    (wheel,) = (tmp_path / "dist").glob("m2oe-*.whl")

    # A fresh venv that sees the test environment's packages (torch, pxr, newton …) through a .pth
    # file, behind its own site-packages, so that the wheel's copy of m2oe wins over the editable one.
    venv = tmp_path / "venv"
    subprocess.run([sys.executable, "-m", "venv", "--without-pip", str(venv)], check=True)
    python = venv / "bin" / "python"
    fresh_site = Path(
        subprocess.run(
            [str(python), "-c", "import sysconfig; print(sysconfig.get_path('purelib'))"],
            capture_output=True,
            text=True,
            check=True,
        ).stdout.strip()
    )
    (fresh_site / "test_env.pth").write_text(f"import site; site.addsitedir({sysconfig.get_path('purelib')!r})\n")
    install = subprocess.run(
        [str(python), "-m", "pip", "install", "--no-deps", "--no-index", "-q", str(wheel)],
        capture_output=True,
        text=True,
    )
    assert install.returncode == 0, install.stderr

    work = tmp_path / "work"  # not the checkout: nothing there is importable
    work.mkdir()
    use = subprocess.run([str(python), "-c", INSTALLED_USE], capture_output=True, text=True, cwd=work)
    assert use.returncode == 0, use.stderr
    assert int(use.stdout.split()[-1]) == 31  # a hub and three modules of ten bodies
    cli = subprocess.run(
        [str(venv / "bin" / "m2oe"), "compose", "arm", "arm", "-o", "dragon.usda"],
        capture_output=True,
        text=True,
        cwd=work,
    )
    assert cli.returncode == 0 and (work / "dragon.usda").is_file(), cli.stderr
