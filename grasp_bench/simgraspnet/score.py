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

The grasp heads (view, angle/depth/score, width) are scored on the network's own seeds and decoded grasps,
against the labels of each seed (nearest label point within 5 mm, in the camera frame as training sees
them: ``train._seed_labels``). These are the collapse diagnostics (research/neural_collapse.md): a head
that outputs one constant grasp passes the seed scores above and fails these.

* ``top50_views``: distinct approach views (of the 300 templates) among the 50 best-scored grasps of a
  view, averaged over views;
* ``top50_views_labelled`` / ``top50_views_label_best``: over the seeds of the 50 best that have labelled
  views, the distinct predicted views and the distinct label-best views (argmax of the label view graspness)
  of the same seeds: what a perfect view head would span where this ranking put its best grasps, so a
  ranking that piles onto one object (few views even for perfect views) is told apart from a view head that
  has lost the view (one view whatever the seeds);
* ``top50_views_nms``: the same after GraspNet-1Billion's non-maximum suppression (3 cm, 30 deg;
  ``GraspSet.nms``), as its AP protocol ranks: near-duplicate grasps of one spot count once, so a head
  whose best scores pile onto one spot of one object is told apart from one that ranks few views anywhere;
* ``widths_distinct`` / ``score_std``: distinct widths (1 mm bins) and the spread of the scores over all
  decoded grasps of a view, averaged over views; ``score_spearman``: rank correlation, over all labelled
  seeds, between the predicted score and the label score of the decoded grasp (``1.1 - mu`` where the
  label cell is a collision-free grasp, else 0), with ``score_spearman_low`` / ``_high`` its 95 % interval
  over the scored views (views resampled whole: the view, not the seed, is the sampling unit);
