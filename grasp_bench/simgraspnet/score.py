"""Offline scores of a checkpoint on SimGraspNet views: does the network find objects and graspable points?

Grasp success in the closed loop mixes perception with execution. These scores isolate the first stage of
GSNet, EconomicGrasp and FineGrasp, the per-point objectness and graspness head that picks the seeds:

* objectness accuracy, precision and recall against the simulator's segmentation (points of the view);
* on object points, the graspness error (mean absolute) and its Pearson correlation with the label;
* seed recall and precision: of the points whose label graspness is above the inference threshold (0.1),
  the share the model also puts above it as objects, and the reverse;
* object coverage: of the objects in a view that have a valid grasp on a visible point, the share with at
  least one predicted seed point (object and graspness above 0.1). Inference only grasps where it has
  seeds, so an object without any is never attempted. This is the stage where FineGrasp's instance-level
  graspness is meant to help small objects; it does not depend on which label the model trained on.

``object_fraction`` (the share of object points) is the accuracy of calling every point table. Run on views
the model has not trained on (``dataset make`` with other seeds) to measure generalisation.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
import torch

from grasp_bench.errors import ConfigError
from grasp_bench.policies.neural.backbone import torch_threads, voxelize
from grasp_bench.policies.neural.models import GRASPNESS_THRESHOLD


@dataclass(frozen=True)
class CheckpointScore:
    """Scores pooled over every point of the scored views (fractions in 0-1)."""

    views: int
    points: int
    object_fraction: float
    objectness_accuracy: float
    objectness_precision: float
    objectness_recall: float
    graspness_mae: float
    graspness_pearson: float
    seed_recall: float
    seed_precision: float
    object_coverage: float
    objects: int

    def to_dict(self) -> dict:
        return asdict(self)


def _ratio(a: float, b: float) -> float:
    return float(a / b) if b else float("nan")


def score_checkpoint(model, data: Path | str, num_points: int, graspness: str = "scene",
                     max_views: int | None = None, seed: int = 0) -> CheckpointScore:
    """Score ``model`` (a built network, e.g. from ``load_model``) on the views of the dataset ``data``.

    ``num_points`` points are sampled per view (seeded) as at inference; ``max_views`` takes that many
    views evenly spread over the dataset (None: all); ``graspness`` picks the label (scene or instance)."""
    from grasp_bench.simgraspnet.train import SimGraspNetDataset

    if graspness not in ("scene", "instance"):
        raise ConfigError(f"graspness must be scene or instance, got {graspness!r}")
    if getattr(model, "in_channels", 3) != 3:
        raise ConfigError("scoring runs the backbone on constant features; a normal-prior (6-channel) model is not supported")
    dataset = SimGraspNetDataset(data)
    n = len(dataset)
    picks = range(n) if max_views is None or max_views >= n else np.linspace(0, n - 1, max_views).round().astype(int)
    rng = np.random.default_rng(seed)
    tp = fp = fn = correct = total = objects = 0
    pred_g, label_g = [], []
    seed_both = seed_label = seed_pred = 0
    covered = graspable_objects = 0
    model.eval()
    for index in picks:
        sample = dataset.sample(int(index), num_points, graspness, rng)
        instance = sample["graspness"] if graspness == "instance" else _instance_label(dataset, int(index), sample)
        voxels = voxelize(sample["points"], 0.005)
        with torch_threads(1), torch.inference_mode():
            feats = model.backbone(torch.ones(len(voxels.indices), 3), voxels)[torch.from_numpy(voxels.inverse)]
            g = model.graspable(feats.T.unsqueeze(0))[0].numpy()
        obj_pred = g[1] > g[0]
        obj_true = sample["objectness"] > 0
        tp += int((obj_pred & obj_true).sum())
        fp += int((obj_pred & ~obj_true).sum())
        fn += int((~obj_pred & obj_true).sum())
        correct += int((obj_pred == obj_true).sum())
        total += len(obj_true)
        objects += int(obj_true.sum())
        pred_g.append(g[2][obj_true])
        label_g.append(sample["graspness"][obj_true])
        s_pred = obj_pred & (g[2] > GRASPNESS_THRESHOLD)
        s_label = obj_true & (sample["graspness"] > GRASPNESS_THRESHOLD)
        seed_both += int((s_pred & s_label).sum())
        seed_label += int(s_label.sum())
        seed_pred += int(s_pred.sum())
        # An object has a valid grasp on a visible point iff its instance-level label peaks at 1 (eq. 1-2).
        seg = sample["segmentation"]
        with_grasp = [o for o in np.unique(seg[seg > 0]) if instance[seg == o].max() > 0.5]
        graspable_objects += len(with_grasp)
        covered += sum(int(s_pred[seg == o].any()) for o in with_grasp)
    p, lab = np.concatenate(pred_g), np.concatenate(label_g)
    pearson = float(np.corrcoef(p, lab)[0, 1]) if len(p) > 1 and p.std() > 0 and lab.std() > 0 else float("nan")
    return CheckpointScore(
        views=len(picks), points=total, object_fraction=_ratio(objects, total),
        objectness_accuracy=_ratio(correct, total), objectness_precision=_ratio(tp, tp + fp),
        objectness_recall=_ratio(tp, tp + fn), graspness_mae=float(np.abs(p - lab).mean()) if len(p) else float("nan"),
        graspness_pearson=pearson, seed_recall=_ratio(seed_both, seed_label), seed_precision=_ratio(seed_both, seed_pred),
        object_coverage=_ratio(covered, graspable_objects), objects=graspable_objects,
    )


def _instance_label(dataset, index: int, sample: dict) -> np.ndarray:
    """The instance-level label of the points ``sample`` drew (its ``rows`` of the view file)."""
    _, path = dataset.items[index]
    with np.load(path) as v:
        return v["graspness_instance"][sample["rows"]].astype(np.float32)
