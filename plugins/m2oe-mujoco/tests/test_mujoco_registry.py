"""m2oe finds this backend only through its entry point, as it would find any third party's.

"Not installed" is tested for real: a subprocess runs an interpreter whose site-packages is a view
of this one's without the plugin's files (its dist-info, its editable-install hook, its package),
so neither the entry point nor the package exists there.  The same subprocess with the full view
is the control: it must list both backends, else the hiding, not the registry, made the difference.
"""

import json
import os
import subprocess
import sys
import sysconfig
from pathlib import Path

import mujoco
import pytest

import m2oe
from m2oe.backends import available, load
from m2oe_mujoco import MujocoBackend

pytestmark = pytest.mark.subprocess

PLUGIN_MARK = "m2oe_mujoco"  # in the names of every file the plugin's installation puts into site-packages

_PROBE = """
import importlib.util, json, site, sys
site.addsitedir(sys.argv[1])
from m2oe.backends import available
print(json.dumps({"backends": available(), "plugin_importable": importlib.util.find_spec("m2oe_mujoco") is not None}))
"""


def _site_view(tmp_path: Path, hide_plugin: bool) -> Path:
    view = tmp_path / ("without-plugin" if hide_plugin else "with-plugin")
    view.mkdir()
    for entry in Path(sysconfig.get_paths()["purelib"]).iterdir():
        if not (hide_plugin and PLUGIN_MARK in entry.name):
            (view / entry.name).symlink_to(entry)
    return view


def _probe(tmp_path: Path, hide_plugin: bool) -> dict:
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    out = subprocess.run(
        [sys.executable, "-S", "-c", _PROBE, str(_site_view(tmp_path, hide_plugin))],
        cwd=tmp_path,
        env=env,
        capture_output=True,
        text=True,
        timeout=120,
        check=True,
    )
    return json.loads(out.stdout.strip().splitlines()[-1])


def test_installed_plugin_is_listed_and_loads():
    assert {"mujoco", "newton"} <= set(available())
    backend = load("mujoco")
    assert isinstance(backend, MujocoBackend)
    assert backend.devices() == ["cpu"] and backend.version == mujoco.__version__


@pytest.mark.parametrize("hide_plugin, expected", [(False, ["mujoco", "newton"]), (True, ["newton"])])
def test_registry_lists_the_plugin_only_where_it_is_installed(tmp_path, hide_plugin, expected):
    found = _probe(tmp_path, hide_plugin)
    assert found == {"backends": expected, "plugin_importable": not hide_plugin}


def test_m2oe_itself_never_names_the_plugin():
    sources = [p for root in m2oe.__path__ for p in Path(root).rglob("*") if p.suffix in (".py", ".toml", ".md")]
    assert sources
    naming = [str(p) for p in sources if PLUGIN_MARK in p.read_text(errors="ignore")]
    assert naming == []
