"""Time the `stereo` sensor tier (ray-cast IR pair, dot pattern, OpenCV SGBM) and the correlated tiers.

    python benchmarks/bench_stereo.py [--repeats 7] [--out results/bench_stereo.json]

Same tabletop scene as bench_camera.py (a table and 6 boxes / cylinders from the default tripod). A stereo
frame is timed whole (left render + right render + projector shadow render + both IR images + SGBM +
conversion) and by stage. 1280x720 is timed on an IR-frame model of that mode (fx 640.3, realsense-ros
#2788), since the stereo tier renders in the IR imager's own frame. Budget (DESIGN.md): one `stereo`
frame <= 0.3 s at 848x480 on the 2-core CPU box; `fast` <= 60 ms.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_camera import cpu_name, tabletop_scene, timed  # noqa: E402

from grasp_bench.observation import CameraIntrinsics  # noqa: E402
from grasp_bench.sensors.camera import D435Camera  # noqa: E402
from grasp_bench.sensors.intrinsics import SensorModel, sensor_model_preset  # noqa: E402
from grasp_bench.sensors.noise import apply_noise, disparity_to_depth  # noqa: E402
from grasp_bench.sensors.stereo import StereoParams, StereoRig  # noqa: E402

REPO = Path(__file__).resolve().parents[1]

# The tier as first committed (results/sensor_fidelity.md before the issue-17 tuning): the 0-128 px
# search, OpenCV's P1 = 8 bs^2, radius-2 dots, no texture test. Timed beside the current defaults in the
# same run, so that the ratio holds on a loaded machine.
FIRST_SETTINGS = StereoParams(num_disparities=128, p1_per_px=8, dot_radius_px=2.0, texture_count=0)

# The D435's 1280x720 IR mode: fx ~ 640.3, principal point near the centre (realsense-ros#2788).
IR_1280x720 = SensorModel(
    intrinsics=CameraIntrinsics(width=1280, height=720, fx=640.3, fy=640.3, cx=639.2, cy=359.5),
    stereo_focal_px=640.3,
)


def alternating(fn_a, fn_b, repeats: int, warmup: int = 2) -> tuple[dict, dict]:
    """``timed``'s summary of two functions run in turn (a, b, a, b, ...), after ``warmup`` rounds."""
    samples: tuple[list[float], list[float]] = ([], [])
    for i in range(warmup + repeats):
        for fn, out in ((fn_a, samples[0]), (fn_b, samples[1])):
            t0 = time.perf_counter()
            fn()
            if i >= warmup:
                out.append((time.perf_counter() - t0) * 1e3)

    def summary(values: list[float]) -> dict:
        values = sorted(values)
        return {"median_ms": round(statistics.median(values), 2),
                "p90_ms": round(values[min(len(values) - 1, int(0.9 * len(values)))], 2),
                "min_ms": round(values[0], 2)}

    return summary(samples[0]), summary(samples[1])


def stage_times(camera: D435Camera, scene, repeats: int) -> dict:
    rig = camera._stereo()
    T = camera.T_world_camera
    left = camera._renderer.render(scene, camera.intrinsics, T)
    rng = np.random.default_rng(0)
    ir = rig.render_ir(scene, left, T, rng)
    disparity = rig.match(*ir)
    return {
        "render_left": timed(lambda: camera._renderer.render(scene, camera.intrinsics, T), repeats),
        "render_right_and_projector_plus_ir_images": timed(lambda: rig.render_ir(scene, left, T, rng), repeats),
        "sgbm_match": timed(lambda: rig.match(*ir), repeats),
        "disparity_to_depth": timed(lambda: disparity_to_depth(disparity, disparity > 0, rig.sensor, rig.noise_params,
                                                               quantise_disparity=False), repeats),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--repeats", type=int, default=7)
    parser.add_argument("--out", type=Path, default=REPO / "results" / "bench_stereo.json")
    args = parser.parse_args()
    import cv2

    scene = tabletop_scene(6)
    rows = []
    for label, sensor in (("848x480", sensor_model_preset("d435_848x480")), ("1280x720", IR_1280x720)):
        camera = D435Camera(sensor_model=sensor, noise_tier="stereo")
        first = D435Camera(sensor_model=sensor, noise_tier="stereo")
        first._stereo_rig["rig"] = StereoRig(sensor, first.noise_params, first._renderer, FIRST_SETTINGS)
        # The two settings alternate, frame by frame, so that a change in the machine's load hits both.
        current_ms, first_ms = alternating(lambda: camera.capture(scene, np.random.default_rng(1)),
                                           lambda: first.capture(scene, np.random.default_rng(1)), args.repeats)
        row = {"resolution": label, "stereo_frame": current_ms, "stereo_frame_first_settings": first_ms}
        row["first_settings_over_current"] = round(
            row["stereo_frame_first_settings"]["median_ms"] / row["stereo_frame"]["median_ms"], 2)
        row["stages"] = stage_times(camera, scene, args.repeats)
        # On a shared machine absolute times drift with the load; the frame in units of one left render
        # (the same render bench_camera.py times) carries over between runs and machines better.
        row["stereo_frame_over_render_left"] = round(
            row["stereo_frame"]["median_ms"] / row["stages"]["render_left"]["median_ms"], 2)
        depth = camera._renderer.render(scene, camera.intrinsics, camera.T_world_camera).depth
        for tier in ("fast", "fast_correlated"):
            row[f"noise_{tier}"] = timed(lambda t=tier: apply_noise(depth, sensor, t, np.random.default_rng(2)),
                                         args.repeats)
        rows.append(row)
    result = {
        "benchmark": "bench_stereo",
        "repeats": args.repeats,
        "machine": {"cpu": cpu_name(), "cpu_count": os.cpu_count(),
                    "load_average_1min_at_start": round(os.getloadavg()[0], 2), "python": platform.python_version(),
                    "numpy": np.__version__, "opencv": cv2.__version__},
        "budget_ms": {"stereo_848x480": 300, "fast_848x480": 60},
        "rows": rows,
    }
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(result, indent=2) + "\n")
    for row in rows:
        print(f"{row['resolution']}: stereo {row['stereo_frame']['median_ms']:.0f} ms "
              f"(first settings {row['stereo_frame_first_settings']['median_ms']:.0f} ms) "
              f"(min {row['stereo_frame']['min_ms']:.0f}); fast {row['noise_fast']['median_ms']:.0f} ms, "
              f"fast_correlated {row['noise_fast_correlated']['median_ms']:.0f} ms")
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
