"""How each sensor tier misdraws the delicate suite's objects: the error behind results/sensor_tiers/.

    python benchmarks/sensor_tier_errors.py [--seeds 0] [--out results/sensor_tiers/object_errors.json]

For every delicate scene and seed, the env is reset once per tier (the same settled layout and sensor
seed) and its depth compared with the ideal render's, pixel by pixel, using the ground-truth
segmentation:

* object pixels: the share with a return, the share within 5 mm of the true depth (depth_sim.md §5
  metric 5, "per-object recall"), the median signed error (positive: farther, i.e. the object looks lower);
* table pixels within 4 px of an object (its silhouette, in the ideal render) that come back more than
  5 mm nearer than the table: the object drawn fatter than it is ("edge fattening", a block matcher's
  window straddling the edge).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np
from scipy.ndimage import binary_dilation

from grasp_bench.envs.clutter_clear import ClutterClearEnv

REPO = Path(__file__).resolve().parents[1]
TIERS = ("ideal", "fast", "fast_correlated", "stereo")


def frames(tier: str, seeds) -> list[tuple[np.ndarray, np.ndarray]]:
    """(depth, segmentation) after reset, for scenes 0-4 x ``seeds``."""
    env = ClutterClearEnv(suite="delicate", noise=tier, privileged=True)
    out = []
    try:
        for scene in range(5):
            for seed in seeds:
                obs, info = env.reset(seed=seed, options={"scene": scene})
                out.append((obs["depth"].copy(), info["privileged"]["segmentation"].copy()))
    finally:
        env.close()
    return out


def errors(tier_frames, ideal_frames) -> dict:
    valid, close, signed, fat = [], [], [], []
    for (depth, _), (ideal, seg) in zip(tier_frames, ideal_frames):
        for sid in np.unique(seg[seg > 0]):
            mask = seg == sid
            valid.append(float(np.mean(depth[mask] > 0)))
            both = mask & (depth > 0)
            err = depth[both] - ideal[both]
            close.append(float(np.mean(np.abs(err) <= 0.005)) if err.size else 0.0)
            if err.size:
                signed.append(float(np.median(err)))
        rim = binary_dilation(seg > 0, iterations=4) & (seg == 0) & (depth > 0)
        fat.append(float(np.mean(depth[rim] < ideal[rim] - 0.005)) if rim.any() else 0.0)
    return {"object_valid_share": round(float(np.mean(valid)), 4),
            "object_within_5mm_share": round(float(np.mean(close)), 4),
            "object_median_error_mm": round(1000 * float(np.median(signed)), 2),
            "table_rim_raised_share": round(float(np.mean(fat)), 4)}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--seeds", type=int, nargs="+", default=[0])
    parser.add_argument("--out", type=Path, default=REPO / "results" / "sensor_tiers" / "object_errors.json")
    args = parser.parse_args()
    ideal = frames("ideal", args.seeds)
    rows = {tier: errors(frames(tier, args.seeds) if tier != "ideal" else ideal, ideal) for tier in TIERS}
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps({"seeds": args.seeds, "scenes": [0, 1, 2, 3, 4], "tiers": rows}, indent=2) + "\n")
    for tier, row in rows.items():
        print(tier, row)


if __name__ == "__main__":
    main()
