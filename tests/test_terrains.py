"""Terrain kinds (:mod:`m2oe.terrains`): the built-ins' heights, their text, their registry and a
plugin's kind found through the entry-point group ``m2oe.terrains``; training and evaluation pick
any of them.  Only the plugin's training run simulates (two iterations on the MuJoCo plugin)."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import numpy as np
import pytest

import m2oe.cli.train as train_cli
import m2oe.cli.train_config as train_config
from m2oe.backends import TerrainSpec
from m2oe.cli import main, parse
from m2oe.cli.eval import protocol_from
from m2oe.core.eval.evaluation import EvalProtocol
from m2oe.core.task.config import TaskConfig
from m2oe.core.validation import from_fields
from m2oe.terrains import Flat, Rough, TerrainLoadError, Wave, available, terrain_class
from m2oe.terrains import parse as parse_terrain

REPO = Path(__file__).resolve().parents[1]
PLUGIN = Path(__file__).parent / "terrain_plugin"  # the installable example package
BUILTIN = {"flat": Flat, "rough": Rough, "wave": Wave}


def register(site: Path, monkeypatch, distribution: str, entry_points: str) -> None:
    """What ``pip install`` leaves for the entry points: a dist-info with ``entry_points.txt``, on sys.path."""
    info = site / f"{distribution.replace('-', '_')}-0.1.0.dist-info"
    info.mkdir(parents=True)
    (info / "METADATA").write_text(f"Metadata-Version: 2.1\nName: {distribution}\nVersion: 0.1.0\n")
    (info / "entry_points.txt").write_text(f"[m2oe.terrains]\n{entry_points}\n")
    monkeypatch.syspath_prepend(str(site))


@pytest.fixture
def ridges(tmp_path, monkeypatch):
    """The test package's ``ridges`` kind, registered as its pyproject.toml declares it."""
    monkeypatch.syspath_prepend(str(PLUGIN))
    register(tmp_path / "site", monkeypatch, "m2oe-ridges", "ridges = m2oe_ridges:Ridges")


def test_the_builtin_kinds_are_registered_through_the_entry_point_group():
    assert set(BUILTIN) <= set(available())
    for name, cls in BUILTIN.items():
        assert terrain_class(name) is cls and cls.name == name


@pytest.mark.parametrize("terrain", [Flat(), Wave(), Rough(), Wave(0.1, 2.5), Rough(0.2, 0.5, 7)])
def test_text_reads_back(terrain):
    assert parse_terrain(str(terrain)) == terrain


def test_named_parameters_change_and_the_others_keep_their_defaults():
    assert parse_terrain("rough: amplitude=0.1, seed=3") == Rough(amplitude=0.1, feature_size=1.0, seed=3)
    assert TerrainSpec("wave:wavelength=2").ground == Wave(amplitude=0.08, wavelength=2.0)


@pytest.mark.parametrize(
    "text, message",
    [
        ("moon", r"^terrain 'moon' is unknown; known terrains: flat, rough, wave$"),
        ("rough:amp=1", r"^terrain 'rough' has no parameter 'amp'; its parameters: amplitude, feature_size, seed$"),
        ("rough:amplitude=-0.1", r"^terrain 'rough': amplitude = -0.1 is invalid; expected a finite number >= 0$"),
        ("rough:amplitude=inf", r"amplitude = inf is invalid; expected a finite number >= 0$"),
        ("wave:wavelength=0", r"^terrain 'wave': wavelength = 0.0 is invalid; expected a finite number > 0$"),
        ("rough:seed=1.5", r"^terrain 'rough': seed = '1.5' is invalid; expected an integer$"),
        ("rough:seed=-1", r"seed = -1 is invalid; expected an integer in \[0, 2\*\*32\)$"),
        ("rough:amplitude", r"'amplitude' is not NAME=VALUE"),
    ],
)
def test_bad_terrains_are_refused_in_one_line(text, message):
    with pytest.raises(ValueError, match=message):
        parse_terrain(text)


