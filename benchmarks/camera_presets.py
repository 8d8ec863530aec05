"""What each named camera mount sees of the delicate suite: visible objects and their pixels, per preset.

    python benchmarks/camera_presets.py [--seeds 0 1 2 3 4] [--out results/camera_presets.md]

For every delicate scene and seed, the env is reset under each mount of ``sensors.mount.MOUNT_PRESETS``
(same settled layout: the mount does not change the drop) and the ideal render's ground-truth
segmentation is counted: an object is *visible* with at least ``--min-pixels`` pixels (the antipodal
policy's point cloud needs a few dozen points of an object to sample a grasp on it). Also the median
depth of the object pixels and the share of the image the workspace's objects cover. Writes Markdown and
JSON (same name) beside each other.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from grasp_bench.config import BenchConfig, with_overrides
from grasp_bench.envs.clutter_clear import ClutterClearEnv
from grasp_bench.sensors.mount import MOUNT_PRESETS, mount_preset

REPO = Path(__file__).resolve().parents[1]


def preset_statistics(name: str, seeds, min_pixels: int) -> dict:
    """Per-object pixel counts of one mount over the delicate suite's 5 scenes x ``seeds``."""
    config = with_overrides(BenchConfig(), {**mount_preset(name).overrides(), "sensor.noise": "ideal"})
    env = ClutterClearEnv(config=config, privileged=True)
    pixels, depths, per_episode = [], [], []
    try:
        for scene in range(5):
            for seed in seeds:
                obs, info = env.reset(seed=seed, options={"scene": scene})
                seg = info["privileged"]["segmentation"]
                counts = np.bincount(seg[seg > 0].ravel(), minlength=7)[1:7]
                pixels.extend(int(c) for c in counts)
                per_episode.append(float(np.mean(counts >= min_pixels)))
                depths.append(float(np.median(obs["depth"][seg > 0])))
    finally:
        env.close()
    pixels_arr = np.asarray(pixels)
    return {
        "mount": name, "eye": list(mount_preset(name).eye),
        "tilt_from_vertical_deg": round(float(np.degrees(np.arccos(-mount_preset(name).T_world_camera[2, 2]))), 2),
        "objects": int(pixels_arr.size),
        "visible_fraction": round(float(np.mean(pixels_arr >= min_pixels)), 4),
        "episodes_all_visible": round(float(np.mean(np.asarray(per_episode) == 1.0)), 4),
        "median_object_pixels": int(np.median(pixels_arr)),
        "p10_object_pixels": int(np.percentile(pixels_arr, 10)),
        "median_object_depth_m": round(float(np.median(depths)), 3),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2, 3, 4])
    parser.add_argument("--min-pixels", type=int, default=50)
    parser.add_argument("--out", type=Path, default=REPO / "results" / "camera_presets.md")
    args = parser.parse_args()
    rows = [preset_statistics(name, args.seeds, args.min_pixels) for name in MOUNT_PRESETS]
    lines = [
        "# Camera mounts: what each sees of the delicate suite",
        "",
        f"Made by `python benchmarks/camera_presets.py` (delicate scenes 0-4, seeds {args.seeds}, ideal depth, "
        f"848x480; numbers also in `{args.out.with_suffix('.json').name}`). Visible: at least {args.min_pixels} "
        "pixels of the object in the ground-truth segmentation.",
        "",
        "| mount | tilt from vertical | objects visible | episodes with all 6 visible | median / p10 object pixels "
        "| median object depth |",
        "|---|---|---|---|---|---|",
    ]
    for r in rows:
        lines.append(f"| `{r['mount']}` | {r['tilt_from_vertical_deg']:.1f} deg | {100 * r['visible_fraction']:.1f}% "
                     f"of {r['objects']} | {100 * r['episodes_all_visible']:.0f}% | {r['median_object_pixels']} / "
                     f"{r['p10_object_pixels']} | {r['median_object_depth_m']:.3f} m |")
    lines += ["", "Closed loop (antipodal, seeds 0-4, `fast` tier) under each mount: `camera_presets/compare.md`, made by",
              "`grasp-bench compare results/sensor_tiers/fast/antipodal results/camera_presets/graspnet_rig/antipodal "
              "--vary sensor.mount`."]
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.with_suffix(".json").write_text(json.dumps({"seeds": args.seeds, "min_pixels": args.min_pixels,
                                                         "rows": rows}, indent=2) + "\n")
    args.out.write_text("\n".join(lines) + "\n")
    print(args.out.read_text())


if __name__ == "__main__":
    main()
