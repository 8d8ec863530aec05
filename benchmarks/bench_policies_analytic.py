"""Time the analytic policies on a 1280x720 D435-like frame of six delicate objects.

The frame: six objects of the shipped ``delicate`` set, drawn and placed by a fixed seed (each resting
on its body-frame bottom, random yaw, kept 3 cm apart), ray-cast at GraspNet's RealSense 1280x720
intrinsics from the benchmark tripod, with the ``fast`` D435 noise tier when the sensor module offers it.
Writes ``results/bench_policies_analytic.json``.

    python benchmarks/bench_policies_analytic.py [--repeats 10] [--out results/bench_policies_analytic.json]
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import time
from pathlib import Path

import numpy as np

RESULTS = Path(__file__).resolve().parents[1] / "results" / "bench_policies_analytic.json"


def _scene(seed: int, count: int = 6):
    import trimesh

    from grasp_bench.scene.object_set import load_object_set

    rng = np.random.default_rng(seed)
    objects = load_object_set("delicate").objects
    chosen = [objects[i] for i in sorted(rng.choice(len(objects), size=count, replace=False))]
    placed, xy_taken = [], []
    for spec in chosen:
        mesh = trimesh.load(spec.visual_mesh, force="mesh")
        radius = 0.5 * float(np.linalg.norm(mesh.extents[:2]))
        for _ in range(1000):
            xy = rng.uniform(-0.1, 0.1, 2) + (0.5, 0.0)
            if all(np.linalg.norm(xy - q) > radius + r + 0.03 for q, r in xy_taken):
                break
        xy_taken.append((xy, radius))
        yaw = rng.uniform(0, 2 * np.pi)
        T = trimesh.transformations.rotation_matrix(yaw, (0, 0, 1))
        T[:3, 3] = (xy[0], xy[1], -mesh.vertices[:, 2].min())
        placed.append((spec, mesh, T))
    return placed


def _observation(placed, noise_seed: int):
    import trimesh

    from grasp_bench.observation import Observation
    from grasp_bench.sensors.intrinsics import GRASPNET_REALSENSE_1280x720, sensor_model_preset
    from grasp_bench.sensors.mount import TripodMount
    from grasp_bench.sensors.raycast import MeshInstance, render

    table = trimesh.creation.box((1.2, 0.8, 0.05))
    T_table = np.eye(4)
    T_table[:3, 3] = (0.5, 0.0, -0.025)
    instances = [MeshInstance(table.vertices, table.faces, T_table, 0)]
    for i, (_, mesh, T) in enumerate(placed):
        instances.append(MeshInstance(mesh.vertices, mesh.faces, T, i + 1))
    T_world_camera = TripodMount().T_world_camera
    depth = render(instances, GRASPNET_REALSENSE_1280x720, T_world_camera).depth
    tier = "ideal"
    try:
        from grasp_bench.sensors.noise import apply_noise

        depth = apply_noise(depth, sensor_model_preset("graspnet_1280x720"), "fast", np.random.default_rng(noise_seed))
        tier = "fast"
    except ImportError:
        pass
    privileged = {
        "object_poses": {i: T for i, (_, _, T) in enumerate(placed)},
        "object_meshes": {i: str(spec.visual_mesh) for i, (spec, _, _) in enumerate(placed)},
    }
    obs = Observation(
        depth=depth, rgb=np.zeros(depth.shape + (3,), np.uint8), intrinsics=GRASPNET_REALSENSE_1280x720,
        T_world_camera=T_world_camera, privileged=privileged,
    )
    return obs, tier


def _time(policy, obs, repeats: int):
    policy.reset(0)
    grasps = policy.plan(obs)  # warm-up: imports, caches
    times = []
    for k in range(repeats):
        policy.reset(k)
        t0 = time.perf_counter()
        grasps = policy.plan(obs)
        times.append(time.perf_counter() - t0)
    return times, grasps


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=10)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", type=Path, default=RESULTS)
    args = parser.parse_args()

    import open3d
    import scipy

    from grasp_bench.pointcloud import workspace_points
    from grasp_bench.policies.registry import make_policy

    placed = _scene(args.seed)
    obs, tier = _observation(placed, args.seed)
    n_points = int(len(workspace_points(obs, obs.workspace)))
    report = {
        "benchmark": "analytic policies, one plan() call",
        "frame": {"width": obs.intrinsics.width, "height": obs.intrinsics.height, "noise_tier": tier,
                  "objects": [spec.name for spec, _, _ in placed], "object_points_in_workspace": n_points},
        "machine": {"python": platform.python_version(), "cpu_count": os.cpu_count(), "numpy": np.__version__,
                    "open3d": open3d.__version__, "scipy": scipy.__version__, "processor": platform.processor()},
        "repeats": args.repeats,
        "target_s": {"antipodal": 0.5},
        "policies": {},
    }
    for name in ("antipodal", "random", "oracle"):
        times, grasps = _time(make_policy(name), obs, args.repeats)
        report["policies"][name] = {
            "median_s": round(statistics.median(times), 4),
            "min_s": round(min(times), 4),
            "max_s": round(max(times), 4),
            "grasps": len(grasps),
        }
        print(f"{name:10s} median {statistics.median(times) * 1e3:7.1f} ms  min {min(times) * 1e3:7.1f} ms  "
              f"max {max(times) * 1e3:7.1f} ms  grasps {len(grasps)}")
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(report, indent=2) + "\n")
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
