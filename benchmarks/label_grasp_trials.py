"""Each label grasp of one object, executed alone from the same state: which label grasps does the physics hold?

    python benchmarks/label_grasp_trials.py --scene 2 --seed 1 --object key --grasps 12 --stride 2 \
        --label-dir DIR [--set max_plate_tilt_deg=180 ...]

The label-replay policy (``policies/labels.py``) ranks the labels of every visible object; this script keeps
the ranked grasps of ``--object``, takes every ``--stride``-th of the first ``--grasps x --stride``, and
for each one resets the env to the same (scene, seed) and executes that grasp alone (the arm executor,
as ``evaluate`` runs it). One JSON row per grasp goes to ``results/label_grasp_trials/`` as it is
produced, with the features the ExecutionModel's stability rules look at: the closing line's distance
from the object's centre of mass (``lever_m``), the approach's tilt from straight down, the world z of
the grasp frame's height axis (``height_axis_z``: the pads' lower edges are level at 0) and of its
closing axis (``closing_axis_z``). These trials are how the rules' thresholds were set
(``simgraspnet.scenes.ExecutionModel``; docs/neural_collapse.md). By default the script replays the
labels with the stability rules off, so the rows show what the rules remove as well as what they keep.
"""

from __future__ import annotations

import argparse
import json
import math
from pathlib import Path

import numpy as np
import torch

RULES_OFF = {"max_lever_fraction": math.inf, "max_plate_tilt_deg": 180.0, "max_closing_slope": 1.0}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scene", type=int, default=None, help="delicate suite scene (or give --pile-size)")
    parser.add_argument("--pile-size", type=int, default=None,
                        help="instead of a suite scene, a random pile of this many delicate-set objects, picked by "
                             "--seed: trials away from the benchmark's own scenes")
    parser.add_argument("--seed", type=int, required=True)
    parser.add_argument("--object", required=True, help="object name, e.g. key")
    parser.add_argument("--grasps", type=int, default=12)
    parser.add_argument("--stride", type=int, default=1)
    parser.add_argument("--after", type=int, default=0,
                        help="first run this many attempts of the default label-replay policy (the state a run reaches)")
    parser.add_argument("--label-dir", required=True)
    parser.add_argument("--set", action="append", default=[], metavar="FIELD=VALUE",
                        help="LabelReplayConfig field (default: the stability rules off)")
    parser.add_argument("--out", default="results/label_grasp_trials")
    args = parser.parse_args()
    torch.set_num_threads(1)

    from grasp_bench.envs.clutter_clear import ClutterClearEnv
    from grasp_bench.observation import Observation
    from grasp_bench.policies.labels import LabelReplayConfig, LabelReplayPolicy
    from grasp_bench.simgraspnet.scenes import grasped_object

    overrides = dict(RULES_OFF)
    for item in args.set:
        key, _, value = item.partition("=")
        overrides[key] = float(value)
    policy = LabelReplayPolicy(LabelReplayConfig(label_dir=args.label_dir, top_k=20000, **overrides))
    replay = LabelReplayPolicy(LabelReplayConfig(label_dir=args.label_dir))
    if (args.scene is None) == (args.pile_size is None):
        raise SystemExit("give exactly one of --scene (a delicate suite scene) and --pile-size (a random pile)")
    if args.pile_size is not None:
        env = ClutterClearEnv(suite="pile", object_set="delicate", pile_size=args.pile_size, privileged=True)
        reset_options, where = {}, f"pile{args.pile_size}"
    else:
        env = ClutterClearEnv(privileged=True)
        reset_options, where = {"scene": args.scene}, f"scene{args.scene}"

    def start() -> Observation:
        """The env at (scene, seed) after ``--after`` attempts of the default label replay."""
        obs, info = env.reset(seed=args.seed, options=reset_options)
        for _ in range(args.after):
            obs, _, terminated, truncated, info = env.step(replay.plan(Observation.from_gym(obs, info.get("privileged"))))
            if terminated or truncated:
                raise SystemExit(f"the episode ended within --after {args.after} attempts")
        return Observation.from_gym(obs, info.get("privileged"))

    first = start()
    names = first.privileged["object_names"]
    ids = [int(i) for i, name in names.items() if name == args.object]
    if not ids:
        raise SystemExit(f"no {args.object!r} in {where}, seed {args.seed}: {sorted(names.values())}")
    T_wo = np.asarray(first.privileged["object_poses"][ids[0]])
    import trimesh

    obj = grasped_object(trimesh.load(first.privileged["object_meshes"][ids[0]], force="mesh", process=False), T_wo)
    grasps = policy.plan(first)
    world = grasps.transformed(np.asarray(first.T_world_camera))
    rows = np.flatnonzero(grasps.object_ids == ids[0])[: args.grasps * args.stride: args.stride]

    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    path = out / f"{where}_seed{args.seed}_after{args.after}_{args.object}.jsonl"
    with open(path, "w") as fh:
        for j in rows:
            R, t = world.rotations[j], world.translations[j]
            start()
            attempt = env.step(grasps[np.array([j])])[4]["attempt"]
            row = {
                "scene": args.scene, "pile_size": args.pile_size, "seed": args.seed, "after": args.after,
                "object": args.object, "rank": int(j),
                "outcome": attempt["outcome"], "lifted": attempt.get("object_name"),
                "score": round(float(grasps.scores[j]), 4), "width_m": round(float(grasps.widths[j]), 5),
                "lever_m": round(float(np.linalg.norm(np.cross(obj.com_world - t, R[:, 1]))), 4),
                "half_length_m": round(obj.half_length_m, 4),
                "tilt_deg": round(math.degrees(math.acos(min(1.0, -R[2, 0]))), 1),
                "height_axis_z": round(float(R[2, 2]), 3), "closing_axis_z": round(float(R[2, 1]), 3),
                "centre_z_m": round(float(t[2]), 4), "rules": {k: overrides[k] for k in sorted(overrides)},
            }
            if obj.plate_normal_world is not None:  # the approach's angle to a thin plate's normal
                row["plate_normal_angle_deg"] = round(math.degrees(math.acos(min(1.0, abs(float(R[:, 0] @ obj.plate_normal_world))))), 1)
            fh.write(json.dumps(row) + "\n")
            fh.flush()
            print(json.dumps(row), flush=True)
    env.close()


if __name__ == "__main__":
    main()
