"""How stable are a seed's training targets when a view's points are drawn again?

    python benchmarks/target_resampling_stability.py DATA N_VIEWS [--out FILE.json]

Training draws 15,000 of a view's points afresh at every pass, so a seed lands a millimetre or two from
where it sat the pass before. For up to 256 object points of one draw (with a labelled view), this takes
the nearest point of the same object in a second draw of the same view, gives both the first point's best
label view, and compares the ECO / FineGrasp targets the recipe trains on (``--lattice-masks``): whether
the view holds a grasp, the angle class and the score class (``floor(score * 10 / 2)``). Agreement well
below 1 is label noise no network can fit, a floor under the angle and score losses. It also counts, for
the first draw, the angle bins tied at the best score (ECO's argmax takes the first of them, an arbitrary
target when there are several) and the bins that hold any grasp.
"""
from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
from scipy.spatial import cKDTree

from _json_report import emit
from grasp_bench.simgraspnet.train import NUM_ANGLES, SimGraspNetDataset, _seed_labels, lattice_collision


def _nearest_other(points_a: np.ndarray, seg_a: np.ndarray, sample_b: dict) -> tuple[np.ndarray, np.ndarray]:
    """Nearest point of ``sample_b`` on the same object (segment id) as each point of ``points_a``, skipping
    an identical point; and its distance (m)."""
    out, dist = np.zeros_like(points_a), np.zeros(len(points_a))
    for s in np.unique(seg_a):
        pb = sample_b["points"][sample_b["segmentation"] == s].astype(np.float64)
        sel = seg_a == s
        dd, nn = cKDTree(pb).query(points_a[sel], k=2)
        col = np.where(dd[:, 0] < 1e-9, 1, 0)
        rows = np.arange(len(nn))
        out[sel], dist[sel] = pb[nn[rows, col]], dd[rows, col]
    return out, dist


def stability(data: Path, n_views: int) -> dict:
    """Target agreement between two point draws of ``n_views`` views of ``data`` (evenly spread)."""
    ds = SimGraspNetDataset(data)
    count = {"pairs": 0, "grasp_a": 0, "grasp_same": 0, "angle_pairs": 0, "angle_same": 0, "angle_within_1": 0,
             "score_same": 0}
    dists, tied, any_grasp = [], [], []
    views = np.linspace(0, len(ds) - 1, n_views).round().astype(int)
    for index in views:
        a = ds.sample(int(index), 15000, "instance", np.random.default_rng(1000 + int(index)))
        b = ds.sample(int(index), 15000, "instance", np.random.default_rng(2000 + int(index)))
        obj = np.flatnonzero(a["objectness"] > 0)
        pick = np.random.default_rng(int(index)).choice(obj, min(256, len(obj)), replace=False)
        pts = a["points"][pick].astype(np.float64)
        first = _seed_labels(a, pts, np.zeros(len(pts), int))
        keep = first["valid"] & (first["view"].max(axis=1) > 0)
        pts, view, seg = pts[keep], first["view"][keep].argmax(axis=1), a["segmentation"][pick][keep]
        other, dist = _nearest_other(pts, seg, b)
        la = lattice_collision(a, pts, view, _seed_labels(a, pts, view))
        lb = lattice_collision(b, other, view, _seed_labels(b, other, view))
        ok = la["valid"] & lb["valid"]
        ga, gb = la["eco_angle"] < NUM_ANGLES, lb["eco_angle"] < NUM_ANGLES
        both = ok & ga & gb
        step = np.abs(la["eco_angle"] - lb["eco_angle"]) % NUM_ANGLES
        step = np.minimum(step, NUM_ANGLES - step)
        cls = lambda s: np.clip(np.floor(s * 10 / 2), 0, 5)
        count["pairs"] += int(ok.sum())
        count["grasp_a"] += int((ok & ga).sum())
        count["grasp_same"] += int((ok & (ga == gb)).sum())
        count["angle_pairs"] += int(both.sum())
        count["angle_same"] += int((both & (step == 0)).sum())
        count["angle_within_1"] += int((both & (step <= 1)).sum())
        count["score_same"] += int((ok & (cls(la["eco_score"]) == cls(lb["eco_score"]))).sum())
        dists += list(1000 * dist[ok])
        best = np.where((la["mu"] > 0) & (la["width"] <= 0.1) & ~la["collision"], 1.1 - la["mu"], 0.0).max(axis=2)
        top = best.max(axis=1)
        held = ok & (top > 0)
        tied += list((np.abs(best[held] - top[held, None]) < 1e-6).sum(axis=1))
        any_grasp += list((best[held] > 0).sum(axis=1))
    share = lambda k, d: count[k] / count[d] if count[d] else float("nan")
    return {"data": str(data), "views": [int(v) for v in views], **count,
            "median_distance_mm": float(np.median(dists)) if dists else float("nan"),
            "grasp_agreement": share("grasp_same", "pairs"), "angle_agreement": share("angle_same", "angle_pairs"),
            "angle_within_one_bin": share("angle_within_1", "angle_pairs"), "score_class_agreement": share("score_same", "pairs"),
            "angle_bins_tied_at_best_mean": float(np.mean(tied)) if tied else float("nan"),
            "share_with_one_best_angle_bin": float(np.mean(np.asarray(tied) == 1)) if tied else float("nan"),
            "angle_bins_with_a_grasp_mean": float(np.mean(any_grasp)) if any_grasp else float("nan")}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("data", type=Path, help="a `grasp-bench dataset make` folder")
    ap.add_argument("views", type=int, help="views to use, evenly spread")
    ap.add_argument("--out", type=Path, help="write the JSON here as well as to stdout")
    args = ap.parse_args()
    if not (args.data / "dataset.json").is_file():
        raise SystemExit(f"no dataset at {args.data} (no dataset.json): pass a `grasp-bench dataset make` folder")
    if args.views < 1:
        raise SystemExit(f"views must be >= 1, got {args.views}")
    emit(stability(args.data, args.views), args.out)


if __name__ == "__main__":
    main()
