"""SimGraspNet timings: label generation per object, scene generation per view, training steps per second (CPU).

    python benchmarks/bench_simgraspnet.py [--label-points 512] [--objects 2] [--views 8] [--pile 2] [--train-steps 6]

Writes results/bench_simgraspnet.json.
"""

from __future__ import annotations

import argparse
import json
import platform
import statistics
import tempfile
import time
from pathlib import Path

import torch


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--label-points", type=int, default=512)
    ap.add_argument("--objects", type=int, default=2, help="objects labelled (first of the delicate set, sorted)")
    ap.add_argument("--views", type=int, default=8)
    ap.add_argument("--pile", type=int, default=2, help="objects in the timed pile (labels computed first)")
    ap.add_argument("--train-steps", type=int, default=6)
    ap.add_argument("--train-points", type=int, default=15000, help="GSNet eval default; the shipped runs used 15k/20k")
    ap.add_argument("--train-seeds", type=int, default=256)
    ap.add_argument("--out", default="results/bench_simgraspnet.json")
    args = ap.parse_args()

    from grasp_bench.scene.object_set import load_object_set
    from grasp_bench.simgraspnet.labels import LabelConfig, load_or_compute_labels
    from grasp_bench.simgraspnet.scenes import SceneDataConfig, make_dataset
    from grasp_bench.simgraspnet.train import TrainConfig, train

    tmp = Path(tempfile.mkdtemp(prefix="bench_simgraspnet_"))
    objects = load_object_set("delicate")
    label_cfg = LabelConfig(num_points=args.label_points)
    per_object = {}
    for name in sorted(objects.names())[: args.objects]:
        t = time.perf_counter()
        load_or_compute_labels(objects.get(name).visual_mesh, tmp / "labels_bench", label_cfg, name=name)
        per_object[name] = time.perf_counter() - t

    # Scene timing with a warm label cache (label cost measured above): a pile of --pile objects, the
    # stages split (settle, cached label load, scene collision masks + per-scene labels, each view).
    cfg = SceneDataConfig(num_scenes=1, num_views=args.views, objects_per_scene=args.pile, labels=label_cfg)
    data = tmp / "data"
    make_dataset(data, cfg)  # computes (and caches) the pile's labels
    from grasp_bench.simgraspnet.scenes import make_scene

    stages: dict = {}
    t = time.perf_counter()
    make_scene(data, 0, cfg, data / "labels", timings=stages)
    views = stages.pop("views_s")
    results = {"label_points": args.label_points, "label_seconds_per_object": per_object, "pile_objects": args.pile,
               "views": args.views, "scene_seconds_cached_labels": time.perf_counter() - t,
               "scene_stage_seconds": stages, "view_seconds_median": statistics.median(views),
               "view_seconds_max": max(views)}
    for family in ("gsnet", "economicgrasp", "finegrasp"):
        tc = TrainConfig(model=family, epochs=100, batch_size=1, num_points=args.train_points,
                         num_seeds=args.train_seeds, lr=1e-4)
        train(data, tmp / f"{family}.tar", tc, max_steps=1)  # warm-up (allocations, first spconv plans)
        s = train(data, tmp / f"{family}.tar", tc, max_steps=args.train_steps)
        results[f"train_iterations_per_s_{family}"] = s["iterations_per_s"]
    results.update(train_points=args.train_points, train_seeds=args.train_seeds,
                   machine={"cpu_threads": torch.get_num_threads(), "platform": platform.platform()})
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(json.dumps(results, indent=2))
    print(json.dumps(results, indent=2))


if __name__ == "__main__":
    main()
