"""Backend discovery: entry points, clear errors, a broken plugin does not hide the others."""

from __future__ import annotations

from importlib import metadata

import pytest

from m2oe.backends import BackendLoadError, BackendNotFoundError, available, load, registry
from m2oe.backends.base import Backend


@pytest.fixture
def with_broken_plugin(monkeypatch):
    """Add an installed-looking backend whose module does not exist."""
    real = metadata.entry_points

    def entry_points(**kwargs):
        eps = list(real(**kwargs))
        if kwargs.get("group") == registry.ENTRY_POINT_GROUP:
            eps.append(metadata.EntryPoint("broken", "m2oe_no_such_module:Backend", registry.ENTRY_POINT_GROUP))
        return eps

    monkeypatch.setattr(registry.metadata, "entry_points", entry_points)


def test_newton_is_registered_and_loads():
    assert "newton" in available()
    backend = load("newton")
    assert isinstance(backend, Backend)
    assert backend.name == "newton"
    assert "cpu" in backend.devices()


def test_unknown_name_lists_installed():
    with pytest.raises(BackendNotFoundError, match="no backend named 'nope'.*newton"):
        load("nope")


@pytest.mark.slow
def test_broken_plugin_is_named_and_others_still_load(with_broken_plugin):
    assert "broken" in available()
    with pytest.raises(BackendLoadError, match="'broken'.*ModuleNotFoundError.*m2oe_no_such_module"):
        load("broken")
    assert load("newton").name == "newton"
    infos = {i.name: i for i in registry.describe()}
    assert infos["broken"].error is not None
    assert infos["newton"].error is None and "cpu" in infos["newton"].devices


@pytest.mark.slow
def test_cli_lists_backends(with_broken_plugin, capsys):
    from m2oe.cli import main

    assert main(["backends"]) == 0  # listed from the metadata: nothing is loaded
    assert "m2oe_no_such_module:Backend" in capsys.readouterr().out
    assert main(["backends", "--check"]) == 1  # one backend failed to load
    out = capsys.readouterr().out
    assert "broken  FAILED" in out
    newton_line = next(line for line in out.splitlines() if line.startswith("newton"))
    assert "cpu" in newton_line
