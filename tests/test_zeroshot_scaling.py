"""``scripts/zeroshot_scaling.py``: the scaling curve's table from suite CSVs, K read from the seen
rows, and a refusal of CSVs evaluated under different protocols."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import pytest

from m2oe.core.eval.evaluation import EvalProtocol, MorphologyResult
from m2oe.core.eval.suite import SuiteResult, suite_csv

SCRIPT = Path(__file__).resolve().parents[1] / "scripts" / "zeroshot_scaling.py"
spec = importlib.util.spec_from_file_location("zeroshot_scaling", SCRIPT)
scaling = importlib.util.module_from_spec(spec)
spec.loader.exec_module(scaling)


def suite_file(path: Path, checkpoint: str, lins: dict[str, float], seen: set[str], steps: int = 25) -> Path:
    rows = [
        MorphologyResult(n, lin, 0.2, 0.5 if lin > 0.4 else 0.0, lin, int(lin > 0.4), 2, 50) for n, lin in lins.items()
    ]
    result = SuiteResult("m2oe", checkpoint, EvalProtocol(2, steps), rows, seen, dict.fromkeys(lins, 2), [])
    path.write_text(suite_csv([result]))
    return path


def test_the_curve_counts_training_morphologies_and_averages_the_unseen(tmp_path, capsys):
    few = suite_file(tmp_path / "a.csv", "k1/model.pt", {"a": 0.1, "x": 0.5, "y": 0.3}, {"a"})
    many = suite_file(tmp_path / "b.csv", "k2/model.pt", {"a": 0.1, "b": 0.3, "x": 0.2, "y": 0.2}, {"a", "b"})
    figure = tmp_path / "curve.png"
    assert scaling.main([str(many), str(few), "--figure", str(figure)]) == 0
    table = capsys.readouterr().out
    assert "| m2oe | `k1/model.pt` | 1 | 0.1000 | 0.4000 | 4.00 | 0.2000 | 0.250 (0.500) |" in table
    assert "| m2oe | `k2/model.pt` | 2 | 0.2000 | 0.2000 | 1.00 | 0.2000 | 0.000 (0.000) |" in table
    assert table.index("k1/model.pt") < table.index("k2/model.pt") and figure.stat().st_size > 0


def test_csvs_of_different_protocols_are_refused(tmp_path):
    a = suite_file(tmp_path / "a.csv", "k1/model.pt", {"a": 0.1, "x": 0.5}, {"a"})
    b = suite_file(tmp_path / "b.csv", "k2/model.pt", {"a": 0.1, "x": 0.5}, {"a"}, steps=50)
    with pytest.raises(SystemExit, match="mix protocols"):
        scaling.summarize([a, b])
