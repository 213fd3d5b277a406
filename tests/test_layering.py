"""The design card's layering rules (shared/ARCHITECTURE.md), read from the source's imports.

Each rule is checked on every ``import`` and ``from … import`` statement of the package, at any
depth (imports inside functions count too: a lazy import still couples the rooms).  One
exception is written down here rather than hidden: :mod:`m2oe.core.eval.recording` writes
rollouts as USD and so imports ``pxr`` (the file format, not a simulator), and
:mod:`m2oe.core.eval.render` draws video frames with MuJoCo's renderer (which simulates nothing
there: it draws the poses any backend reports).
"""

from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

import pytest

PACKAGE = Path(__file__).resolve().parents[1] / "m2oe"
SIMULATORS = ("newton", "warp", "mujoco", "mujoco_warp", "pxr")
PXR_ALLOWED_IN_CORE = {"m2oe/core/eval/recording.py"}  # USD is recording's output format
MUJOCO_ALLOWED_IN_CORE = {"m2oe/core/eval/render.py"}  # MuJoCo's OpenGL renderer draws the videos
PLUGINS = ("m2oe_mujoco",)


def _imports(path: Path) -> list[str]:
    """Every absolute module name ``path`` imports (``from x import y`` gives ``x``)."""
    names = []
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            names += [alias.name for alias in node.names]
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            names.append(node.module)
    return names


def _within(name: str, package: str) -> bool:
    return name == package or name.startswith(package + ".")


def _violations(
    room: str, forbidden: tuple[str, ...], allowed: tuple[str, ...] = (), exempt: dict[str, set[str]] | None = None
) -> list[str]:
    """``file: module`` for each import under ``m2oe/<room>`` of a ``forbidden`` package that no
    ``allowed`` package contains (``exempt`` maps a top-level name to the files that may import it)."""
    found = []
    for path in sorted((PACKAGE / room).rglob("*.py")):
        relative = path.relative_to(PACKAGE.parent).as_posix()
        for name in _imports(path):
            top = name.split(".")[0]
            if relative in (exempt or {}).get(top, set()):
                continue
            if any(_within(name, f) for f in forbidden) and not any(_within(name, a) for a in allowed):
                found.append(f"{relative}: {name}")
    return found


def test_core_imports_no_simulator():
    assert _violations("core", SIMULATORS, exempt={"pxr": PXR_ALLOWED_IN_CORE, "mujoco": MUJOCO_ALLOWED_IN_CORE}) == []


def test_morph_imports_nothing_of_m2oe_outside_itself():
    assert _violations("morph", ("m2oe",), allowed=("m2oe.morph",)) == []


def test_newton_backend_imports_nothing_of_core():
    assert _violations("backends/newton", ("m2oe.core", "m2oe.cli")) == []


def test_nothing_in_the_package_imports_a_plugin():
    assert _violations(".", PLUGINS) == []


@pytest.mark.parametrize("room", ["core", "morph", "backends/newton", "."])
def test_the_rules_see_the_imports_they_check(room):
    """The walk finds imports at all (a broken walk would pass every rule)."""
    assert any(_imports(p) for p in (PACKAGE / room).rglob("*.py"))


def test_importing_the_package_and_help_build_no_usd_stage():
    """Presets are composed on first use: ``import m2oe``, ``import m2oe.backends`` and ``m2oe
    --help`` create no USD stage."""
    code = (
        "from pxr import Usd\n"
        "made = []\n"
        "create = Usd.Stage.CreateInMemory\n"
        "Usd.Stage.CreateInMemory = lambda *a, **k: made.append(a) or create(*a, **k)\n"
        "import m2oe, m2oe.backends, m2oe.morph\n"
        "from m2oe.cli import main\n"
        "try:\n"
        "    main(['--help'])\n"
        "except SystemExit:\n"
        "    pass\n"
        "assert made == [], made\n"
        "m2oe.morph.TRICYCLE\n"
        "assert len(made) == 1, made\n"  # the patch does see a composition
    )
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert result.returncode == 0, result.stderr
