"""The results figure of one or more result folders (``grasp-bench plot``): four panels, one colour per run.

- success and completion rate with their 95 % intervals: the percentile bootstrap over (scene, seed)
  units of :func:`grasp_bench.protocol.compare.paired_bootstrap`, taken against a baseline of zero
  successes on the same units, so the resampled "difference" is the run's own ratio of sums;
- the attempt outcomes as a stacked bar per run (fractions of its attempts);
- objects removed per size class (the metric table's ``size_class_success``);
- successes / attempts per scene as a heat map (runs x scenes).

Every number is recomputed from the rows of episodes.jsonl (:func:`compute_metrics`). matplotlib is an
optional dependency (the ``plot`` extra) and is imported only here, on the Agg canvas, never through
pyplot, so no global figure state or display is touched. The PNG carries no timestamp or version
(``metadata={"Software": None}``): same folders, same bytes.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from grasp_bench.errors import ConfigError
from grasp_bench.outcome import Outcome
from grasp_bench.protocol.compare import BootstrapConfig, load_result, paired_bootstrap
from grasp_bench.protocol.metrics import SIZE_CLASS_METRICS, compute_metrics
from grasp_bench.protocol.runner import EPISODES_FILE, read_rows

__all__ = ["FIGURE_SIZE_IN", "FIGURE_DPI", "INTERVAL_METRICS", "PlotData", "plot_data", "render_figure", "write_figure"]

FIGURE_SIZE_IN = (13.0, 8.0)
"""Figure width, height in inches."""
FIGURE_DPI = 100
"""Pixels per inch of the PNG (1300 x 800 px)."""
INTERVAL_METRICS = ("success_rate", "completion_rate")
"""The rates drawn with their intervals (first panel)."""
_OUTCOME_ORDER = tuple(o.value for o in Outcome)


@dataclass(frozen=True)
class PlotData:
    """Every value the figure draws, per run in the order given."""

    labels: tuple[str, ...]
    """Legend name of each run: its policy, with the folder where two runs share one."""
    rates: dict[str, tuple[float | None, ...]]
    """INTERVAL_METRICS name -> the rate of each run (None when its denominator is 0)."""
    intervals: dict[str, tuple[tuple[float | None, float | None], ...]]
    """INTERVAL_METRICS name -> (low, high) of each run's 95 % bootstrap interval."""
    outcomes: tuple[str, ...]
    """The outcomes seen in any run, in Outcome order."""
    outcome_fractions: np.ndarray
    """runs x outcomes: fraction of the run's attempts that ended so."""
    size_classes: tuple[str, ...]
    """Size classes with objects present in any run."""
    size_class_rates: np.ndarray
    """runs x size classes: objects removed / present (NaN where none were present)."""
    scenes: tuple[str, ...]
    """Scene names seen in any run, sorted."""
    scene_success: np.ndarray
    """runs x scenes: successes / attempts (NaN where the run has no attempt there)."""
    scene_cells: tuple[tuple[str, ...], ...]
    """runs x scenes: ``"successes/attempts"`` written in each heat-map cell."""


def _labels(results) -> tuple[str, ...]:
    names = [r.label for r in results]
    return tuple(f"{name} ({r.path})" if names.count(name) > 1 else name for name, r in zip(names, results))


def plot_data(paths, bootstrap: BootstrapConfig = BootstrapConfig()) -> PlotData:
    """The figure's values from result folders written by ``grasp-bench evaluate``.

    Raises ConfigError (one line) for a folder that is not a finished run.
    """
    paths = [Path(p) for p in paths]
    if not paths:
        raise ConfigError("plot needs at least one result folder")
    results = [load_result(p) for p in paths]
    metrics = [compute_metrics(read_rows(r.path / EPISODES_FILE)) for r in results]
    rates, intervals = {name: [] for name in INTERVAL_METRICS}, {name: [] for name in INTERVAL_METRICS}
    for result in results:
        counts = result.counts
        zero = replace(counts, numerators=np.zeros_like(counts.numerators))
        entries = paired_bootstrap(zero, counts, bootstrap)
        for name in INTERVAL_METRICS:
            rates[name].append(entries[name]["candidate"]["value"])
            intervals[name].append((entries[name]["ci_low"], entries[name]["ci_high"]))

    seen = {o for m in metrics for o in m["outcomes"]}
    outcomes = tuple(o for o in _OUTCOME_ORDER if o in seen) + tuple(sorted(seen - set(_OUTCOME_ORDER)))
    fractions = np.array([[m["outcomes"].get(o, 0) / m["attempts"] if m["attempts"] else 0.0 for o in outcomes]
                          for m in metrics]).reshape(len(metrics), len(outcomes))

    size_classes = tuple(s.name for s in SIZE_CLASS_METRICS
                         if any(s.rate(m).denominator for m in metrics))
    size_rates = np.array([[np.nan if (v := s.rate(m).value) is None else v
                            for s in SIZE_CLASS_METRICS if s.name in size_classes] for m in metrics],
                          dtype=float).reshape(len(metrics), len(size_classes))

    scenes = tuple(sorted({name for m in metrics for name in m["per_scene"]}))
    scene_success = np.full((len(metrics), len(scenes)), np.nan)
    cells = []
    for i, m in enumerate(metrics):
        row = []
        for j, scene in enumerate(scenes):
            cell = m["per_scene"].get(scene)
            if cell and cell["attempts"]:
                scene_success[i, j] = cell["successes"] / cell["attempts"]
            row.append(f"{cell['successes']}/{cell['attempts']}" if cell else "-")
        cells.append(tuple(row))
    return PlotData(_labels(results), {k: tuple(v) for k, v in rates.items()},
                    {k: tuple(v) for k, v in intervals.items()}, outcomes, fractions, size_classes, size_rates,
                    scenes, scene_success, tuple(cells))


