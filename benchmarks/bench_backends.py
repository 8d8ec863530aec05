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
sys.path.insert(0, str(REPO / "benchmarks"))
from backend_parity import attempt_world  # noqa: E402  (the parity study's world from a stored state)

TRIALS = REPO / "results" / "backend_parity" / "trials.json"
BACKENDS = ("pybullet", "sapien")


def one_attempt(trial: dict, state: dict, backend: str, mode: str, description, kinematics) -> dict:
    from grasp_bench.grasp import GraspSet

    t0 = time.perf_counter()
    world, executor = attempt_world(state, backend, mode, description, kinematics)
    try:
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
    load_start = os.getloadavg()[0]
    from grasp_bench.protocol.provenance import versions
    from grasp_bench.robot.description import load_fr3
    from grasp_bench.robot.kinematics import FR3Kinematics
    data = json.loads(TRIALS.read_text(encoding="utf-8"))
    states = {s["state"]: s for s in data["states"]}
    trials = data["trials"][: args.trials]
    description = load_fr3()
    kinematics = FR3Kinematics(description)
    rows = {mode: {b: [] for b in BACKENDS} for mode in ("arm", "floating")}
    for mode in rows:
        for backend in BACKENDS:  # warm-up: imports, URDF caches, the first IK solve
            one_attempt(trials[0], states[trials[0]["state"]], backend, mode, description, kinematics)
        for k, trial in enumerate(trials):
            order = BACKENDS if k % 2 == 0 else BACKENDS[::-1]
            for backend in order:
                rows[mode][backend].append(one_attempt(trial, states[trial["state"]], backend, mode, description,
                                                       kinematics))
        print(f"{mode}: done", file=sys.stderr, flush=True)
    summary = {"trials": len(trials), "load_average_1min": load_start, "cpus": os.cpu_count(),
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
