"""Weights kept with their results (results/RUN/FAMILY.fp16.safetensors) load as their family, and every
closed-loop run beside them was produced from that very file, so a later physics change can rerun it."""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

import pytest

pytest.importorskip("spconv")

from grasp_bench.policies.neural.checkpoint import checkpoint_info  # noqa: E402

RESULTS = Path(__file__).resolve().parents[1] / "results"
KEPT = sorted(RESULTS.rglob("*.safetensors"))


def test_results_keep_at_least_the_ablation_weights():
    assert any(p.parent.name == "train1_400_scene_graspness" for p in KEPT)


@pytest.mark.parametrize("path", KEPT, ids=lambda p: str(p.parent.relative_to(RESULTS)))
def test_kept_weights_load_and_produced_the_rows_beside_them(path):
    report = checkpoint_info(path)
    assert report.loads, report
    assert report.family == path.name.split(".")[0]
    digest = hashlib.sha256(path.read_bytes()).hexdigest()
    runs = sorted(path.parent.glob("eval_*/run.json"))
    assert runs, f"{path.parent}: kept weights without a closed-loop run beside them"
    for run in runs:
        assert json.loads(run.read_text())["checkpoint_sha256"] == digest, f"{run} was not run from {path.name}"
