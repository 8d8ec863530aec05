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
    """On a pile CI regenerates, every shipped model's top grasps span many approach views, with widths and
    scores that vary (the per-view COLLAPSE_THRESHOLDS, set from the label-replay policy; the Spearman needs
    VAL's twelve piles and is checked on the committed VAL score below)."""
    from grasp_bench.policies.neural.checkpoint import load_model
    from grasp_bench.simgraspnet.score import PER_VIEW_THRESHOLDS, collapse_failures, score_checkpoint

    model = load_model(path)
    score = score_checkpoint(model, heldout_views, num_points=15000 if model.family == "gsnet" else 20000)
    assert collapse_failures(score, PER_VIEW_THRESHOLDS) == [], f"{path.name}: {score}"


@pytest.mark.parametrize("path", FILES, ids=lambda p: p.parent.name)
def test_shipped_checkpoint_clears_every_threshold_on_val(path):
    """Beside each shipped file lies its VAL score (`grasp-bench checkpoint score` on that very file, on VAL as
    today's code makes it), and its figures clear every COLLAPSE_THRESHOLD, the Spearman included."""
    import json

    from grasp_bench.simgraspnet.shipping import SCORE_FILE, VAL_SCORE_COMMAND, val_score_failures

    score_path = path.parent / SCORE_FILE
    assert score_path.is_file(), f"{path.parent.name}: no {SCORE_FILE}; write it with {VAL_SCORE_COMMAND}"
    assert val_score_failures(json.loads(score_path.read_text()), path) == []


@pytest.mark.slow
@pytest.mark.parametrize("path", FILES, ids=lambda p: p.parent.name)
def test_committed_val_score_reproduces(path, tmp_path_factory):
    """The committed VAL score is what the file gives today: VAL is remade (or read from $GRASP_BENCH_VAL, a
    folder `shipping.VAL_COMMAND` made) and the checkpoint rescored. On the CPU kernels the score was made
    on, every figure must be equal; on others (or where the file predates ``cpu_kernels``) the data and the
    network's last bits differ (docs/seeds.md), and the rescore must still let the file ship."""
    import json
    import os
    import subprocess
    import sys

    from grasp_bench.simgraspnet.shipping import SCORE_FILE, VAL_COMMAND, dataset_identity

    committed = json.loads((path.parent / SCORE_FILE).read_text())
    val = os.environ.get("GRASP_BENCH_VAL")
    if not val:
        val = str(tmp_path_factory.getbasetemp() / "val48")
        if not (Path(val) / "dataset.json").is_file():
            args = VAL_COMMAND.replace("VAL", val).split()[1:]
            subprocess.run([sys.executable, "-m", "grasp_bench.cli", *args, "--quiet"], check=True)
    assert dataset_identity(val) == committed["data_identity"]
    cmd = [sys.executable, "-m", "grasp_bench.cli", "checkpoint", "score", str(path), "--data", val, "--views",
           str(committed["views"]), "--num-points", str(committed["num_points"]), "--graspness",
           committed["graspness"], "--ranking", committed["ranking"]] + (["--lattice-masks"] if committed["lattice_masks"] else [])
    fresh = json.loads(subprocess.run(cmd, check=True, capture_output=True, text=True).stdout)
    for key in ("checkpoint", "data"):  # paths, which differ between machines
        del fresh[key], committed[key]
    if committed.get("cpu_kernels") == fresh["cpu_kernels"]:
        assert fresh == committed
    else:
        from grasp_bench.simgraspnet.shipping import val_score_failures

        assert val_score_failures(fresh, path) == [], (committed.get("cpu_kernels"), fresh["cpu_kernels"])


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


def test_val_gate_names_what_a_score_file_lacks(tmp_path):
    """The VAL gate refuses a score of another file, of other data, of too few views, or with a figure under
    its threshold, each with a line that says so; the score of this file on VAL that clears all passes."""
    from grasp_bench.protocol.provenance import file_sha256
    from grasp_bench.simgraspnet.shipping import VAL_RECIPE, config_sha256, val_config, val_score_failures

    ckpt = tmp_path / "model.safetensors"
    ckpt.write_bytes(b"weights")
    good = {"checkpoint_sha256": file_sha256(ckpt), "views": 192,
            "data_identity": {**VAL_RECIPE, "config_sha256": config_sha256(val_config().to_dict())},
            "top50_views_nms": 6.6, "widths_distinct": 35.0, "score_std": 0.07, "score_spearman": 0.3,
            "seed_views_distinct": 8.6}
    assert val_score_failures(good, ckpt) == []
    cases = {"checkpoint_sha256": "0" * 64, "views": 12, "score_spearman": -0.5,
             "data_identity": {**good["data_identity"], "first_seed": 5000}}
    for key, value in cases.items():
        failures = val_score_failures({**good, key: value}, ckpt)
        assert len(failures) == 1, (key, failures)
    assert "score_spearman" in val_score_failures({**good, "score_spearman": -0.5}, ckpt)[0]
    missing = {k: v for k, v in good.items() if k != "score_std"}  # a figure the file lacks is a miss
    assert val_score_failures(missing, ckpt) == ["score_std = nan (needs >= 0.01)"]


def test_val_command_builds_the_val_config():
    """The documented VAL command and the config the gate expects are the same data."""
    from grasp_bench.cli import build_parser
    from grasp_bench.cli.simgraspnet import dataset_config
    from grasp_bench.simgraspnet.shipping import VAL_COMMAND, config_sha256, val_config

    args = build_parser().parse_args(VAL_COMMAND.split()[1:])
    assert config_sha256(dataset_config(args).to_dict()) == config_sha256(val_config().to_dict())


def test_spearman_interval_resamples_whole_views():
    """Views that each rank perfectly give [1, 1]; views of unrelated scores give an interval around 0;
    the same views give the same interval; four views give none."""
    import numpy as np

    from grasp_bench.simgraspnet.score import _spearman_interval

    rng = np.random.default_rng(3)
    ranked = [np.arange(20.0) + i for i in range(6)]
    assert _spearman_interval(ranked, [r * 2 for r in ranked]) == pytest.approx((1.0, 1.0))
    noise = [rng.random(40) for _ in range(12)]
    other = [rng.random(40) for _ in range(12)]
    low, high = _spearman_interval(noise, other)
    assert low < 0 < high
    assert _spearman_interval(noise, other) == (low, high)
    assert np.isnan(_spearman_interval(noise[:4], other[:4])[0])  # too few views for a 2.5 % tail
