"""Time the neural policies (GSNet, EconomicGrasp, FineGrasp) per plan() call on CPU, and their memory.

The frame: ``ClutterClear-Delicate-v0`` scene 0 (seed 0), the benchmark's D435 view of six delicate
objects. The models carry random weights with the graspable head biased so that every point is a seed
candidate: the worst case for the heads (furthest point sampling over all points, 1024 seeds) and the
same work as with official weights, whose file is not needed to time the architecture. Each model runs
at 15k and 20k sampled points. Peak memory: tracemalloc (Python/NumPy allocations) per call, and the
process's peak resident set size (``resource.getrusage``), which includes torch's allocator.
Writes ``results/bench_policies.json``.

    python benchmarks/bench_policies.py [--repeats 5] [--out results/bench_policies.json]
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import resource
import statistics
import time
import tracemalloc
from pathlib import Path

RESULTS = Path(__file__).resolve().parents[1] / "results" / "bench_policies.json"
TARGET_S = 1.5  # DESIGN.md performance budget: one neural policy call, 20k points, CPU


def _observation():
    from grasp_bench.envs.clutter_clear import scene_observation

    return scene_observation(scene=0, seed=0)


def _model(family: str):
    import torch

    from grasp_bench.policies.neural.models import build_model

    torch.manual_seed(0)
    model = build_model(family)
    with torch.no_grad():
        model.graspable.conv_graspable.weight.mul_(1e-3)
        model.graspable.conv_graspable.bias.copy_(torch.tensor([0.0, 1.0, 1.0]))
    return model


def _time(policy, obs, repeats: int):
    policy.reset(0)
    policy.plan(obs)  # warm-up: spconv kernels, allocator
    times, traced = [], []
    for k in range(repeats):
        policy.reset(k)
        tracemalloc.start()
        t0 = time.perf_counter()
        grasps = policy.plan(obs)
        times.append(time.perf_counter() - t0)
        traced.append(tracemalloc.get_traced_memory()[1])
        tracemalloc.stop()
    return times, max(traced), grasps


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--out", type=Path, default=RESULTS)
    args = parser.parse_args()

    import numpy as np
    import spconv
    import torch

    from dataclasses import replace

    from grasp_bench.pointcloud import workspace_points
    from grasp_bench.policies.neural.backbone import voxelize
    from grasp_bench.policies.neural.policy import (
        EconomicGraspConfig,
        EconomicGraspPolicy,
        FineGraspConfig,
        FineGraspPolicy,
        GSNetConfig,
        GSNetPolicy,
    )

    obs = _observation()
    crop_points = int(len(workspace_points(obs, replace(obs.workspace, z_min_m=-0.02))))
    policies = {
        "gsnet": (GSNetPolicy, GSNetConfig),
        "economicgrasp": (EconomicGraspPolicy, EconomicGraspConfig),
        "finegrasp": (FineGraspPolicy, FineGraspConfig),
    }
    report = {
        "benchmark": "neural policies, one plan() call (crop, sample, voxelise, forward, decode, sort)",
        "frame": {"env": "ClutterClear-Delicate-v0", "seed": 0, "scene": 0, "width": obs.intrinsics.width,
                  "height": obs.intrinsics.height, "points_in_crop": crop_points},
        "weights": "random, graspable head biased so every point is a seed candidate (worst case for the heads)",
        "machine": {"python": platform.python_version(), "cpu_count": os.cpu_count(), "torch": torch.__version__,
                    "spconv": spconv.__version__, "numpy": np.__version__, "processor": platform.processor(),
                    "torch_threads_heads": 1, "torch_threads_spconv": 1},
        "repeats": args.repeats,
        "target_s": TARGET_S,
        "results": {},
    }
    for family, (policy_cls, config_cls) in policies.items():
        model = _model(family)
        for num_points in (15000, 20000):
            policy = policy_cls(config_cls(num_points=num_points), model=model)
            times, traced_peak, grasps = _time(policy, obs, args.repeats)
            points, _ = policy.sample_points(obs)
            row = {
                "median_s": round(statistics.median(times), 4),
                "min_s": round(min(times), 4),
                "max_s": round(max(times), 4),
                "voxels": int(len(voxelize(points).indices)),
                "grasps": len(grasps),
                "tracemalloc_peak_mb": round(traced_peak / 2**20, 1),
                "within_target": bool(statistics.median(times) <= TARGET_S),
            }
            report["results"][f"{family}@{num_points}"] = row
            print(f"{family:14s} {num_points:6d} pts  median {row['median_s'] * 1e3:7.1f} ms  "
                  f"min {row['min_s'] * 1e3:7.1f} ms  max {row['max_s'] * 1e3:7.1f} ms  "
                  f"voxels {row['voxels']}  traced peak {row['tracemalloc_peak_mb']} MB")
        del model
    report["peak_rss_mb"] = round(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024, 1)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(report, indent=2) + "\n")
    print(f"peak RSS {report['peak_rss_mb']} MB; wrote {args.out}")


if __name__ == "__main__":
    main()