def render_figure(data: PlotData):
    """A matplotlib Figure (Agg canvas) of the four panels; its Axes are ``fig.axes`` in panel order."""
    from matplotlib import colormaps
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=FIGURE_SIZE_IN, dpi=FIGURE_DPI, layout="constrained")
    FigureCanvasAgg(fig)
    ax_rates, ax_outcomes, ax_sizes, ax_scenes = fig.subplots(2, 2).ravel()
    n = len(data.labels)
    colours = [f"C{i % 10}" for i in range(n)]
    width = 0.8 / n

    x = np.arange(len(INTERVAL_METRICS))
    for i, label in enumerate(data.labels):
        values = [data.rates[m][i] for m in INTERVAL_METRICS]
        heights = [np.nan if v is None else v for v in values]
        low = [0.0 if v is None or lo is None else v - lo for v, (lo, _) in
               zip(values, (data.intervals[m][i] for m in INTERVAL_METRICS))]
        high = [0.0 if v is None or hi is None else hi - v for v, (_, hi) in
                zip(values, (data.intervals[m][i] for m in INTERVAL_METRICS))]
        ax_rates.bar(x + (i - (n - 1) / 2) * width, heights, width, yerr=[low, high], capsize=3,
                     color=colours[i], label=label)
    ax_rates.set_xticks(x, [m.replace("_", " ") for m in INTERVAL_METRICS])
    ax_rates.set_ylim(0, 1.05)
    ax_rates.set_ylabel("rate")
    ax_rates.set_title("success / completion (95 % bootstrap interval over scene x seed)")
    ax_rates.legend(loc="upper right", fontsize="small")

    bottom = np.zeros(n)
    failure_colours = colormaps["YlOrRd"]  # a failure keeps its colour whichever outcomes a figure shows
    for j, outcome in enumerate(data.outcomes):
        k = _OUTCOME_ORDER.index(outcome) if outcome in _OUTCOME_ORDER else len(_OUTCOME_ORDER)
        colour = "tab:green" if outcome == Outcome.SUCCESS.value else failure_colours(0.15 + 0.85 * k / len(_OUTCOME_ORDER))
        ax_outcomes.bar(np.arange(n), data.outcome_fractions[:, j], 0.6, bottom=bottom, label=outcome, color=colour)
        bottom += data.outcome_fractions[:, j]
    ax_outcomes.set_xticks(np.arange(n), data.labels)
    ax_outcomes.set_ylim(0, 1.0)
    ax_outcomes.set_ylabel("fraction of attempts")
    ax_outcomes.set_title("attempt outcomes")
    ax_outcomes.legend(loc="center left", bbox_to_anchor=(1.0, 0.5), fontsize="small")

    xs = np.arange(len(data.size_classes))
    for i, label in enumerate(data.labels):
        ax_sizes.bar(xs + (i - (n - 1) / 2) * width, data.size_class_rates[i], width, color=colours[i], label=label)
    ax_sizes.set_xticks(xs, list(data.size_classes))
    ax_sizes.set_ylim(0, 1.05)
    ax_sizes.set_ylabel("objects removed / present")
    ax_sizes.set_title("per size class (small < 4 cm, medium 4-7 cm, large 7-10 cm)")

    image = ax_scenes.imshow(np.ma.masked_invalid(data.scene_success), vmin=0, vmax=1, cmap="viridis", aspect="auto")
    ax_scenes.set_xticks(np.arange(len(data.scenes)), list(data.scenes))
    ax_scenes.set_yticks(np.arange(n), data.labels)
    for i in range(n):
        for j in range(len(data.scenes)):
            value = data.scene_success[i, j]
            ax_scenes.text(j, i, data.scene_cells[i][j], ha="center", va="center",
                           color="black" if np.isfinite(value) and value > 0.6 else "white")
    ax_scenes.set_title("success per scene (successes/attempts)")
    fig.colorbar(image, ax=ax_scenes, label="success rate")
    return fig


def write_figure(paths, out: Path | str, bootstrap: BootstrapConfig = BootstrapConfig()) -> PlotData:
    """Write the figure of the result folders ``paths`` to ``out`` (PNG); returns what it drew."""
    data = plot_data(paths, bootstrap)
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    render_figure(data).savefig(out, format="png", metadata={"Software": None})
    return data