def test_wave_keeps_the_papers_numbers():
    wave = TerrainSpec("wave")
    assert wave.ground == Wave(amplitude=0.08, wavelength=3.0)
    x, y = np.array([0.75, 0.3, -1.1]), np.array([0.0, 1.2, 0.4])
    np.testing.assert_allclose(wave.height(x, y), 0.08 * np.sin(2 * np.pi * x / 3.0) * np.cos(2 * np.pi * y / 3.0))
    assert wave.spawn_clearance == pytest.approx(0.16) and wave.heightfield_cell == pytest.approx(3.0 / 16)


def test_flat_ground_is_level_and_needs_no_heightfield():
    flat = TerrainSpec()
    assert flat.ground == Flat() and flat.kind == "flat"
    assert flat.heightfield_cell is None and flat.spawn_clearance == 0.0
    assert np.all(flat.height(np.linspace(-5, 5, 11), 3.0) == 0.0)


def test_rough_ground_is_seeded_bounded_smooth_and_scales_with_its_feature_size():
    rng = np.random.default_rng(0)
    x, y = rng.uniform(-40, 40, (2, 2000))
    ground = Rough(amplitude=0.1, feature_size=1.0, seed=3)
    h = ground.height(x, y)
    assert np.array_equal(h, Rough(amplitude=0.1, seed=3).height(x, y))  # the seed decides the ground
    assert not np.allclose(h, Rough(amplitude=0.1, seed=4).height(x, y))
    assert np.abs(h).max() <= 0.1 and h.std() > 0.02  # within ±amplitude, and not level
    np.testing.assert_allclose(Rough(0.1, 2.0, 3).height(2 * x, 2 * y), h)  # feature_size stretches it
    period = Rough.PERIOD * ground.feature_size
    np.testing.assert_allclose(ground.height(x + period, y - period), h)
    # smoothstep blending: no steps and no kinks at the lattice lines
    eps = 1e-6
    k = np.arange(-5, 5) + 0.0
    np.testing.assert_allclose(ground.height(k - eps, 0.3), ground.height(k + eps, 0.3), atol=1e-6)
    slope_left = (ground.height(k, 0.3) - ground.height(k - 1e-4, 0.3)) / 1e-4
    slope_right = (ground.height(k + 1e-4, 0.3) - ground.height(k, 0.3)) / 1e-4
    np.testing.assert_allclose(slope_left, slope_right, atol=1e-3)
    assert ground.relief == pytest.approx(0.2) and ground.cell == pytest.approx(0.125)


def test_a_plugin_kind_is_found_by_name_and_listed(ridges, capsys):
    ground = parse_terrain("ridges:height_m=0.2")
    assert type(ground).__module__ == "m2oe_ridges" and ground.relief == 0.2
    np.testing.assert_allclose(TerrainSpec(ground).height(np.array([0.0, 1.0, 2.0]), 0.0), [0.0, 0.2, 0.0], atol=1e-12)
    assert main(["terrains"]) == 0
    out = capsys.readouterr().out
    listed = {line.split()[0]: line.split(None, 3)[1:] for line in out.splitlines()[:-1]}
    assert set(listed) == {"flat", "ridges", "rough", "wave"}
    assert listed["ridges"] == [
        "m2oe-ridges",
        "0.1.0",
        "parallel ridges across x, height * sin^2(pi x / spacing) (height_m=0.1, spacing=2.0)",
    ]


def test_a_broken_plugin_is_left_out_and_named_in_one_line(tmp_path, monkeypatch, capsys):
    register(
        tmp_path,
        monkeypatch,
        "m2oe-broken",
        "broken = m2oe_no_such_module:Bumps\nnotakind = json:dumps\nmisnamed = m2oe.terrains.kinds:Wave",
    )
    assert main(["terrains"]) == 1
    lines = capsys.readouterr().out.splitlines()
    listed = {line.split()[0]: line for line in lines[:-1]}
    assert set(listed) == {"broken", "flat", "misnamed", "notakind", "rough", "wave"}
    assert (
        "LEFT OUT: terrain 'broken' (m2oe_no_such_module:Bumps) failed to import: ModuleNotFoundError"
        in listed["broken"]
    )
    assert "not a Terrain subclass" in listed["notakind"] and "whose name is 'wave'" in listed["misnamed"]
    assert "LEFT OUT" not in listed["rough"]  # the others are listed as usual
    with pytest.raises(TerrainLoadError, match=r"^terrain 'broken' .* failed to import: ModuleNotFoundError"):
        parse_terrain("broken")
    assert parse_terrain("rough") == Rough()


