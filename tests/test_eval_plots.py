"""Figures 5–7 from synthetic run directories and gate records: written, non-empty, data-dependent."""

from __future__ import annotations

import csv
import json
import math
from pathlib import Path

import numpy as np
import pytest

from m2oe.cli import main
from m2oe.core.eval.evaluation import GateRecord
from m2oe.core.eval.plots import (
    curves_markdown,
    ema,
    expert_heatmap_figure,
    learning_curves_figure,
    load_run,
    query_embedding,
    query_tsne_figure,
    save_figure,
)

MORPHS = ["minimal", "dragon", "tricycle"]


def write_run(run_dir: Path, kind: str, seed: int, iterations: int = 60, offset: float = 0.0) -> Path:
    """A run directory as `m2oe train` writes it: config.json and progress.csv with episode metrics
    (no episode finished in the first two iterations)."""
    run_dir.mkdir(parents=True)
    (run_dir / "config.json").write_text(json.dumps({"policy": {"kind": kind}, "morph_names": MORPHS}))
    rng = np.random.default_rng(seed)
    with (run_dir / "progress.csv").open("w", newline="") as f:
        columns = ["iteration"] + [f"episode/{m}/{n}" for m in ("return", "lin_vel_mae", "ang_vel_mae") for n in MORPHS]
        writer = csv.DictWriter(f, columns)
        writer.writeheader()
        for it in range(1, iterations + 1):
            row: dict[str, object] = {"iteration": it}
            for k, name in enumerate(MORPHS):
                finished = it > 2
                row[f"episode/return/{name}"] = it * (k + 1) + offset + rng.normal() if finished else ""
                row[f"episode/lin_vel_mae/{name}"] = 1.0 / it + 0.01 * rng.random() if finished else ""
                row[f"episode/ang_vel_mae/{name}"] = 2.0 / it + 0.01 * rng.random() if finished else ""
            writer.writerow(row)
    return run_dir


def gate_record(shift: float = 0.0) -> GateRecord:
    rng = np.random.default_rng(0)
    gates = np.full((3, 3, 6), np.nan)
    for i in range(3):
        g = rng.random((i + 1, 6)) + shift * np.arange(6)
        gates[i, : i + 1] = g / g.sum(-1, keepdims=True)
    morph = np.repeat([0, 1, 1, 2, 2, 2], 20)
    module = np.repeat([0, 0, 1, 0, 1, 2], 20)
    queries = rng.normal(size=(len(morph), 8)) + 3.0 * morph[:, None] + shift * module[:, None]
    return GateRecord(MORPHS, gates, queries, morph, module)


def png(path: Path) -> bytes:
    data = path.read_bytes()
    assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 10_000
    return data


@pytest.mark.slow
def test_learning_curves_are_written_and_follow_the_data(tmp_path):
    seeds = [write_run(tmp_path / f"m2oe-{s}", "m2oe", s) for s in range(3)]
    baseline = write_run(tmp_path / "mlp", "jointmlp", 0, iterations=40)
    runs = [load_run(r) for r in [*seeds, baseline]]
    first = png(save_figure(learning_curves_figure(runs), tmp_path / "a.png"))
    shifted = write_run(tmp_path / "mlp-shifted", "jointmlp", 0, iterations=40, offset=25.0)
    second = png(save_figure(learning_curves_figure([*runs[:3], load_run(shifted)]), tmp_path / "b.png"))
    assert first != second


def test_a_panel_without_a_curve_says_no_episode_ended(tmp_path):
    """A short JointMLP run in which no Dragon episode ended: its Dragon panels say why they are empty."""
    run = write_run(tmp_path / "mlp", "jointmlp", 0, iterations=10)
    with (run / "progress.csv").open(newline="") as f:
        rows = list(csv.DictReader(f))
    for row in rows:
        row.update({key: "" for key in row if key.endswith("/dragon")})
    with (run / "progress.csv").open("w", newline="") as f:
        writer = csv.DictWriter(f, list(rows[0]))
        writer.writeheader()
        writer.writerows(rows)
    m2oe = write_run(tmp_path / "m2oe", "m2oe", 1, iterations=10)
    axes = learning_curves_figure([load_run(m2oe), load_run(run)]).axes  # row-major: 3 metrics x 3 morphologies
    notes = [[t.get_text() for t in ax.texts] for ax in axes]
    dragon = MORPHS.index("dragon")
    for i, found in enumerate(notes):
        assert found == (["jointmlp: no dragon episode ended"] if i % len(MORPHS) == dragon else []), i


def test_learning_curve_band_is_the_spread_across_seeds(tmp_path):
    """Two seeds of one policy: the plotted mean and band are those of the smoothed curves."""
    runs = [load_run(write_run(tmp_path / f"s{s}", "m2oe", s, iterations=10)) for s in range(2)]
    axes = learning_curves_figure(runs, span=1).axes  # span 1: no smoothing
    line = axes[0].lines[0]  # return of the first morphology
    x, y = line.get_data()
    raw = np.vstack([r.metrics["return"]["minimal"] for r in runs])
    assert list(x) == list(range(1, 11))
    assert np.allclose(y[2:], raw.mean(0)[2:]) and np.isnan(y[:2]).all()
    assert len(axes[0].collections) == 1  # one band for the two seeds


