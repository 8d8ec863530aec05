"""`grasp-bench plot`: the figure is written, is a PNG of the documented size, draws the runs' own numbers
(read back from the Axes), is byte-identical for the same folders, and a non-run folder is a one-line error."""

import json
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("matplotlib")

from grasp_bench.cli import main  # noqa: E402
from grasp_bench.errors import ConfigError  # noqa: E402
from grasp_bench.protocol.plots import FIGURE_DPI, FIGURE_SIZE_IN, plot_data, render_figure, write_figure  # noqa: E402

RESULTS = Path(__file__).resolve().parent.parent / "results" / "delicate"
RUNS = [RESULTS / "random", RESULTS / "antipodal"]


def _metrics(run: Path) -> dict:
    return json.loads((run / "summary.json").read_text(encoding="utf-8"))["metrics"]


def test_figure_written_with_the_runs_numbers(tmp_path, capsys):
    from PIL import Image

    out = tmp_path / "fig.png"
    data = write_figure(RUNS, out)
    assert capsys.readouterr() == ("", "")  # the library prints nothing
    with Image.open(out) as image:
        assert image.format == "PNG"
        assert image.size == (round(FIGURE_SIZE_IN[0] * FIGURE_DPI), round(FIGURE_SIZE_IN[1] * FIGURE_DPI))
    assert data.labels == ("random", "antipodal")

    fig = render_figure(data)
    ax_rates, ax_outcomes, ax_sizes, ax_scenes = fig.axes[:4]
    recorded = [_metrics(run) for run in RUNS]
    # panel 1: bars grouped by run (random's success, completion; then antipodal's), each with its interval
    heights = [p.get_height() for p in ax_rates.patches]
    expected = [m[k]["value"] for m in recorded for k in ("success_rate", "completion_rate")]
    assert np.allclose(heights, expected)
    for i, m in enumerate(recorded):
        low, high = data.intervals["success_rate"][i]
        assert low < m["success_rate"]["value"] < high
        assert 0.0 <= low and high <= 1.0
    # panel 2: stacked outcome fractions; successes are the first layer and every stack reaches 1
    assert data.outcomes[0] == "success"
    stacks = np.array([p.get_height() for p in ax_outcomes.patches]).reshape(len(data.outcomes), len(RUNS))
    assert np.allclose(stacks.sum(axis=0), 1.0)
    for i, m in enumerate(recorded):
        assert stacks[0, i] == pytest.approx(m["outcomes"]["success"] / m["attempts"])
        assert stacks[data.outcomes.index("collision_on_approach"), i] == pytest.approx(
            m["outcomes"].get("collision_on_approach", 0) / m["attempts"])
    # panel 3: size classes with objects present (no large object in the delicate set)
    assert data.size_classes == ("small", "medium")
    sizes = [p.get_height() for p in ax_sizes.patches]
    assert np.allclose(sizes, [m["size_class_success"][c]["value"] for m in recorded for c in data.size_classes])
    # panel 4: the heat map's array and its cell texts are the per-scene successes/attempts
    shown = ax_scenes.images[0].get_array()
    for i, m in enumerate(recorded):
        for j, scene in enumerate(data.scenes):
            cell = m["per_scene"][scene]
            assert shown[i, j] == pytest.approx(cell["successes"] / cell["attempts"])
    texts = {t.get_text() for t in ax_scenes.texts}
    assert {f"{c['successes']}/{c['attempts']}" for m in recorded for c in m["per_scene"].values()} <= texts

    again = tmp_path / "again.png"
    write_figure(RUNS, again)
    assert again.read_bytes() == out.read_bytes()  # no timestamp, no version in the file


def test_cli_writes_the_figure(tmp_path, capsys):
    out = tmp_path / "sub" / "fig.png"
    assert main(["plot", str(RUNS[1]), "--out", str(out)]) == 0
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert "antipodal" in capsys.readouterr().out


def test_a_folder_that_is_not_a_run_is_a_one_line_error(tmp_path, capsys):
    (tmp_path / "notes.txt").write_text("not a run\n", encoding="utf-8")
    out = tmp_path / "fig.png"
    assert main(["plot", str(RUNS[1]), str(tmp_path), "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("grasp-bench plot: error: ") and str(tmp_path) in err
    assert not out.exists()
    with pytest.raises(ConfigError, match="episodes.jsonl"):
        plot_data([tmp_path])
