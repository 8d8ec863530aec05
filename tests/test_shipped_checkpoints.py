"""The weights in checkpoints/ load through the same code as official weights, match their model cards, and
have grasp heads that did not collapse."""

from __future__ import annotations

import hashlib
import re
from pathlib import Path

import pytest

pytest.importorskip("spconv")

from grasp_bench.policies.neural.checkpoint import checkpoint_info  # noqa: E402

CHECKPOINTS = Path(__file__).resolve().parents[1] / "checkpoints"
FILES = sorted(CHECKPOINTS.glob("*/*.safetensors"))


def test_every_shipped_checkpoint_is_a_known_family():
    """Folders are named after the family their weights load as (checked per file below)."""
    assert {p.parent.name.split("-")[0] for p in FILES} <= {"gsnet", "economicgrasp", "finegrasp"}


@pytest.mark.parametrize("path", FILES, ids=lambda p: p.parent.name)
def test_shipped_checkpoint_loads_and_matches_its_card(path):
    report = checkpoint_info(path)
    assert report.loads, report
    assert report.family == path.parent.name.split("-")[0]
    card = (path.parent / "MODEL_CARD.md").read_text()
    digest = hashlib.sha256(path.read_bytes()).hexdigest()
    assert digest in card, f"{path.name}: sha256 {digest} is not the one in its MODEL_CARD.md"
    size = f"{path.stat().st_size:,}"
    assert re.search(re.escape(size) + r" B", card), f"{path.name}: size {size} B not in MODEL_CARD.md"


@pytest.fixture(scope="module")
def heldout_views(tmp_path_factory):
    """Two views of a random pile no benchmark scene or training run uses: seed 5000 (the benchmark's
    suites use their own layouts; the shipped models' data, TRAIN1, uses pile seeds 1000-1399)."""
    from grasp_bench.simgraspnet.labels import LabelConfig
    from grasp_bench.simgraspnet.scenes import SceneDataConfig, make_dataset

    root = tmp_path_factory.mktemp("heldout")
    cfg = SceneDataConfig(num_scenes=1, num_views=2, first_seed=5000, objects_per_scene=4, tripod_views=1.0,
                          labels=LabelConfig(num_points=64))
    return make_dataset(root, cfg)


@pytest.mark.parametrize("path", FILES, ids=lambda p: p.parent.name)
def test_shipped_grasp_heads_have_not_collapsed(path, heldout_views):
    """Every shipped model's top grasps span many approach views, with widths and scores that vary
    (simgraspnet.score.COLLAPSE_THRESHOLDS, set from the label-replay policy)."""
    from grasp_bench.policies.neural.checkpoint import load_model
    from grasp_bench.simgraspnet.score import collapse_failures, score_checkpoint

    model = load_model(path)
    score = score_checkpoint(model, heldout_views, num_points=15000 if model.family == "gsnet" else 20000)
    assert collapse_failures(score) == [], f"{path.name}: {score}"


def test_collapse_check_catches_a_constant_grasp_head():
    """The check itself: a head that repeats one grasp fails every threshold."""
    from grasp_bench.simgraspnet.score import CheckpointScore, collapse_failures

    nan = float("nan")
    collapsed = CheckpointScore(views=2, points=10, object_fraction=nan, objectness_accuracy=nan,
                                objectness_precision=nan, objectness_recall=nan, graspness_mae=nan,
                                graspness_pearson=nan, seed_recall=nan, seed_precision=nan, object_coverage=nan,
                                objects=0, top50_views=1.0, top50_views_nms=1.0, widths_distinct=4.0, score_std=1e-4,
                                score_spearman=nan, seed_views_distinct=1.0)
    assert len(collapse_failures(collapsed)) == 5
