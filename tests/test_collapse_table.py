"""benchmarks/collapse_table.py reads score files against the shipping thresholds, one verdict per file."""

from __future__ import annotations

import importlib.util
import json
from pathlib import Path

SCRIPT = Path(__file__).resolve().parents[1] / "benchmarks" / "collapse_table.py"


def _load_script():
    spec = importlib.util.spec_from_file_location("collapse_table", SCRIPT)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_collapse_table_names_what_each_score_file_misses(tmp_path):
    working = {"family": "finegrasp", "top50_views": 4.0, "top50_views_nms": 6.6, "seed_views_distinct": 9.6,
               "widths_distinct": 57.0, "score_std": 0.49, "score_spearman": 0.4}
    # the collapsed FineGrasp of results/collapsed_v1, rounded
    collapsed = {"family": "finegrasp", "top50_views": 1.2, "top50_views_nms": 1.0, "seed_views_distinct": 1.3,
                 "widths_distinct": 1.0, "score_std": 2e-5, "score_spearman": -0.49}
    old = {k: v for k, v in working.items() if k != "top50_views_nms"}  # written before the NMS count existed
    paths = []
    for name, row in (("working", working), ("collapsed", collapsed), ("old", old)):
        paths.append(tmp_path / f"score_{name}.json")
        paths[-1].write_text(json.dumps(row))
    rows = _load_script().table(paths).splitlines()
    assert rows[0].startswith("Thresholds: top50_views_nms >= 3")
    verdict = {line.split("`")[1]: line.rsplit("|", 2)[1].strip() for line in rows if line.startswith("| `")}
    assert verdict[str(paths[0])] == "none"
    assert verdict[str(paths[1])] == "top50_views_nms, widths_distinct, score_std, score_spearman, seed_views_distinct"
    assert verdict[str(paths[2])] == "top50_views_nms"  # a missing figure is a miss, never a pass


def test_default_glob_reads_results_and_shipped_checkpoints():
    """The table's default covers the kept runs and the shipped files alike ({a,b} expanded by hand: glob
    has no braces)."""
    script = _load_script()
    assert script._alternatives("{results,checkpoints}/**/score_*val6000*.json") == [
        "results/**/score_*val6000*.json", "checkpoints/**/score_*val6000*.json"]
    assert script._alternatives("results/x.json") == ["results/x.json"]
