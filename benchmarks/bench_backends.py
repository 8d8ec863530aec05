"""Time one grasp attempt on PyBullet and on SAPIEN, side by side in one run, in both executor modes.

    python benchmarks/bench_backends.py [--trials 40] [--out results/bench_backends.json]

The attempts are the first ``--trials`` scripted grasps of the parity study (results/backend_parity/
trials.json: PyBullet-settled delicate scenes, oracle and antipodal grasps the FR3 can reach), so both
engines run the very same grasp from the same state. Per trial and mode the two backends run back to back,
in alternating order, so both see the same machine load. An attempt is what the executor does:
``GraspExecutor.execute`` (filter, IK, approach, close, lift, hold) and ``retreat`` (home, settle); the
camera frame and the policy are the same code on both backends and are left out. World build (table,
objects, robot) is timed apart.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import sys
import time
from pathlib import Path

import numpy as np
import torch

REPO = Path(__file__).resolve().parents[1]
TRIALS = REPO / "results" / "backend_parity" / "trials.json"
BACKENDS = ("pybullet", "sapien")


def one_attempt(trial: dict, state: dict, backend: str, mode: str, description, kinematics, object_set) -> dict:
    from grasp_bench.config import BenchConfig, resolve
    from grasp_bench.grasp import GraspSet
    from grasp_bench.robot.executor import GraspExecutor
    from grasp_bench.sim.backend import make_robot, make_world

    config = resolve(BenchConfig(), backend=backend, executor_mode=mode)
    t0 = time.perf_counter()
    world = make_world(config.physics)
    try:
        for obj in state["objects"]:
            world.add_object(obj["index"], object_set.get(obj["name"]), np.asarray(obj["T_world_object"]))
        robot = make_robot(world, description, mode)
        executor = GraspExecutor(world, robot, config.executor, kinematics if mode == "arm" else None)
        t1 = time.perf_counter()
        result = executor.execute(GraspSet(np.asarray([trial["grasp"]])), np.asarray(state["T_world_camera"]))
        for index in result.removed:
            world.remove_object(index)
        executor.retreat()
        t2 = time.perf_counter()
    finally:
        world.close()
    return {"build_s": t1 - t0, "attempt_s": t2 - t1, "outcome": result.outcome.value}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--trials", type=int, default=40)
    parser.add_argument("--out", type=Path, default=REPO / "results" / "bench_backends.json")
    args = parser.parse_args()
    torch.set_num_threads(1)
    from grasp_bench.protocol.provenance import versions
    from grasp_bench.robot.description import load_fr3
    from grasp_bench.robot.kinematics import FR3Kinematics
    from grasp_bench.scene.object_set import load_object_set

    data = json.loads(TRIALS.read_text(encoding="utf-8"))
    states = {s["state"]: s for s in data["states"]}
    trials = data["trials"][: args.trials]
    description = load_fr3()
    kinematics = FR3Kinematics(description)
    object_set = load_object_set("delicate")
    rows = {mode: {b: [] for b in BACKENDS} for mode in ("arm", "floating")}
    for mode in rows:
        for backend in BACKENDS:  # warm-up: imports, URDF caches, the first IK solve
            one_attempt(trials[0], states[trials[0]["state"]], backend, mode, description, kinematics, object_set)
        for k, trial in enumerate(trials):
            order = BACKENDS if k % 2 == 0 else BACKENDS[::-1]
            for backend in order:
                rows[mode][backend].append(one_attempt(trial, states[trial["state"]], backend, mode, description,
                                                       kinematics, object_set))
        print(f"{mode}: done", file=sys.stderr, flush=True)
    summary = {"trials": len(trials), "load_average_1min": os.getloadavg()[0], "cpus": os.cpu_count(),
               "versions": {k: v for k, v in versions().items() if k in ("pybullet", "sapien", "git_commit")},
               "modes": {}}
    for mode, by_backend in rows.items():
        entry = {}
        for backend, rs in by_backend.items():
            entry[backend] = {"attempt_s_median": statistics.median(r["attempt_s"] for r in rs),
                              "attempt_s_mean": statistics.fmean(r["attempt_s"] for r in rs),
                              "build_s_median": statistics.median(r["build_s"] for r in rs),
                              "successes": sum(r["outcome"] == "success" for r in rs)}
        entry["sapien_over_pybullet_attempt"] = (entry["sapien"]["attempt_s_median"]
                                                 / entry["pybullet"]["attempt_s_median"])
        summary["modes"][mode] = entry
    summary["load_average_1min_end"] = os.getloadavg()[0]
    args.out.write_text(json.dumps(summary, indent=2, sort_keys=True) + "\n", encoding="utf-8")
    print(json.dumps(summary["modes"], indent=2))


if __name__ == "__main__":
    main()
