"""What a checkpoint must show before it ships in ``checkpoints/``: its heads judged on VAL.

VAL is 48 random piles of the delicate set that no training run uses (pile seeds 6000-6047, 4 views each,
half of them around the benchmark tripod; TRAIN1 uses seeds 1000-1399 and the benchmark suites their own
layouts), scored on all 192 views. Until session 18 it was the first 12 of those piles (byte for byte the
same) scored on 12 views, too few for the rank correlation: its 95 % interval was 0.4 to 1.2 wide
(docs/neural_collapse.md, "The Spearman gate on 48 views, and the rule for a larger VAL").

A shipped checkpoint carries ``score_val6000.json`` (named for VAL's first seed), the output of
:data:`VAL_SCORE_COMMAND` on that very file, and it must clear every
:data:`~grasp_bench.simgraspnet.score.COLLAPSE_THRESHOLDS` there. The thresholds were set from label
replay at full label density (512 points per object), as VAL is made; the small pile that CI regenerates
(64 points per object, two views) judges only the per-view ones (``score.PER_VIEW_THRESHOLDS``): a rank
correlation over two views flips sign from one view set to the next (docs/neural_collapse.md, "The
Spearman gate, judged on VAL").
"""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

from grasp_bench.errors import ConfigError
from grasp_bench.simgraspnet.scenes import SceneDataConfig
from grasp_bench.protocol.provenance import file_sha256
from grasp_bench.simgraspnet.score import score_file_failures

VAL_RECIPE = {"num_scenes": 48, "num_views": 4, "first_seed": 6000, "tripod_views": 0.5}
VAL_COMMAND = "grasp-bench dataset make --out VAL --scenes 48 --views 4 --tripod-views 0.5 --seed 6000 --jobs 2"
VAL_SCORED_VIEWS = VAL_RECIPE["num_scenes"] * VAL_RECIPE["num_views"]  # every view of VAL: 192
VAL_SCORE_COMMAND = ("grasp-bench checkpoint score CKPT --data VAL --lattice-masks --num-points 15000 "
                     "--graspness instance")
SCORE_FILE = "score_val6000.json"


def config_sha256(config: dict) -> str:
    """sha256 of a dataset config (``SceneDataConfig.to_dict()`` or a ``dataset.json``'s ``config``), keys sorted."""
    return hashlib.sha256(json.dumps(config, sort_keys=True).encode()).hexdigest()


def val_config() -> SceneDataConfig:
    """The config :data:`VAL_COMMAND` builds with today's code (every other field at its default)."""
    return SceneDataConfig(**VAL_RECIPE)


def dataset_identity(root: Path | str) -> dict:
    """What a score file records of the data it was scored on: the seeds, sizes and the config's sha256."""
    path = Path(root) / "dataset.json"
    if not path.is_file():
        raise ConfigError(f"{root} is not a SimGraspNet dataset (no dataset.json); make one with "
                                "`grasp-bench dataset make`")
    config = json.loads(path.read_text())["config"]
    return {**{k: config[k] for k in VAL_RECIPE}, "config_sha256": config_sha256(config)}


def val_score_failures(score: dict, checkpoint: Path | str) -> list[str]:
    """Why the VAL score file ``score`` (parsed JSON) does not let ``checkpoint`` ship; empty: it may.

    The file must be of this checkpoint (its sha256), of VAL as today's code makes it (the config's sha256),
    of at least :data:`VAL_SCORED_VIEWS` views, and its figures must clear every collapse threshold (read
    from the figures, not from the file's own verdict)."""
    out = []
    digest = file_sha256(Path(checkpoint))
    if score.get("checkpoint_sha256") != digest:
        out.append(f"scored another file (sha256 {score.get('checkpoint_sha256')!r}, this one is {digest}); "
                   f"rescore: {VAL_SCORE_COMMAND}")
    want = {**VAL_RECIPE, "config_sha256": config_sha256(val_config().to_dict())}
    if score.get("data_identity") != want:
        out.append(f"not scored on VAL as today's code makes it ({score.get('data_identity')!r} != {want!r}); "
                   f"remake it ({VAL_COMMAND}) and rescore")
    if not score.get("views", 0) >= VAL_SCORED_VIEWS:
        out.append(f"scored {score.get('views')} views; VAL needs {VAL_SCORED_VIEWS} (--views {VAL_SCORED_VIEWS})")
    out += score_file_failures(score)
    return out
