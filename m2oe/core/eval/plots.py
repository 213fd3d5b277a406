"""The paper's figures as PNG files: learning curves (Fig. 5), expert utilization (Fig. 6) and the
t-SNE of gate query features (Fig. 7).

Figures are drawn on :class:`matplotlib.figure.Figure` objects with the Agg canvas, never through
pyplot, so plotting needs no display and leaves no global state behind; each PNG is written
atomically.

Fig. 5 (the paper: "Solid lines show the EMA-smoothed (span = 50) mean performance across three
seeds, while shaded bands represent the mean ± 1 standard deviation"): each run's per-morphology
curve is smoothed with an exponential moving average of span 50 first, then the runs of one policy
kind are averaged over the iterations they all reached, the band being ± one standard deviation
across them.
"""

from __future__ import annotations

import csv
import io
import json
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from matplotlib.figure import Figure
from matplotlib.lines import Line2D

from m2oe.core.eval.evaluation import GateRecord
from m2oe.core.io import atomic_write

EMA_SPAN = 50
CURVE_METRICS = {
    "return": "episodic return",
    "lin_vel_mae": "lin. vel. error (m/s)",
    "ang_vel_mae": "ang. vel. error (rad/s)",
}
MODULE_MARKERS = ("o", "s", "^", "D", "v", "P", "X", "*")
EXACT_TSNE_POINTS = 500


def ema(values: np.ndarray, span: int = EMA_SPAN) -> np.ndarray:
    """Exponential moving average with ``alpha = 2 / (span + 1)``, started at the first finite
    value; NaN entries (iterations in which no episode finished) hold the previous average."""
    if span < 1:
        raise ValueError(f"EMA span must be >= 1, got {span!r}")
    alpha = 2.0 / (span + 1.0)
    out = np.full(len(values), np.nan)
    average = math.nan
    for i, x in enumerate(np.asarray(values, dtype=float)):
        if math.isfinite(x):
            average = x if math.isnan(average) else alpha * x + (1.0 - alpha) * average
        out[i] = average
    return out


@dataclass
class RunCurves:
    """One training run's per-morphology episode metrics by iteration, from its ``progress.csv``."""

    run_dir: Path
    policy_kind: str
    morph_names: list[str]
    iterations: np.ndarray
    metrics: dict[str, dict[str, np.ndarray]]  # metric -> morphology -> [iterations]


def load_run(run_dir: Path | str) -> RunCurves:
    """Read a run directory written by ``m2oe train`` (``config.json`` and ``progress.csv``)."""
    run_dir = Path(run_dir)
    config_path, progress_path = run_dir / "config.json", run_dir / "progress.csv"
    for needed in (config_path, progress_path):
        if not needed.exists():
            raise ValueError(f"{str(run_dir)!r} is not a run directory of `m2oe train`: it has no {needed.name}")
    try:
        config = json.loads(config_path.read_text())
        with progress_path.open(newline="") as f:
            rows = list(csv.DictReader(f))
    except (UnicodeDecodeError, json.JSONDecodeError, RecursionError, csv.Error) as exc:
        raise ValueError(f"{str(run_dir)!r}: its config.json or progress.csv cannot be read ({exc})") from exc
    if not rows:
        raise ValueError(f"{str(progress_path)!r} holds no iteration yet")
    if not (
        isinstance(config, dict)
        and isinstance(config.get("morph_names"), list)
        and isinstance(config.get("policy"), dict)
    ):
        raise ValueError(f"{str(config_path)!r} is not the object `m2oe train` writes (morph_names, policy)")
    morphs = list(config["morph_names"])

    def column(key: str) -> np.ndarray:
        return np.array([float(r[key]) if r.get(key) not in (None, "") else math.nan for r in rows])

    metrics = {metric: {m: column(f"episode/{metric}/{m}") for m in morphs} for metric in CURVE_METRICS}
    return RunCurves(run_dir, str(config["policy"]["kind"]), morphs, column("iteration"), metrics)