* ``view_top1_good``: share of labelled seeds whose predicted (argmax) view has label view graspness >= 0.5
  (1 = the point's best view), with ``view_top1_chance`` the same share for a view drawn uniformly;
  ``view_top5_recall``: share whose label-best view is among the 5 highest predicted views;
* ``grasp_valid``: share of labelled seeds whose decoded (view, angle, depth) cell is a label grasp;
  ``width_mae_m``: mean absolute width error on those.

What the closed loop executes is the top of the ranking, not the average seed, so the 50 best-scored
decoded grasps of a view are also looked up in the labels (seeds within 5 mm of a label point):

* ``top50_good``: share of them whose decoded cell is a label grasp (collision-free, within the masks);
* ``top50_collision``: share whose decoded cell the labels mark as colliding (scene or execution masks);
* ``seed_views_distinct``: distinct predicted views over all seeds of a view (a view head that has
  collapsed to a constant gives 1 whatever the objects);
* ``label_view_seeds``: share of seeds that have any labelled view at all, the density of the view head's
  supervision (a property of the data, not of the model).

Where the rest of the 50 come from, each a share of all 50 (with ``top50_good_all`` and
``top50_collision_all`` they sum to 1): ``top50_unlabelled``, seeds without any labelled view (no label
point within 5 mm, or a label point none of whose views holds a collision-free grasp): the graspness head
put a seed there and the score head rated it anyway; ``top50_wrong_view``, seeds with labelled views whose
decoded view is not one of them; ``top50_empty_cell``, the right view but an (angle, depth) cell with no
label grasp. ``top50_table`` (a share of all 50, overlapping the classes above) and ``seeds_table`` (a share
of all seeds): seeds on a table point (segmentation 0), where no grasp exists.

``object_fraction`` (the share of object points) is the accuracy of calling every point table. Run on views
the model has not trained on (``dataset make`` with other seeds) to measure generalisation.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
import torch
from scipy.spatial import cKDTree

from grasp_bench.errors import ConfigError
from grasp_bench.policies.neural.backbone import torch_threads, voxelize
from grasp_bench.policies.neural.models import GRASPNESS_THRESHOLD

# A checkpoint whose grasp heads fall below these on held-out views has collapsed (research/
# neural_collapse.md: the old heads gave 1-2 views, ~1e-4 score spread, 1-4 widths). The view floor is set
# from the label-replay policy on the delicate suite's seed-0 frames (benchmarks/label_diagnostics.py,
# results/label_diagnostics.json), counted after GraspNet's NMS for both: label replay lists many views at
# each of a few points while a network decodes one view per seed, so before NMS the two counts measure
# different things (label replay 11-19, a perfect view head at the networks' own seeds 6-7.5; docs/
# neural_collapse.md, "Why top50_views fails"). After NMS label replay's 50 best span 6-8 views; a head
# with fewer than half of the least of those (3) has lost the view. Until the thirteenth session the floor
# was 6 on the count before NMS. Widths and scores of a working head vary with the object: over all its
# grasps, the first overfit GSNet (results/overfit_gsnet/) gave 22.6 distinct 1 mm widths per view.
# A view head must also pick more than a handful of views over a view's seeds: every GSNet overfit run whose
# heads failed in the closed loop gave 1-3 (seed_views_distinct), so half the least of label replay's 11-19
# (before NMS: every seed decodes its own view) is its floor.
COLLAPSE_THRESHOLDS = {"top50_views_nms": 3.0, "widths_distinct": 10.0, "score_std": 0.01, "score_spearman": 0.0,
                       "seed_views_distinct": 6.0}

# The thresholds a small sample can judge. Views, widths and spread are per-view figures (averaged over
# views), so one view of a pile already tells a constant head from a working one. The Spearman is one
# statistic over every labelled seed of the scored views, and seeds of one view share its objects: its
# sampling unit is the view, not the seed. Over two views of one pile it changed sign for the same
# checkpoint (docs/neural_collapse.md, "The Spearman gate, judged on VAL"), so it is judged on VAL only
# (shipping.py).
PER_VIEW_THRESHOLDS = tuple(name for name in COLLAPSE_THRESHOLDS if name != "score_spearman")


def collapse_failures(score, names=tuple(COLLAPSE_THRESHOLDS)) -> list[str]:
    """The COLLAPSE_THRESHOLDS (of ``names``) a CheckpointScore misses, as readable lines (empty: the heads work)."""
    out = []
    for name, floor in ((n, COLLAPSE_THRESHOLDS[n]) for n in names):
        value = getattr(score, name)
        if not (value > floor if name == "score_spearman" else value >= floor):
            out.append(f"{name} = {value:.4g} (needs {'>' if name == 'score_spearman' else '>='} {floor:g})")
    return out


def score_file_failures(row: dict, names=tuple(COLLAPSE_THRESHOLDS)) -> list[str]:
    """``collapse_failures`` of a ``checkpoint score`` JSON (parsed), read from its figures, not from its own
    verdict; a figure the file lacks (written before it existed) is a miss, never a pass."""
    from types import SimpleNamespace

    return collapse_failures(SimpleNamespace(**{n: row.get(n, float("nan")) for n in names}), names)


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
    top50_views: float = float("nan")
    top50_views_nms: float = float("nan")
    top50_views_labelled: float = float("nan")
    top50_views_label_best: float = float("nan")
    widths_distinct: float = float("nan")
    score_std: float = float("nan")
    score_spearman: float = float("nan")
    score_spearman_low: float = float("nan")
    score_spearman_high: float = float("nan")
    view_top1_good: float = float("nan")
    view_top1_chance: float = float("nan")
    view_top5_recall: float = float("nan")
    grasp_valid: float = float("nan")
    width_mae_m: float = float("nan")
    labelled_seeds: int = 0
    top50_good: float = float("nan")
    top50_collision: float = float("nan")
    seed_views_distinct: float = float("nan")
    label_view_seeds: float = float("nan")
    top50_good_all: float = float("nan")
    top50_collision_all: float = float("nan")
    top50_unlabelled: float = float("nan")
    top50_wrong_view: float = float("nan")
    top50_empty_cell: float = float("nan")
    top50_table: float = float("nan")
    seeds_table: float = float("nan")

    def to_dict(self) -> dict:
        return asdict(self)


def _ratio(a: float, b: float) -> float:
    return float(a / b) if b else float("nan")


def score_checkpoint(model, data: Path | str, num_points: int, graspness: str = "scene",
                     max_views: int | None = None, seed: int = 0, lattice_masks: bool = False,
                     ranking: str = "score") -> CheckpointScore:
    """Score ``model`` (a built network, e.g. from ``load_model``) on the views of the dataset ``data``.

    ``num_points`` points are sampled per view (seeded) as at inference; ``max_views`` takes that many
    views evenly spread over the dataset (None: all); ``graspness`` picks the label (scene or instance);
    ``lattice_masks`` judges the grasp heads with the masks of the grasps as decoded
    (:func:`~grasp_bench.simgraspnet.train.lattice_collision`), as ``train --lattice-masks`` trains them;
    ``ranking`` is the neural policies' option of that name: with ``graspness`` each decoded grasp is scored
    by the graspness head at its seed, so every figure of the ranking (the top 50, the score spread and
    Spearman) is of the order that policy setting executes."""
    from grasp_bench.policies.neural.policy import RANKINGS
    from grasp_bench.simgraspnet.train import SimGraspNetDataset

    if ranking not in RANKINGS:
        raise ConfigError(f"ranking must be one of {', '.join(RANKINGS)}, got {ranking!r}")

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
    heads = _HeadTally(lattice_masks, ranking)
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
        heads.add(model, sample, voxels)
    p, lab = np.concatenate(pred_g), np.concatenate(label_g)
    pearson = float(np.corrcoef(p, lab)[0, 1]) if len(p) > 1 and p.std() > 0 and lab.std() > 0 else float("nan")
    return CheckpointScore(
        views=len(picks), points=total, object_fraction=_ratio(objects, total),
        objectness_accuracy=_ratio(correct, total), objectness_precision=_ratio(tp, tp + fp),
        objectness_recall=_ratio(tp, tp + fn), graspness_mae=float(np.abs(p - lab).mean()) if len(p) else float("nan"),
        graspness_pearson=pearson, seed_recall=_ratio(seed_both, seed_label), seed_precision=_ratio(seed_both, seed_pred),
        object_coverage=_ratio(covered, graspable_objects), objects=graspable_objects, **heads.result(),
    )


def _instance_label(dataset, index: int, sample: dict) -> np.ndarray:
    """The instance-level label of the points ``sample`` drew (its ``rows`` of the view file)."""
    _, path = dataset.items[index]
    with np.load(path) as v:
        return v["graspness_instance"][sample["rows"]].astype(np.float32)


class _HeadTally:
    """Accumulates the grasp-head diagnostics (module docstring) over views."""

    def __init__(self, lattice_masks: bool = False, ranking: str = "score") -> None:
        self.lattice_masks = lattice_masks
        self.ranking = ranking
        self.views, self.views_nms, self.widths, self.stds = [], [], [], []
        self.pred_score, self.label_score, self.width_err = [], [], []
        self.top1_good, self.top1_chance, self.top5 = [], [], []
        self.valid: list[bool] = []
        self.top_good, self.top_coll, self.seed_views, self.label_dense = [], [], [], []
        self.top_kind: list[np.ndarray] = []  # per view, the _TOP_KINDS index of each of the 50 best
        self.top_table, self.seed_table = [], []  # per view, table-point flags of the 50 best and of all seeds
        # per view, over the 50 best seeds that have labelled views: distinct label-best views, and distinct
        # predicted views of the same seeds
        self.views_best, self.views_same = [], []

    def add(self, model, sample: dict, voxels) -> None:
        from grasp_bench.policies.neural.models import NUM_DEPTH
        from grasp_bench.simgraspnet.labels import NUM_ANGLES
        from grasp_bench.simgraspnet.train import _seed_labels

        points = torch.from_numpy(sample["points"])
        with torch_threads(1), torch.inference_mode():
            pred = model(points, torch.ones(len(voxels.indices), 3), voxels)
        if pred is None:
            return
        view_scores = pred.view_scores
        rows = model.decode(pred)
        if self.ranking == "graspness":
            rows[:, 0] = pred.seed_graspness.double().numpy()
        views = model.template_views.double().numpy()
        view_idx = np.argmax(pred.view_xyz.double().numpy() @ views.T, axis=1)
        top = np.argsort(-rows[:, 0], kind="stable")[:50]
        self.views.append(len(np.unique(view_idx[top])))
        self.views_nms.append(len(np.unique(view_idx[_nms_order(rows)[:50]])))
        self.widths.append(len(np.unique(np.round(rows[:, 1] * 1000))))
        self.stds.append(float(rows[:, 0].std()))

        seed_xyz = pred.seed_xyz.double().numpy()
        on_table = sample["segmentation"][cKDTree(sample["points"]).query(seed_xyz, k=1)[1]] == 0
        self.top_table.append(on_table[top])
        self.seed_table.append(on_table)
        labels = _seed_labels(sample, seed_xyz, view_idx)
        if self.lattice_masks:
            from grasp_bench.simgraspnet.train import lattice_collision

            labels = lattice_collision(sample, seed_xyz, view_idx, labels)
        angle, depth = _decoded_cells(model, pred)
        self.seed_views.append(len(np.unique(view_idx)))
        self.label_dense.append(float((labels["valid"] & (labels["view"].max(axis=1) > 0)).mean()))
        a_all, d_all = np.minimum(angle, NUM_ANGLES - 1), np.minimum(depth, NUM_DEPTH - 1)
        seeds = np.arange(len(angle))
        cell_good = ((angle < NUM_ANGLES) & (depth < NUM_DEPTH) & (labels["mu"][seeds, a_all, d_all] > 0)
                     & ~labels["collision"][seeds, a_all, d_all] & (labels["width"][seeds, a_all, d_all] <= 0.1))
        top_lab = top[labels["valid"][top]]
        if len(top_lab):
            self.top_good.append(cell_good[top_lab])
            self.top_coll.append(labels["collision"][top_lab, a_all[top_lab], d_all[top_lab]])
        self.top_kind.append(_top_kinds(top, labels, view_idx, a_all, d_all, cell_good))
        top_viewed = top[labels["valid"][top] & (labels["view"][top].max(axis=1) > 0)]
        if len(top_viewed):
            self.views_best.append(len(np.unique(labels["view"][top_viewed].argmax(axis=1))))
            self.views_same.append(len(np.unique(view_idx[top_viewed])))
        lab = labels["valid"] & (labels["view"].max(axis=1) > 0)
        if not lab.any():
            return
        idx = np.flatnonzero(lab)
        ok_cell = (angle[idx] < NUM_ANGLES) & (depth[idx] < NUM_DEPTH)
        a, d = np.minimum(angle[idx], NUM_ANGLES - 1), np.minimum(depth[idx], NUM_DEPTH - 1)
        mu = labels["mu"][idx, a, d]
        good = ok_cell & (mu > 0) & ~labels["collision"][idx, a, d] & (labels["width"][idx, a, d] <= 0.1)
        self.pred_score.append(rows[idx, 0])
        self.label_score.append(np.where(good, 1.1 - mu, 0.0))
        self.valid.extend(good.tolist())
        self.width_err.append(np.abs(rows[idx, 1] - labels["width"][idx, a, d])[good])
        lv = labels["view"][idx]
        self.top1_good.append(lv[np.arange(len(idx)), view_idx[idx]] >= 0.5)
        self.top1_chance.append((lv >= 0.5).mean(axis=1))
        top5 = torch.topk(view_scores[torch.from_numpy(idx)], 5, dim=1).indices.numpy()
        self.top5.append((top5 == lv.argmax(axis=1)[:, None]).any(axis=1))

    def result(self) -> dict:
        def mean(chunks) -> float:
            return float(np.mean(np.concatenate(chunks))) if chunks and sum(len(c) for c in chunks) else float("nan")

        ps = np.concatenate(self.pred_score) if self.pred_score else np.zeros(0)
        ls = np.concatenate(self.label_score) if self.label_score else np.zeros(0)
        rho = _spearman(ps, ls)
        low, high = _spearman_interval(self.pred_score, self.label_score)
        return {
            "top50_views": float(np.mean(self.views)) if self.views else float("nan"),
            "top50_views_nms": float(np.mean(self.views_nms)) if self.views_nms else float("nan"),
            "top50_views_labelled": float(np.mean(self.views_same)) if self.views_same else float("nan"),
            "top50_views_label_best": float(np.mean(self.views_best)) if self.views_best else float("nan"),
            "widths_distinct": float(np.mean(self.widths)) if self.widths else float("nan"),
            "score_std": float(np.mean(self.stds)) if self.stds else float("nan"),
            "score_spearman": rho, "score_spearman_low": low, "score_spearman_high": high,
            "view_top1_good": mean(self.top1_good), "view_top1_chance": mean(self.top1_chance),
            "view_top5_recall": mean(self.top5),
            "grasp_valid": float(np.mean(self.valid)) if self.valid else float("nan"),
            "width_mae_m": mean(self.width_err), "labelled_seeds": len(self.valid),
            "top50_good": mean(self.top_good), "top50_collision": mean(self.top_coll),
            "seed_views_distinct": float(np.mean(self.seed_views)) if self.seed_views else float("nan"),
            "label_view_seeds": float(np.mean(self.label_dense)) if self.label_dense else float("nan"),
            "top50_table": mean(self.top_table), "seeds_table": mean(self.seed_table),
            **self._kind_shares(),
        }

    def _kind_shares(self) -> dict:
        kinds = np.concatenate(self.top_kind) if self.top_kind else np.zeros(0, int)
        return {f"top50_{name}": float(np.mean(kinds == k)) if len(kinds) else float("nan")
                for k, name in enumerate(_TOP_KINDS)}


def _spearman(pred: np.ndarray, label: np.ndarray) -> float:
    from scipy.stats import spearmanr

    ok = len(pred) > 2 and pred.std() > 0 and label.std() > 0
    return float(spearmanr(pred, label).statistic) if ok else float("nan")


def _spearman_interval(pred_views: list, label_views: list, draws: int = 1000) -> tuple[float, float]:
    """95 % percentile interval of the pooled Spearman, resampling whole views with replacement (seeds of one
    view share its objects, so the view is the sampling unit). Fixed seed: the same views give the same
    interval. NaN for fewer than 5 views: n views allow C(2n-1, n) distinct resamples (3 for two views, 35
    for four), too few for a 2.5 % tail; five allow 126."""
    if len(pred_views) < 5:
        return float("nan"), float("nan")
    rng = np.random.default_rng(0)
    stats = []
    for _ in range(draws):
        pick = rng.integers(0, len(pred_views), len(pred_views))
        stats.append(_spearman(np.concatenate([pred_views[i] for i in pick]),
                               np.concatenate([label_views[i] for i in pick])))
    stats = np.asarray(stats)
    stats = stats[np.isfinite(stats)]
    if not len(stats):
        return float("nan"), float("nan")
    return float(np.percentile(stats, 2.5)), float(np.percentile(stats, 97.5))


def _nms_order(rows: np.ndarray) -> np.ndarray:
    """Indices (into ``rows``, GraspNet 17-column grasps) of the grasps GraspNet's NMS keeps, best first."""
    from grasp_bench.grasp import OBJECT_ID, GraspSet

    tagged = rows.astype(np.float64, copy=True)
    tagged[:, OBJECT_ID] = np.arange(len(rows))  # the object-id column carries each row's index through the NMS
    return GraspSet(tagged).nms().object_ids.astype(int)


_TOP_KINDS = ("good_all", "collision_all", "unlabelled", "wrong_view", "empty_cell")


def _top_kinds(top: np.ndarray, labels: dict, view_idx: np.ndarray, a: np.ndarray, d: np.ndarray,
               cell_good: np.ndarray) -> np.ndarray:
    """The :data:`_TOP_KINDS` index of each seed in ``top``, by what its labels say of its decoded grasp."""
    labelled = labels["valid"][top] & (labels["view"][top].max(axis=1) > 0)
    right_view = labels["view"][top, view_idx[top]] > 0
    collided = labels["collision"][top, a[top], d[top]] & (labels["mu"][top, a[top], d[top]] > 0)
    return np.select([cell_good[top], collided, ~labelled, ~right_view], [0, 1, 2, 3], default=4)


def _decoded_cells(model, pred) -> tuple[np.ndarray, np.ndarray]:
    """Per seed, the (angle bin, depth bin) the family's decode picks (12 / 4 = the "none" class)."""
    from grasp_bench.policies.neural.models import NUM_DEPTH

    h = pred.head
    if model.family == "gsnet":
        cell = torch.argmax(h["score"].permute(2, 0, 1).reshape(h["score"].shape[2], -1), dim=1).numpy()
        return cell // NUM_DEPTH, cell % NUM_DEPTH
    return torch.argmax(h["angle"], dim=0).numpy(), torch.argmax(h["depth"], dim=0).numpy()
