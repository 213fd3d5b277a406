"""The default backend choice of ``m2oe train`` survives any installed plugin: declarations are
read by subprocess probes (as ``m2oe backends --check`` does), so a plugin that hangs, exits,
crashes, floods stderr, declares nonsense or fails to build costs one named line, and the
next-fastest backend trains.  Only the plugins written here are registered: the test holds
whatever other backends are installed."""

from __future__ import annotations

import textwrap
from importlib import metadata
from pathlib import Path

import pytest
from test_reliability import small_env_of, small_without, train

import m2oe.cli.train as train_cli
from m2oe.backends import registry

pytestmark = [pytest.mark.slow, pytest.mark.subprocess]

PLUGIN = """
import os, signal, sys, time
from m2oe.backends.base import Backend
{before}
class Plugin(Backend):
    name, version = "plugin", "1.0"
    throughput = {throughput}
    def devices(self): return ["cpu"]
    def build(self, spec): raise RuntimeError("no scene here")
"""


def register_plugins(tmp_path: Path, monkeypatch, plugins: dict[str, tuple[str, str]]) -> None:
    """Install-looking plugins, the only backends registered: ``{name: (throughput, code run on import)}``."""
    monkeypatch.syspath_prepend(str(tmp_path))  # the probes' PYTHONPATH is this process's sys.path
    entry_points = {}
    for name, (throughput, before) in plugins.items():
        source = PLUGIN.format(throughput=throughput, before=textwrap.dedent(before))
        (tmp_path / f"m2oe_test_{name}.py").write_text(source)
        entry_points[name] = metadata.EntryPoint(name, f"m2oe_test_{name}:Plugin", registry.ENTRY_POINT_GROUP)
    monkeypatch.setattr(registry, "registrations", lambda: registry.Registrations(entry_points, {}, []))


BROKEN = {
    "hangs": ('{"cpu": 1e9}', "time.sleep(600)"),
    "exits": ('{"cpu": 1e9}', "os._exit(7)"),
    "crashes": ('{"cpu": 1e9}', "os.kill(os.getpid(), signal.SIGSEGV)"),
    "floods": ('{"cpu": 1e9}', "sys.stderr.write('x' * 1_000_000); raise ImportError('flooded')"),
    "none": ("None", ""),
    "word": ('{"cpu": "fast"}', ""),
    "inf": ('{"cpu": float("inf")}', ""),
    "negative": ('{"cpu": -5.0}', ""),
}


def test_every_broken_plugin_is_left_out_with_one_named_line(tmp_path, monkeypatch):
    register_plugins(tmp_path, monkeypatch, {**BROKEN, "good": ('{"cpu": 10.0}', "")})
    name, rates, notes = registry.fastest("cpu", timeout=10)
    assert (name, rates) == ("good", {"good": 10.0})
    said = {note.split("'")[1]: note for note in notes}
    assert sorted(said) == sorted(BROKEN) and all(len(n) < 500 and "\n" not in n for n in notes), notes
    assert "did not finish loading within 10 s" in said["hangs"]
    assert "status 7" in said["exits"] and "SIGSEGV" in said["crashes"] and "flooded" in said["floods"]
    assert "its throughput is None" in said["none"] and "declares 'fast' worlds/s" in said["word"]
    assert "declares inf worlds/s" in said["inf"] and "declares -5.0 worlds/s" in said["negative"]


def test_a_backend_that_fails_to_build_is_left_out_for_the_next_fastest(tmp_path, monkeypatch, capsys):
    register_plugins(tmp_path, monkeypatch, {"quick": ('{"cpu": 1e9}', ""), "steady": ('{"cpu": 10.0}', "")})
    built = []

    def build_env(morphs, num_worlds, backend, *args, **kwargs):
        built.append(backend)
        if backend == "quick":
            raise RuntimeError("the plugin's build() failed")
        return small_env_of(morphs, num_worlds)

    monkeypatch.setattr(train_cli, "build_env", build_env)
    run = tmp_path / "run"
    assert train(*small_without("--backend"), "--iterations", "1", "--out", str(run)) == 0
    out = capsys.readouterr().out
    assert built == ["quick", "steady"]
    assert (
        "left out 'quick': it failed to build the scene (RuntimeError: the plugin's build() failed); trying 'steady'"
        in out
    )
    assert '"backend": "steady"' in (run / "config.json").read_text()  # the run records the one that trained