def _policy_band(
    runs: list[RunCurves], metric: str, morph: str, span: int
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Iterations every run reached, and the mean and std across runs of the smoothed curves."""
    common = sorted(set.intersection(*(set(r.iterations.tolist()) for r in runs)))
    curves = []
    for r in runs:
        smoothed = ema(r.metrics[metric][morph], span)
        position = {it: i for i, it in enumerate(r.iterations.tolist())}
        curves.append(smoothed[[position[it] for it in common]])
    stacked = np.vstack(curves)
    return np.asarray(common), stacked.mean(axis=0), stacked.std(axis=0)


def learning_curves_figure(runs: list[RunCurves], span: int = EMA_SPAN, each_run: bool = False) -> Figure:
    """Fig. 5: one column per morphology, rows for return and the two tracking errors; one colour
    per policy kind, mean ± 1 std across its runs (seeds), or with ``each_run`` one line per run
    (every seed's own curve).  A panel where a curve is missing (no episode of that morphology
    ended in its runs, as in a short run) says so."""
    if not runs:
        raise ValueError("learning curves need at least one run directory")
    if each_run:
        groups = {r.run_dir.name: [r] for r in runs}
    else:
        groups = {
            kind: [r for r in runs if r.policy_kind == kind] for kind in dict.fromkeys(r.policy_kind for r in runs)
        }
    morphs = list(dict.fromkeys(m for r in runs for m in r.morph_names))
    colors = {label: f"C{i}" for i, label in enumerate(groups)}
    fig = Figure(figsize=(4.0 * len(morphs), 2.8 * len(CURVE_METRICS)), layout="constrained")
    axes = fig.subplots(len(CURVE_METRICS), len(morphs), squeeze=False, sharex=True)
    for col, morph in enumerate(morphs):
        axes[0, col].set_title(morph.replace("_", " ").title())
        for row, (metric, label) in enumerate(CURVE_METRICS.items()):
            ax = axes[row, col]
            none_ended = []  # groups with no curve here: no episode of this morphology ended in their runs
            for name, members in groups.items():
                group = [r for r in members if morph in r.morph_names]
                if not group:
                    continue
                x, mean, std = _policy_band(group, metric, morph, span)
                if not np.isfinite(mean).any():
                    none_ended.append(name)
                legend = name if each_run else f"{name} ({len(group)} run{'s' if len(group) > 1 else ''})"
                ax.plot(x, mean, color=colors[name], label=legend)
                if len(group) > 1:
                    ax.fill_between(x, mean - std, mean + std, color=colors[name], alpha=0.25, linewidth=0)
            if none_ended:
                note = "\n".join(f"{name}: no {morph} episode ended" for name in none_ended)
                ax.text(0.5, 0.5, note, transform=ax.transAxes, ha="center", va="center", color="0.35")
            ax.grid(alpha=0.3)
            if col == 0:
                ax.set_ylabel(label)
            if row == len(CURVE_METRICS) - 1:
                ax.set_xlabel("iteration")
    axes[0, 0].legend(loc="best", fontsize="small")
    fig.suptitle(f"Learning curves (EMA span {span})")
    return fig


def curve_at(run: RunCurves, metric: str, morph: str, iteration: int, span: int = EMA_SPAN) -> float:
    """The smoothed curve of one morphology at ``iteration``, as Fig. 5 draws it there: its value at
    the last logged iteration not after it; NaN where the run had not reached it or no episode of
    that morphology had ended."""
    reached = np.flatnonzero(run.iterations <= iteration)
    if not len(reached) or run.iterations.max() < iteration:
        return math.nan
    return float(ema(run.metrics[metric][morph], span)[reached[-1]])


def curves_markdown(runs: list[RunCurves], iterations: list[int], span: int = EMA_SPAN) -> str:
    """Fig. 5's curves read off as a table: for each run and morphology the smoothed return and
    tracking errors at each of ``iterations``, and their mean over the run's morphologies; a dash
    where the run had not reached the iteration."""
    if not runs or not iterations:
        raise ValueError("a table of the curves needs at least one run directory and one iteration")
    if bad := [it for it in iterations if it < 1]:
        raise ValueError(f"iterations of a run count from 1; got {bad}")
    header = ["run", "morphology"] + [f"{metric} @ {it}" for metric in CURVE_METRICS for it in iterations]
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]

    def cells(values: list[list[float]]) -> list[str]:
        return [f"{v:.3f}" if math.isfinite(v) else "–" for row in values for v in row]

    for run in runs:
        per_morph = {
            m: [[curve_at(run, metric, m, it, span) for it in iterations] for metric in CURVE_METRICS]
            for m in run.morph_names
        }
        for morph, values in per_morph.items():
            lines.append("| " + " | ".join([run.run_dir.name, morph, *cells(values)]) + " |")
        mean = [
            [float(np.nanmean(column)) if np.isfinite(column).any() else math.nan for column in zip(*rows)]
            for rows in zip(*per_morph.values())
        ]
        lines.append("| " + " | ".join([run.run_dir.name, "**mean**", *cells(mean)]) + " |")
    return "\n".join(lines) + "\n"


def expert_heatmap_figure(record: GateRecord) -> Figure:
    """Fig. 6: mean gate value per expert (rows) and module (columns), one panel per morphology,
    on one colour scale."""
    n_morph, _, n_experts = record.mean_gates.shape
    modules_of = [int(np.isfinite(record.mean_gates[i, :, 0]).sum()) for i in range(n_morph)]
    fig = Figure(figsize=(2.5 + 0.5 * n_morph + 0.9 * sum(modules_of), 4.0), layout="constrained")
    axes = fig.subplots(1, n_morph, squeeze=False, width_ratios=[max(m, 1) for m in modules_of])[0]
    vmax = float(np.nanmax(record.mean_gates))
    image = None
    for i, (ax, name) in enumerate(zip(axes, record.morph_names)):
        values = record.mean_gates[i, : modules_of[i]].T  # [K, modules]
        image = ax.imshow(values, cmap="viridis", vmin=0.0, vmax=vmax, aspect="auto")
        for (k, m), v in np.ndenumerate(values):
            ax.text(
                m,
                k,
                f"{v:.2f}",
                ha="center",
                va="center",
                fontsize="small",
                color="black" if v > 0.6 * vmax else "white",
            )
        ax.set_title(name.replace("_", " ").title())
        ax.set_xticks(range(modules_of[i]), [f"module {m}" for m in range(modules_of[i])], rotation=45)
        ax.set_yticks(range(n_experts), [f"expert {k}" for k in range(n_experts)] if i == 0 else [])
    fig.colorbar(image, ax=list(axes), label="mean gate value")
    fig.suptitle("Expert utilization over test episodes")
    return fig


def query_embedding(record: GateRecord, seed: int = 0) -> np.ndarray:
    """2-D t-SNE embedding of the gate query features ``[N, 2]`` (scikit-learn).  Up to
    ``EXACT_TSNE_POINTS`` points use the exact gradient (O(N²), accurate and quick for small sets),
    more use Barnes-Hut."""
    from sklearn.manifold import TSNE

    n = len(record.queries)
    if n < 3:
        raise ValueError(f"t-SNE needs at least 3 query features, got {n}")
    tsne = TSNE(
        n_components=2,
        perplexity=min(30.0, (n - 1) / 3.0),
        init="pca",
        random_state=seed,
        method="exact" if n <= EXACT_TSNE_POINTS else "barnes_hut",
    )
    return tsne.fit_transform(record.queries)


def query_tsne_figure(record: GateRecord, embedding: np.ndarray) -> Figure:
    """Fig. 7: the query features' t-SNE embedding, coloured by morphology, marked by module."""
    fig = Figure(figsize=(6.5, 5.5), layout="constrained")
    ax = fig.subplots()
    for i, name in enumerate(record.morph_names):
        for module in np.unique(record.query_module[record.query_morph == i]):
            pick = (record.query_morph == i) & (record.query_module == module)
            ax.scatter(
                *embedding[pick].T,
                s=8,
                alpha=0.6,
                color=f"C{i}",
                marker=MODULE_MARKERS[int(module) % len(MODULE_MARKERS)],
            )
    morph_handles = [
        Line2D([], [], color=f"C{i}", marker="o", linestyle="", label=n.replace("_", " ").title())
        for i, n in enumerate(record.morph_names)
    ]
    modules = sorted(int(m) for m in np.unique(record.query_module))
    module_handles = [
        Line2D([], [], color="gray", marker=MODULE_MARKERS[m % len(MODULE_MARKERS)], linestyle="", label=f"module {m}")
        for m in modules
    ]
    ax.add_artist(ax.legend(handles=morph_handles, loc="upper left", fontsize="small", title="morphology"))
    ax.legend(handles=module_handles, loc="lower right", fontsize="small", title="module")
    ax.set_xticks([])
    ax.set_yticks([])
    ax.set_title("t-SNE of gate query features")
    return fig


def save_figure(fig: Figure, path: Path | str, dpi: int = 120) -> Path:
    """Write ``fig`` as a PNG, atomically."""
    buffer = io.BytesIO()
    fig.savefig(buffer, format="png", dpi=dpi)
    path = Path(path)
    atomic_write(path, lambda f: f.write(buffer.getvalue()))
    return path
