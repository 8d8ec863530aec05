"""Fidelity statistics of each sensor tier on a benchmark tabletop, beside the real frames' published ones.

    python benchmarks/sensor_fidelity.py [--seeds 3] [--out results/sensor_fidelity.md]

Scene: the 1.0 x 1.2 m table seen from the default tripod, with six delicate-set objects of four IR
materials (``object_sets/delicate/ir_materials.json``) in the workspace. Each tier captures the scene once
per seed; ``grasp_bench.sensors.fidelity.depth_statistics`` (what `grasp-bench sensor-stats` prints) is
taken with the ground-truth segmentation and averaged over the seeds. Writes the Markdown table and a JSON
file beside it with every number.

The real AnyGrasp RealSense frames are not part of this project: their row is the statistics quoted in
research/depth_sim.md §5, measured there with the same definitions.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np
import trimesh

from grasp_bench.scene.object_set import load_object_set
from grasp_bench.sensors.camera import D435Camera
from grasp_bench.sensors.fidelity import depth_statistics
from grasp_bench.sensors.materials import load_ir_materials
from grasp_bench.sensors.raycast import MeshInstance

REPO = Path(__file__).resolve().parents[1]
TIERS = ("ideal", "fast", "fast_correlated", "fast_correlated_noisy", "stereo")
OBJECTS = ("eraser", "marker", "teaspoon", "pen", "glue_stick", "scissors")
BANDS = ("0.45-0.50", "0.50-0.55", "0.55-0.60")
# research/depth_sim.md §5, AnyGrasp SDK tracking frames (1280x720, aligned to colour, fx 927).
REAL = {"rms_mm": (0.70, 0.84, 0.89), "s_eff": "0.09-0.10", "edge": 0.017, "elsewhere": 0.002, "equal": 0.81}


def tabletop() -> tuple[list[MeshInstance], dict[int, str]]:
    objects = load_object_set("delicate")
    materials = load_ir_materials(objects)
    table = trimesh.creation.box(extents=(1.0, 1.2, 0.05))
    T = np.eye(4)
    T[:3, 3] = (0.5, 0.0, -0.025)
    scene = [MeshInstance(table.vertices, table.faces, T, 0, (150, 140, 130), "matte")]
    by_segment = {0: "matte"}
    cells = [(x, y) for x in (0.44, 0.56) for y in (-0.09, 0.0, 0.09)]
    for i, (name, (x, y)) in enumerate(zip(OBJECTS, cells), start=1):
        spec = objects.get(name)
        mesh = trimesh.load(spec.visual_mesh, force="mesh")
        T = np.eye(4)
        T[:3, 3] = (x, y, -mesh.bounds[0][2])
        rgb = tuple(int(255 * c) for c in spec.rgba[:3])
        scene.append(MeshInstance(np.asarray(mesh.vertices), np.asarray(mesh.faces), T, i, rgb, materials[name]))
        by_segment[i] = materials[name]
    return scene, by_segment


def tier_statistics(tier: str, scene, by_segment, seeds: int) -> dict:
    camera = D435Camera(noise_tier=tier)
    fb = camera.sensor_model.stereo_focal_px * camera.sensor_model.baseline_m
    per_seed = []
    for seed in range(seeds):
        frame = camera.capture(scene, np.random.default_rng(seed))
        per_seed.append(depth_statistics(frame.depth, frame.segmentation))
    out = {"tier": tier, "rms_mm": {}, "s_eff": {}}
    for band in BANDS:
        values = [s["plane_fit_rms_by_band"][band] for s in per_seed if band in s["plane_fit_rms_by_band"]]
        if values:
            rms = float(np.mean([v["median_rms_mm"] for v in values]))
            z = float(np.mean([v["median_depth_m"] for v in values]))
            out["rms_mm"][band] = round(rms, 3)
            out["s_eff"][band] = round(rms / 1000 * fb / (z * z), 4)  # Intel: RMS = z^2 s / (f B)
    lags = per_seed[0]["residual_autocorrelation"]
    out["autocorrelation"] = {k: (None if any(s["residual_autocorrelation"][k] is None for s in per_seed) else
                                  round(float(np.mean([s["residual_autocorrelation"][k] for s in per_seed])), 3))
                              for k in lags}
    for key in ("neighbour_equal_fraction", "invalid_near_edges", "invalid_elsewhere", "valid_fraction",
                "left_band_px"):
        out[key] = round(float(np.mean([s[key] for s in per_seed])), 4)
    by_material: dict[str, list[float]] = {}
    for s in per_seed:
        for seg, frac in s.get("valid_fraction_by_segment", {}).items():
            if int(seg) > 0:
                by_material.setdefault(by_segment[int(seg)], []).append(frac)
    out["object_valid_by_material"] = {m: round(float(np.mean(v)), 3) for m, v in sorted(by_material.items())}
    return out


def markdown(rows: list[dict], seeds: int) -> str:
    def pct(x):
        return f"{100 * x:.1f}%"

    def f2(x):
        return "-" if x is None else f"{x:.2f}"

    lines = [
        "# Sensor fidelity: each tier against the real RealSense statistics",
        "",
        "Made by `python benchmarks/sensor_fidelity.py` (the numbers are also in `sensor_fidelity.json`): the",
        f"default-tripod tabletop with six delicate objects, {seeds} seeds per tier, 848x480 (f = 430 px). The",
        "statistics are `grasp-bench sensor-stats`' (`grasp_bench/sensors/fidelity.py`), with the ground-truth",
        "segmentation. **The real frames are not in this project**: the `real` row is the AnyGrasp SDK sample's",
        "statistics as quoted in `research/depth_sim.md` §5, measured there with the same definitions on",
        "1280x720 frames aligned to colour. Their IR stream has f ~ 640 px, so their RMS in mm is not",
        "comparable to an 848x480 tier's; the effective subpixel s_eff = RMS f B / z^2 (Intel's formula solved",
        "for s) is, and is the column to compare.",
        "",
        "| tier | plane RMS (mm) 0.45-0.50 / 0.50-0.55 / 0.55-0.60 m | s_eff (px) | residual autocorr. lag 1 / 2 / 4 / 8 "
        "| neighbour-equal | invalid near edges | invalid elsewhere |",
        "|---|---|---|---|---|---|---|",
        f"| real (AnyGrasp frames, quoted) | {' / '.join(f'{v:.2f}' for v in REAL['rms_mm'])} (f ~ 640) | "
        f"{REAL['s_eff']} | not quoted | {pct(REAL['equal'])} (after x1.45 alignment upsampling) | "
        f"{pct(REAL['edge'])} | {pct(REAL['elsewhere'])} |",
    ]
    for r in rows:
        rms = " / ".join(f2(r["rms_mm"].get(b)) for b in BANDS)
        s_eff = [v for v in r["s_eff"].values()]
        s_text = f"{min(s_eff):.3f}-{max(s_eff):.3f}" if s_eff else "-"
        ac = " / ".join(f2(v) for v in r["autocorrelation"].values())
        lines.append(f"| `{r['tier']}` | {rms} | {s_text} | {ac} | {pct(r['neighbour_equal_fraction'])} | "
                     f"{pct(r['invalid_near_edges'])} | {pct(r['invalid_elsewhere'])} |")
    materials = sorted({m for r in rows for m in r["object_valid_by_material"]})
    lines += ["", "Valid share of object pixels by IR material (`ir_materials.json`), and the left invalid band:", "",
              "| tier | " + " | ".join(materials) + " | left band (px) |",
              "|---|" + "---|" * (len(materials) + 1)]
    for r in rows:
        cells = " | ".join(pct(r["object_valid_by_material"][m]) if m in r["object_valid_by_material"] else "-"
                           for m in materials)
        lines.append(f"| `{r['tier']}` | {cells} | {r['left_band_px']:.0f} |")
    real_ratio = REAL["edge"] / REAL["elsewhere"]
    lines += ["", "Against issue 17's targets (plane RMS within 20% of the real frames', i.e. s_eff within 20% of 0.095;",
              f"edge-hole ratio, invalid near edges / elsewhere, within 2x of the real {real_ratio:.1f}):", ""]
    for r in rows:
        if r["tier"] == "ideal":
            continue
        s_mid = float(np.mean(list(r["s_eff"].values()))) if r["s_eff"] else float("nan")
        ratio = r["invalid_near_edges"] / r["invalid_elsewhere"] if r["invalid_elsewhere"] > 0 else float("inf")
        ok_rms = abs(s_mid / 0.095 - 1) <= 0.2
        ok_edge = 0.5 <= ratio / real_ratio <= 2.0
        lines.append(f"- `{r['tier']}`: s_eff {s_mid:.3f} = {s_mid / 0.095:.2f}x ({'within' if ok_rms else 'outside'} 20%); "
                     f"edge-hole ratio {ratio:.1f} = {ratio / real_ratio:.2f}x ({'within' if ok_edge else 'outside'} 2x)")
    stereo = next((r for r in rows if r["tier"] == "stereo"), None)
    if stereo is not None:
        lines += ["", "Where `stereo` still misses: its hole *levels* are "
                  f"{stereo['invalid_near_edges'] / REAL['edge']:.1f}x (near edges) and "
                  f"{stereo['invalid_elsewhere'] / REAL['elsewhere']:.1f}x (elsewhere) the real frames' (only their "
                  "ratio is a target); the dark and shiny objects of this table keep almost all their pixels (the "
                  "texture test drops about half of a dark 6 x 4 cm box, tests/test_sensor_noise_tiers.py, but a "
                  "thin dark marker's 15 px window also holds the table's dots); and the real frames' 81% equal "
                  "neighbours come partly from their x1.45 upsampling, which an IR-frame tier does not do.",
                  "", "Stereo settings set by these measurements (`grasp_bench/sensors/stereo.py`, `StereoParams`): "
                  "P1 = 1 bs^2 (OpenCV's rule of thumb, 8 bs^2, left s_eff at 1.48x: the strong penalty on 1-px "
                  "steps turns a slanted table into whole-pixel terraces); dots of radius 3 pattern px (~28 px, "
                  "SAPIEN's median blob: 1.07x against 1.22x at radius 2, both with P1 = 2 bs^2); a texture test by count (at least 8 pixels with a "
                  ">= 6 grey-level step in 15 x 15, as the D4's texture-count threshold) instead of a mean step "
                  "(which cut 2.3% of the table away from edges and gave the 0.45x edge-hole ratio); an 80 px "
                  "search instead of 128 (speed, results/bench_stereo.json)."]
    return "\n".join(lines) + "\n"


def picture(scene, path: Path) -> None:
    """One row per tier: the depth (grey, near = bright), its holes (red), and its error against the ideal
    render (blue -3 mm ... red +3 mm), seed 0."""
    from PIL import Image

    ideal = D435Camera(noise_tier="ideal").capture(scene, np.random.default_rng(0)).depth
    rows = []
    for tier in TIERS[1:]:
        depth = D435Camera(noise_tier=tier).capture(scene, np.random.default_rng(0)).depth
        valid = depth > 0
        grey = np.clip((1.0 - depth) / 0.6, 0, 1) * valid
        shown = np.stack([grey] * 3, axis=-1)
        holes = shown.copy()
        holes[~valid & (ideal > 0)] = (1.0, 0.0, 0.0)
        err = np.clip((depth - ideal) / 0.003, -1, 1)
        both = valid & (ideal > 0)
        error = np.ones(depth.shape + (3,)) * 0.5
        error[both] = np.stack([0.5 + 0.5 * err, 0.5 - 0.5 * np.abs(err), 0.5 - 0.5 * err], axis=-1)[both]
        error[~both] = 0.0
        rows.append(np.concatenate([shown, holes, error], axis=1))
    image = (np.concatenate(rows, axis=0) * 255).astype(np.uint8)
    Image.fromarray(image[::2, ::2]).save(path, optimize=True)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--seeds", type=int, default=3)
    parser.add_argument("--out", type=Path, default=REPO / "results" / "sensor_fidelity.md")
    args = parser.parse_args()
    scene, by_segment = tabletop()
    rows = [tier_statistics(tier, scene, by_segment, args.seeds) for tier in TIERS]
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.with_suffix(".json").write_text(json.dumps({"seeds": args.seeds, "real_quoted": REAL, "rows": rows},
                                                        indent=2) + "\n")
    picture(scene, args.out.with_suffix(".png"))
    text = markdown(rows, args.seeds)
    text += ("\n![each tier, seed 0](sensor_fidelity.png)\n\n" + "Rows: " + ", ".join(f"`{t}`" for t in TIERS[1:])
             + ". Columns: depth; its holes where the ideal render has a surface (red); its error against the ideal "
               "render, -3 mm (blue) to +3 mm (red).\n")
    args.out.write_text(text)
    print(args.out.read_text())


if __name__ == "__main__":
    main()
