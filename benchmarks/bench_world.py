"""Time the simulated world: scene build + settle of each delicate scene (6 objects), robot load, and
one camera frame per noise tier at both resolutions on a real settled scene.

    python benchmarks/bench_world.py [--repeats 5] [--out results/bench_world.json]

Targets (issue "The simulated world", 2-core CPU): settle <= 1 s; `fast` frame <= 50 ms at 848x480.
"""

from __future__ import annotations

import argparse
import json
import platform
import statistics
import time
from pathlib import Path

import numpy as np

from grasp_bench.robot.description import load_fr3
from grasp_bench.scene.clutter import settle_scene
from grasp_bench.scene.object_set import load_object_set
from grasp_bench.scene.suites import DELICATE
from grasp_bench.sensors.camera import D435Camera
from grasp_bench.sensors.intrinsics import INTRINSICS_PRESETS, sensor_model_preset
from grasp_bench.sensors.noise import NOISE_TIERS
from grasp_bench.sim.pybullet_robot import PyBulletRobot
from grasp_bench.sim.pybullet_world import PyBulletWorld, populate

REPO = Path(__file__).resolve().parents[1]


def stats(samples_s: list[float]) -> dict:
    ms = sorted(1000 * s for s in samples_s)
    return {"median_ms": round(statistics.median(ms), 2), "min_ms": round(ms[0], 2), "max_ms": round(ms[-1], 2)}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--out", default=str(REPO / "results" / "bench_world.json"))
    args = parser.parse_args()
    object_set = load_object_set("delicate")

    settle_rows = []
    for scene in range(len(DELICATE.scenes)):
        samples, sim_times = [], []
        for _ in range(args.repeats):
            t = time.perf_counter()
            settled = settle_scene(DELICATE.scene_spec(scene, 0), object_set=object_set)
            samples.append(time.perf_counter() - t)
            sim_times.append(settled.simulated_time_s)
        settle_rows.append({"scene": scene, "objects": len(settled.indices), "simulated_s": sim_times[0], **stats(samples)})
        print(f"scene {scene}: settle {settle_rows[-1]['median_ms']:.0f} ms wall for {sim_times[0]:.2f} s simulated")

    description = load_fr3()
    load_samples = []
    for _ in range(args.repeats):
        with PyBulletWorld() as world:
            t = time.perf_counter()
            PyBulletRobot(world, description)
            load_samples.append(time.perf_counter() - t)
    print(f"robot load: {stats(load_samples)['median_ms']:.1f} ms")

    settled = settle_scene(DELICATE.scene_spec(0, 0), object_set=object_set)
    frame_rows = []
    with PyBulletWorld() as world:
        populate(world, settled, object_set)
        instances = world.mesh_instances()
        for preset in INTRINSICS_PRESETS:
            for tier in NOISE_TIERS:
                camera = D435Camera(sensor_model=sensor_model_preset(preset), noise_tier=tier)
                rng = np.random.default_rng(0)
                camera.capture(instances, rng)  # warm the ray cache
                samples = []
                for _ in range(args.repeats * 3):
                    t = time.perf_counter()
                    camera.capture(instances, rng)
                    samples.append(time.perf_counter() - t)
                frame_rows.append({"preset": preset, "tier": tier, **stats(samples)})
                print(f"{preset:18s} {tier:6s} frame {frame_rows[-1]['median_ms']:.1f} ms (render + noise)")

    result = {
        "benchmark": "bench_world",
        "command": "python benchmarks/bench_world.py",
        "machine": {"cpu_count": __import__("os").cpu_count(), "python": platform.python_version()},
        "settle_6_objects": settle_rows,
        "robot_load": stats(load_samples),
        "frames": frame_rows,
    }
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(json.dumps(result, indent=2))
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
