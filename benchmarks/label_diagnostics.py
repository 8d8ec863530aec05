"""The two label defects behind the collapsed networks, measured (docs/neural_collapse.md §1-2).

    python benchmarks/label_diagnostics.py [--label-dir DIR] [--poses 50]

1. Angle targets: over ``--poses`` random object poses, the angle between the closing axis a label names
   and the closing axis of the template grasp the network is trained on for it, with the old index reuse
   and with ``train.view_matching``.
2. Mask survival: on delicate scene 0, seed 0 (the first benchmark frame), the positive label grasps
   (0 < mu <= 0.8) of each object that GraspNet's masks and our ExecutionModel keep.
3. What a working grasp head looks like: the label-replay policy's 50 best grasps on the five seed-0
   frames, as distinct approach views (of the 300 templates) and distinct widths (1 mm bins), and the
   views of the 50 best after GraspNet's NMS (``top50_views_nms``, with ``nms_kept`` survivors). The
   collapse thresholds (``simgraspnet.score.COLLAPSE_THRESHOLDS``) are set from these.

Writes results/label_diagnostics.json. Labels are read from (or computed into) ``--label-dir``.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np
import torch


def angle_errors(poses: int) -> dict:
    from scipy.spatial.transform import Rotation

    from grasp_bench.grasp import approach_to_rotation
    from grasp_bench.policies.neural.ops import grasp_views
    from grasp_bench.simgraspnet.labels import grasp_rotations
    from grasp_bench.simgraspnet.train import view_matching

    R_label, views = grasp_rotations(), grasp_views(300).astype(np.float64)
    new, old = [], []
    for R_co in Rotation.random(poses, random_state=1).as_matrix():
        perm, shift = view_matching(R_co)
        for t in range(0, 300, 3):
            for a in range(12):
                truth = (R_co @ R_label[perm[t], a])[:, 1]
                for k, out in (((a + shift[t]) % 12, new), (a, old)):
                    net = approach_to_rotation(-views[t], k * np.pi / 12)[0][:, 1]
                    out.append(np.degrees(np.arccos(min(1.0, abs(float(truth @ net))))))
    stats = lambda e: {"median_deg": float(np.median(e)), "p95_deg": float(np.percentile(e, 95)), "max_deg": float(max(e))}
    return {"poses": poses, "object_frame_index_reused": stats(old), "view_matching": stats(new)}


def mask_survival(label_dir: Path) -> dict:
    import trimesh

    from grasp_bench.pointcloud import transform_points
    from grasp_bench.scene.clutter import settle_scene
    from grasp_bench.scene.object_set import load_object_set
    from grasp_bench.scene.suites import get_suite
    from grasp_bench.simgraspnet.labels import LabelConfig, collision_points, load_or_compute_labels
    from grasp_bench.simgraspnet.scenes import ExecutionModel, scene_collision

    spec = get_suite("delicate").scene_spec(0, 0)
    objects = load_object_set(spec.object_set)
    settled = settle_scene(spec, object_set=objects)
    meshes = [trimesh.load(str(objects.get(n).visual_mesh), force="mesh", process=False) for n in settled.object_names]
    scene_pts = np.concatenate([transform_points(T, collision_points(m, 0.004)) for m, T in zip(meshes, settled.poses)])
    out = {}
    for name, mesh, T in zip(settled.object_names, meshes, settled.poses):
        lab, _ = load_or_compute_labels(objects.get(name).visual_mesh, label_dir, LabelConfig(), name=name)
        positive = (lab.scores > 0) & (lab.scores <= 0.8)
        graspnet = scene_collision(lab, T, scene_pts, model=None)
        ours = scene_collision(lab, T, scene_pts, model=ExecutionModel(), center_of_mass=mesh.center_mass)
        out[name] = {"positive": int(positive.sum()), "kept_graspnet_masks": int((positive & ~graspnet).sum()),
                     "kept_execution_model": int((positive & ~ours).sum())}
    return {"frame": "delicate scene 0, seed 0", "objects": out}


def label_replay_spread(label_dir: Path) -> dict:
    import gymnasium as gym

    import grasp_bench  # noqa: F401  (registers the envs)
    from grasp_bench.observation import Observation
    from grasp_bench.policies.neural.ops import grasp_views
    from grasp_bench.policies.registry import make_policy

    views = grasp_views(300).astype(np.float64)
    policy = make_policy("labels", {"label_dir": str(label_dir)})
    out = {}
    for scene in range(5):
        env = gym.make("ClutterClear-Delicate-v0", privileged=True)
        try:
            obs, info = env.reset(seed=0, options={"scene": scene})
            grasps = policy.plan(Observation.from_gym(obs, info["privileged"]))
        finally:
            env.close()
        top = grasps[np.arange(min(50, len(grasps)))]
        kept = grasps.nms()
        top_nms = kept[np.arange(min(50, len(kept)))]
        out[f"delicate-{scene}"] = {
            "top50_views": int(len(np.unique(np.argmax(-top.rotations[:, :, 0] @ views.T, axis=1)))),
            "top50_widths": int(len(np.unique(np.round(top.widths * 1000)))),
            "top50_views_nms": int(len(np.unique(np.argmax(-top_nms.rotations[:, :, 0] @ views.T, axis=1)))),
            "nms_kept": len(kept),
        }
    return out


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--label-dir", default=str(Path.home() / ".cache" / "grasp-bench" / "labels"))
    ap.add_argument("--poses", type=int, default=50)
    ap.add_argument("--out", default="results/label_diagnostics.json")
    args = ap.parse_args()
    torch.set_num_threads(1)
    results = {"angle_targets": angle_errors(args.poses), "mask_survival": mask_survival(Path(args.label_dir)),
               "label_replay_top50": label_replay_spread(Path(args.label_dir))}
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(json.dumps(results, indent=2))
    print(json.dumps(results, indent=2))


if __name__ == "__main__":
    main()
