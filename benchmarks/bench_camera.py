"""Time the D435 camera: ray-cast render and each noise tier, at both presets, on a tabletop scene.

    python benchmarks/bench_camera.py [--repeats 15] [--out results/bench_camera.json]

The scene is a table plus 6 objects (boxes and cylinders, tessellated to a few thousand triangles each,
like the object-set meshes) seen from the default tripod; a 10-object variant is timed too. Every render
builds its BVH afresh, as a capture after the objects have moved must. Budget (DESIGN.md): one `fast`
frame <= 50 ms on the 2-core CPU box.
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
import open3d as o3d
import trimesh

from grasp_bench.sensors.camera import D435Camera
from grasp_bench.sensors.intrinsics import INTRINSICS_PRESETS, sensor_model_preset
from grasp_bench.sensors.mount import TripodMount
from grasp_bench.sensors.noise import NOISE_TIERS, SCENE_TIERS, apply_noise
from grasp_bench.sensors.raycast import MeshInstance, RaycastRenderer

REPO = Path(__file__).resolve().parents[1]


def tabletop_scene(n_objects: int, seed: int = 0) -> list[MeshInstance]:
    """A 1.0 x 1.2 m table (top at z = 0) and ``n_objects`` small boxes and cylinders in the workspace."""
    rng = np.random.default_rng(seed)
    table = trimesh.creation.box(extents=(1.0, 1.2, 0.05))
    T = np.eye(4)
    T[:3, 3] = (0.5, 0.0, -0.025)
    scene = [MeshInstance(table.vertices, table.faces, T, 0, (150, 140, 130))]
    # Grid cells inside the 0.3 x 0.3 m workspace, so that objects do not overlap.
    cells = [(x, y) for x in (0.40, 0.50, 0.60) for y in (-0.11, -0.037, 0.037, 0.11)]
    order = rng.permutation(len(cells))
    for i in range(n_objects):
        if i % 2 == 0:
            size = rng.uniform((0.02, 0.015, 0.01), (0.06, 0.04, 0.05))
            mesh = trimesh.creation.box(extents=size).subdivide().subdivide().subdivide().subdivide()
            height = size[2]
        else:
            radius, height = rng.uniform(0.008, 0.025), rng.uniform(0.02, 0.08)
            mesh = trimesh.creation.cylinder(radius=radius, height=height, sections=640)
        x, y = cells[order[i % len(cells)]]
        yaw = rng.uniform(0, 2 * np.pi)
        T = trimesh.transformations.rotation_matrix(yaw, (0, 0, 1))
        T[:3, 3] = (x, y, height / 2)
        rgb = tuple(int(c) for c in rng.integers(40, 255, 3))
        scene.append(MeshInstance(np.asarray(mesh.vertices), np.asarray(mesh.faces), T, i + 1, rgb))
    return scene


def pinhole_rays(intr):
    return o3d.t.geometry.RaycastingScene.create_rays_pinhole(
        o3d.core.Tensor(intr.K), o3d.core.Tensor(np.eye(4)), intr.width, intr.height
    )


def open3d_cast_only(scene: list[MeshInstance], rays, T_world_camera) -> None:
    """Open3D's share of a render: build the scene and cast one ray per pixel, no post-processing."""
    T_camera_world = np.linalg.inv(T_world_camera)
    rs = o3d.t.geometry.RaycastingScene()
    for inst in scene:
        T = T_camera_world @ inst.T_world_body
        verts = (inst.vertices @ T[:3, :3].T + T[:3, 3]).astype(np.float32)
        rs.add_triangles(o3d.core.Tensor(verts), o3d.core.Tensor(inst.triangles.astype(np.uint32)))
    rs.cast_rays(rays)


def timed(fn, repeats: int, warmup: int = 2) -> dict:
    for _ in range(warmup):
        fn()
    samples = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        samples.append((time.perf_counter() - t0) * 1e3)
    samples.sort()
    return {
        "median_ms": round(statistics.median(samples), 2),
        "p90_ms": round(samples[min(len(samples) - 1, int(0.9 * len(samples)))], 2),
        "min_ms": round(samples[0], 2),
    }


def cpu_name() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or "unknown"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=15)
    parser.add_argument("--out", type=Path, default=REPO / "results" / "bench_camera.json")
    args = parser.parse_args()

    T_world_camera = TripodMount().T_world_camera
    renderer = RaycastRenderer()
    rows = []
    for n_objects in (6, 10):
        scene = tabletop_scene(n_objects)
        n_tris = int(sum(len(inst.triangles) for inst in scene))
        for preset in INTRINSICS_PRESETS:
            sensor = sensor_model_preset(preset)
            intr = sensor.intrinsics
            frame = renderer.render(scene, intr, T_world_camera)
            rays = pinhole_rays(intr)
            row = {
                "scene": f"table+{n_objects}",
                "triangles": n_tris,
                "preset": preset,
                "resolution": f"{intr.width}x{intr.height}",
                "hit_fraction": round(float(np.mean(frame.depth > 0)), 3),
                "render": timed(lambda: renderer.render(scene, intr, T_world_camera), args.repeats),
                "open3d_cast_only": timed(
                    lambda: open3d_cast_only(scene, rays, T_world_camera), args.repeats  # noqa: B023
                ),
            }
            # The scene tiers (stereo) render the scene themselves: bench_stereo.py times them.
            for tier in (t for t in NOISE_TIERS if t not in SCENE_TIERS):
                rng = np.random.default_rng(0)
                row[f"noise_{tier}"] = timed(
                    lambda: apply_noise(frame.depth, sensor, tier, rng), args.repeats  # noqa: B023
                )
            camera = D435Camera(sensor_model=sensor, noise_tier="fast")
            rng = np.random.default_rng(0)
            row["capture_fast"] = timed(lambda: camera.capture(scene, rng), args.repeats)  # noqa: B023
            rows.append(row)

    header = (
        f"{'scene':<10} {'preset':<18} {'tris':>6} {'render':>8} {'o3d':>6} {'ideal':>7} {'fast':>7} "
        f"{'capture':>8}"
    )
    print(header + "   (median ms; o3d = Open3D build + cast alone; capture = render + fast noise)")
    for r in rows:
        print(
            f"{r['scene']:<10} {r['preset']:<18} {r['triangles']:>6} {r['render']['median_ms']:>8.1f} "
            f"{r['open3d_cast_only']['median_ms']:>6.1f} {r['noise_ideal']['median_ms']:>7.1f} {r['noise_fast']['median_ms']:>7.1f} "
            f"{r['capture_fast']['median_ms']:>8.1f}"
        )
    result = {
        "benchmark": "bench_camera",
        "repeats": args.repeats,
        "machine": {
            "cpu": cpu_name(),
            "cpu_count": os.cpu_count(),
            "python": platform.python_version(),
            "numpy": np.__version__,
            "open3d": o3d.__version__,
        },
        "rows": rows,
    }
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(result, indent=2) + "\n")
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