# --- training and evaluation pick a terrain ------------------------------------------------------


def configs_of(*argv: str) -> dict:
    _, args = parse(["train", *argv])
    return train_config.build_configs(args, {}, on_cpu=False)


def test_train_takes_any_terrain_from_the_option_or_a_config_key():
    assert configs_of()["task"].terrain == "flat"
    assert configs_of("--terrain", "rough:amplitude=0.1")["task"].terrain == "rough:amplitude=0.1"
    assert configs_of("--set", "task.terrain=wave")["task"].terrain == "wave"


def test_a_checkpoint_trained_on_an_uninstalled_kind_still_loads_its_task():
    """Only training resolves the kind: evaluation builds its own protocol's terrain."""
    task = from_fields(TaskConfig, {**dataclasses.asdict(TaskConfig()), "terrain": "ridges:height_m=0.2"})
    assert task.terrain == "ridges:height_m=0.2"
    with pytest.raises(ValueError, match=r"TaskConfig.terrain = '' is invalid; expected a terrain kind's text"):
        TaskConfig(terrain="")


def test_a_run_recorded_before_terrains_trains_on_flat_ground():
    saved = json.loads((REPO / "results/table3-cpu/m2oe/config.json").read_text())["train"]["task"]
    assert "terrain" not in saved
    assert from_fields(TaskConfig, saved).terrain == "flat"
    old = {k: v for k, v in dataclasses.asdict(TaskConfig()).items() if k != "terrain"}
    assert from_fields(TaskConfig, old) == TaskConfig()


@pytest.mark.parametrize(
    "argv, message",
    [
        (["--terrain", "moon"], "terrain 'moon' is unknown; known terrains: flat, rough, wave"),
        (["--set", "task.terrain=rough:feature_size=0"], "feature_size = 0.0 is invalid; expected a finite number > 0"),
    ],
)
def test_train_refuses_a_bad_terrain_in_one_line_before_a_scene(argv, message, monkeypatch, capsys):
    monkeypatch.setattr(train_cli, "build_env", lambda *a, **k: pytest.fail("a scene was built"))
    assert main(["train", *argv, "--print-config"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("m2oe train: error: ") and message in err and len(err.splitlines()) == 1


def test_eval_takes_any_registered_kind_and_refuses_others():
    _, args = parse(["eval", "x.pt", "--terrain", "rough:amplitude=0.1", "--envs", "2", "--steps", "3"])
    assert protocol_from(args, "cpu").terrain == "rough:amplitude=0.1"
    with pytest.raises(ValueError, match=r"^evaluation terrain 'moon' is unknown; known terrains: flat, rough, wave$"):
        EvalProtocol(terrain="moon")


@pytest.mark.slow
@pytest.mark.sim
def test_a_plugin_terrain_trains_two_iterations_and_a_resume_keeps_it(ridges, tmp_path, monkeypatch):
    pytest.importorskip("m2oe_mujoco")
    grounds = []

    def build_env(*args, **kwargs):
        env = real_build_env(*args, **kwargs)
        grounds.append(env.scene.spec.terrain.ground)
        return env

    real_build_env = train_cli.build_env
    monkeypatch.setattr(train_cli, "build_env", build_env)
    run = tmp_path / "run"
    small = ["--policy", "jointmlp", "--morphs", "minimal", "--envs", "2", "--device", "cpu", "--backend", "mujoco"]
    small += ["--threads", "1"]  # one process: the terrain plugin and the patched builder are this one's
    assert main(["train", *small, "--terrain", "ridges:height_m=0.15", "--iterations", "2", "--out", str(run)]) == 0
    config = json.loads((run / "config.json").read_text())
    assert config["train"]["task"]["terrain"] == "ridges:height_m=0.15"
    assert main(["train", "--resume", str(run), "--iterations", "3", "--device", "cpu"]) == 0
    assert [type(g).__name__ for g in grounds] == ["Ridges", "Ridges"] and grounds[1].height_m == 0.15
    rows = (run / "progress.csv").read_text().splitlines()
    assert len(rows) == 1 + 3  # a header and three iterations
