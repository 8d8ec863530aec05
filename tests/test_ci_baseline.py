"""The checkpoint workflow's default baseline is a run the code of today would pair with."""

from __future__ import annotations

import json
import re
from pathlib import Path

from grasp_bench.protocol.compare import load_result
from grasp_bench.protocol.provenance import command_grids

ROOT = Path(__file__).resolve().parents[1]
WORKFLOW = ROOT / ".github" / "workflows" / "benchmark-checkpoint.yml"


def _default_baseline() -> Path:
    found = set(re.findall(r"'(results/[^']+)'", WORKFLOW.read_text(encoding="utf-8")))
    found |= set(re.findall(r'default: "(results/[^"]+)"', WORKFLOW.read_text(encoding="utf-8")))
    assert len(found) == 1, f"the workflow names more than one default baseline: {sorted(found)}"
    return ROOT / found.pop()


def test_the_workflows_default_baseline_is_a_finished_delicate_run_of_seeds_0_to_4():
    baseline = _default_baseline()
    result = load_result(baseline)  # refuses an unfinished or foreign folder with a clear error
    config = result.summary["config"]
    assert config["bench"]["scene"]["suite"] == "delicate" and sorted(config["seeds"]) == [0, 1, 2, 3, 4]
    assert len(result.counts.units) == 25


def test_the_workflows_default_baseline_was_made_with_todays_command_grids():
    # Another CPU's kernels then do not move the baseline's outcomes (docs/seeds.md); a change of the grids
    # without a regenerated baseline would pair the runner's draws with another physics' draws.
    summary = json.loads((_default_baseline() / "summary.json").read_text(encoding="utf-8"))
    assert summary["versions"].get("command_grids") == command_grids(), (
        "regenerate the CI baseline: grasp-bench evaluate --policy antipodal --suite delicate --seeds 0-4 "
        "--out results/ci_baseline/antipodal --overwrite")
