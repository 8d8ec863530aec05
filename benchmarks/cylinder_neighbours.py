"""Does training with fewer seeds than inference starve the grasp heads of neighbours?

    python benchmarks/cylinder_neighbours.py DATA N_VIEWS [--seeds 256 1024] [--out FILE.json]

The grasp heads group each seed's neighbours inside cylinders built over the seeds themselves (the first 16
in furthest-point order, research/grasp_models.md §3 step 4), so the seed count sets how densely a grasp
head sees the surface. The recipe trains with 256 seeds and the policies infer with 1024. Per seed count:
the mean number of distinct neighbours (of 16, the seed itself included) in FineGrasp's four cylinders
(radius 0.07 m x 0.25, 0.5, 0.75, 1.0), each seed's cylinder along its best label view (view 0 where it has
none), and the share of a 1024-seed run's first-16 sets that come from the first 256 seeds (furthest-point
sampling keeps its prefix, so those seeds are the 256-seed run's).
"""
from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
import torch

from _json_report import emit
from grasp_bench.policies.neural.models import CYLINDER_HMAX, CYLINDER_HMIN, CYLINDER_NSAMPLE, GRASPNESS_THRESHOLD
from grasp_bench.policies.neural.ops import cylinder_query, furthest_point_sample, viewpoint_to_matrix
from grasp_bench.simgraspnet.train import _VIEWS, SimGraspNetDataset, _seed_labels

RADII_M = tuple(0.07 * g for g in (0.25, 0.5, 0.75, 1.0))  # FineGrasp CYLINDER_RADIUS x CYLINDER_GROUPS


def neighbours(data: Path, n_views: int, seed_counts: list[int]) -> dict:
    """Mean distinct cylinder neighbours per seed and radius, for each seed count, over ``n_views`` views."""
    ds = SimGraspNetDataset(data)
    views = np.linspace(0, len(ds) - 1, n_views).round().astype(int)
    counts = {m: [[] for _ in RADII_M] for m in seed_counts}
    from_prefix = {m: [[] for _ in RADII_M] for m in seed_counts}
    for index in views:
        s = ds.sample(int(index), 15000, "instance", np.random.default_rng(int(index)))
        pts = torch.from_numpy(s["points"]).float()
        cand = np.flatnonzero((s["objectness"] > 0) & (s["graspness"] > GRASPNESS_THRESHOLD))
        for m in seed_counts:
            seeds = pts[cand[furthest_point_sample(pts[cand], m).numpy()]]
            lab = _seed_labels(s, seeds.double().numpy(), np.zeros(m, int))
            view = np.where(lab["view"].max(axis=1) > 0, lab["view"].argmax(axis=1), 0)
            rot = viewpoint_to_matrix(-torch.from_numpy(_VIEWS[view]).float(), torch.zeros(m))
            for j, r in enumerate(RADII_M):
                idx, _ = cylinder_query(seeds, rot, seeds, r, CYLINDER_HMIN, CYLINDER_HMAX, CYLINDER_NSAMPLE)
                counts[m][j] += [len(set(row)) for row in idx.tolist()]
                from_prefix[m][j].append(float((idx < min(256, m)).float().mean()))
    return {"data": str(data), "views": [int(v) for v in views], "radii_m": list(RADII_M),
            "mean_distinct_neighbours": {str(m): [float(np.mean(c)) for c in counts[m]] for m in seed_counts},
            "share_from_first_256_seeds": {str(m): [float(np.mean(c)) for c in from_prefix[m]] for m in seed_counts}}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("data", type=Path, help="a `grasp-bench dataset make` folder")
    ap.add_argument("views", type=int, help="views to use, evenly spread")
    ap.add_argument("--seeds", type=int, nargs="+", default=[256, 1024], help="seed counts to compare")
    ap.add_argument("--out", type=Path, help="write the JSON here as well as to stdout")
    args = ap.parse_args()
    if not (args.data / "dataset.json").is_file():
        raise SystemExit(f"no dataset at {args.data} (no dataset.json): pass a `grasp-bench dataset make` folder")
    if args.views < 1 or min(args.seeds) < 1:
        raise SystemExit(f"views and seed counts must be >= 1, got {args.views} and {args.seeds}")
    torch.set_num_threads(1)
    emit(neighbours(args.data, args.views, args.seeds), args.out)


if __name__ == "__main__":
    main()