def test_each_run_draws_every_seed_as_its_own_line(tmp_path):
    """``each_run``: one line per seed, labelled by its run directory, holding that seed's curve."""
    runs = [load_run(write_run(tmp_path / f"m2oe-s{s}", "m2oe", s, iterations=10)) for s in range(3)]
    axes = learning_curves_figure(runs, span=1, each_run=True).axes
    lines = axes[0].lines
    assert [line.get_label() for line in lines] == ["m2oe-s0", "m2oe-s1", "m2oe-s2"]
    for line, run in zip(lines, runs):
        y = line.get_data()[1]
        raw = run.metrics["return"]["minimal"]
        assert np.allclose(y[np.isfinite(raw)], raw[np.isfinite(raw)])
    assert not axes[0].collections  # no band


def test_load_run_refuses_a_directory_without_logs(tmp_path):
    with pytest.raises(ValueError, match="no config.json"):
        load_run(tmp_path)


@pytest.mark.slow
def test_gate_figures_are_written_and_follow_the_data(tmp_path):
    a, b = gate_record(), gate_record(shift=0.5)
    heat_a = png(save_figure(expert_heatmap_figure(a), tmp_path / "heat_a.png"))
    heat_b = png(save_figure(expert_heatmap_figure(b), tmp_path / "heat_b.png"))
    assert heat_a != heat_b
    tsne_a = png(save_figure(query_tsne_figure(a, query_embedding(a)), tmp_path / "tsne_a.png"))
    tsne_b = png(save_figure(query_tsne_figure(b, query_embedding(b)), tmp_path / "tsne_b.png"))
    assert tsne_a != tsne_b


def test_heatmap_shows_experts_by_modules_per_morphology():
    fig = expert_heatmap_figure(gate_record())
    images = [ax.images[0].get_array() for ax in fig.axes if ax.images]
    assert [im.shape for im in images] == [(6, 1), (6, 2), (6, 3)]
    assert all(math.isclose(float(s), 1.0, rel_tol=1e-6) for im in images for s in np.asarray(im).sum(0))


@pytest.mark.slow
def test_report_cli_writes_learning_curves(tmp_path, capsys):
    run = write_run(tmp_path / "run", "jointmlp", 0)
    assert main(["report", str(run), "--out", str(tmp_path / "figs")]) == 0
    png(tmp_path / "figs" / "learning_curves_run.png")  # written outside its run: named by the run
    assert "skipping the expert utilization" in capsys.readouterr().out


def test_the_video_skeleton_joins_every_body_of_every_preset_into_one_figure() -> None:
    from m2oe.morph import DRAGON, MINIMAL, TRICYCLE
    from m2oe.viz.video import check_video_path, skeleton

    for morphology in (MINIMAL, DRAGON, TRICYCLE):
        pairs = skeleton(morphology)
        joined = {0}
        for _ in pairs:  # a union over the segments reaches every body from the first
            joined |= {b for a, b in pairs if a in joined} | {a for a, b in pairs if b in joined}
        assert joined == set(range(len(morphology.body_paths))), morphology.name
        assert len(pairs) == len(morphology.body_paths) - 1  # a tree: one segment per joint
    with pytest.raises(ValueError, match=r"must end in .mp4 or .gif"):
        check_video_path("rollout.avi")


def test_the_curves_table_reads_the_smoothed_curves_at_the_iterations_asked(tmp_path, capsys):
    """`m2oe report --at`: each cell is Fig. 5's smoothed curve at that iteration, the mean row
    averages the morphologies, and an iteration past the run's end is a dash."""
    run_dir = write_run(tmp_path / "m2oe-0", "m2oe", 0, iterations=60)
    run = load_run(run_dir)
    table = curves_markdown([run], [30, 90])
    rows = {line.split(" | ")[1]: line.strip("| \n").split(" | ")[2:] for line in table.splitlines()[2:]}
    assert list(rows) == [*MORPHS, "**mean**"]
    for name in MORPHS:
        smoothed = ema(run.metrics["return"][name])[list(run.iterations).index(30)]
        assert rows[name][0] == f"{smoothed:.3f}" and rows[name][1] == "–"
    # the returns grow with the morphology's index (write_run), so the mean lies between them
    returns = [float(rows[m][0]) for m in MORPHS]
    assert returns[0] < float(rows["**mean**"][0]) < returns[2]
    assert math.isclose(float(rows["**mean**"][0]), sum(returns) / 3, abs_tol=2e-3)
    with pytest.raises(ValueError, match="at least one run directory and one iteration"):
        curves_markdown([run], [])
    with pytest.raises(ValueError, match=r"count from 1; got \[0\]"):
        curves_markdown([run], [30, 0])
    assert main(["report", str(run_dir), "--no-gates", "--at", "30", "--out", str(tmp_path / "figs")]) == 0
    printed = capsys.readouterr().out
    assert "| m2oe-0 | minimal | " + rows["minimal"][0] in printed
