"""Time the closed loop: each grasp attempt against its physics floor (arm and floating-hand modes), and
the whole delicate suite for one policy, this tree against an earlier commit in the same window.

    python benchmarks/bench_loop.py [--policy antipodal] [--seeds 0] [--before REV] [--rounds 2]
                                    [--out results/bench_loop.json]

Per attempt: the executor's wall time (filter + IK + simulated approach/close/lift/hold, then the
retreat and settle), without the policy and the camera. Its physics floor is the time spent inside
``stepSimulation`` for those very steps (the same bodies, contacts and step count), timed call by call
in the same run, so ``attempt / floor`` is the overhead of everything else, and the time inside
``FR3Kinematics.ik`` is reported as a share of the attempt and of that overhead. Issue 15's targets:
<= 1.3x the floor with the arm, <= 1.2x floating.
Suite: ``grasp-bench evaluate`` as a user runs it (a fresh process: imports, scene builds, the policy's
worker, every camera frame), alternating a checkout of ``--before`` (``git archive``) and this tree,
``--rounds`` times each, so both see the same machine load. Issue 15's target: the delicate suite for
antipodal (5 scenes, seed 0) at least 2x faster than 24.5 s.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import torch

REPO = Path(__file__).resolve().parents[1]
BEFORE = "5ce0521"
"""The last commit before issue 15's speed work."""


def attempt_floor(policy_name: str, seeds: tuple[int, ...], mode: str) -> dict:
    """Run the suite in this process, timing each attempt and the stepSimulation calls inside it."""
    from grasp_bench.config import resolve
    from grasp_bench.policies.registry import make_policy
    from grasp_bench.protocol.runner import RunConfig, run_suite
    from grasp_bench.robot.executor import GraspExecutor
    from grasp_bench.robot.kinematics import FR3Kinematics
    from grasp_bench.sim.pybullet_world import PyBulletWorld

    state = {"inside": False, "physics_s": 0.0, "steps": 0, "ik_s": 0.0}
    attempts: list[dict] = []
    step, execute, retreat = PyBulletWorld.step, GraspExecutor.execute, GraspExecutor.retreat
    ik = FR3Kinematics.ik

    def timed_ik(self, *args, **kwargs):
        t = time.perf_counter()
        try:
            return ik(self, *args, **kwargs)
        finally:
            state["ik_s"] += time.perf_counter() - t

    def timed_step(self, n: int = 1) -> None:
        if not state["inside"]:
            return step(self, n)
        clock, simulate = time.perf_counter, self.client.stepSimulation
        for _ in range(n):
            t = clock()
            simulate()
            state["physics_s"] += clock() - t
        state["steps"] += n

    def timed(method, last: bool):
        def wrapper(self, *args, **kwargs):
            if not last:
                state.update(inside=True, physics_s=0.0, steps=0, ik_s=0.0, t0=time.perf_counter())
            try:
                return method(self, *args, **kwargs)
            finally:
                if last and state["inside"]:
                    attempts.append({"wall_s": time.perf_counter() - state["t0"], "physics_s": state["physics_s"],
                                     "steps": state["steps"], "ik_s": state["ik_s"]})
                    state["inside"] = False
        return wrapper

    PyBulletWorld.step = timed_step
    GraspExecutor.execute = timed(execute, last=False)
    GraspExecutor.retreat = timed(retreat, last=True)
    FR3Kinematics.ik = timed_ik
    try:
        with tempfile.TemporaryDirectory() as tmp:
            run_suite(make_policy(policy_name), RunConfig(policy=policy_name, seeds=seeds,
                                                          bench=resolve(executor_mode=mode)), Path(tmp))
    finally:
        PyBulletWorld.step, GraspExecutor.execute, GraspExecutor.retreat = step, execute, retreat
        FR3Kinematics.ik = ik
    moved = [a for a in attempts if a["steps"] > 0]  # "no grasp" attempts never simulate
    wall = sum(a["wall_s"] for a in moved)
    physics = sum(a["physics_s"] for a in moved)
    ik_s = sum(a["ik_s"] for a in moved)
    # Shares of the same attempts' wall time, which a loaded machine moves far less than seconds.
    return {"attempts": len(moved), "attempt_s_mean": round(wall / len(moved), 4),
            "floor_s_mean": round(physics / len(moved), 4), "steps_mean": round(statistics.fmean(a["steps"] for a in moved), 1),
            "ratio_to_floor": round(wall / physics, 3),
            "ratio_to_floor_median": round(statistics.median(a["wall_s"] / a["physics_s"] for a in moved), 3),
            "ik_s_mean": round(ik_s / len(moved), 4), "ik_share_of_attempt": round(ik_s / wall, 3),
            "ik_share_of_overhead": round(ik_s / (wall - physics), 3)}


def suite_time(tree: Path, policy: str, seeds: list[int]) -> float:
    """Wall time of one `grasp-bench evaluate` of the delicate suite, run from ``tree``."""
    with tempfile.TemporaryDirectory() as tmp:
        env = {**os.environ, "PYTHONPATH": str(tree)}
        t = time.perf_counter()
        subprocess.run([sys.executable, "-m", "grasp_bench.cli", "evaluate", "--policy", policy, "--seeds",
                        *map(str, seeds), "--quiet", "--out", str(Path(tmp) / "run")],
                       cwd=tree, env=env, check=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        return time.perf_counter() - t


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--policy", default="antipodal")
    parser.add_argument("--seeds", type=int, nargs="+", default=[0])
    parser.add_argument("--before", default=BEFORE, help="the commit to time the suite against (git archive)")
    parser.add_argument("--after", default=None, help="time this commit instead of the working tree")
    parser.add_argument("--rounds", type=int, default=2, help="suite runs of each tree, alternating")
    parser.add_argument("--out", default=str(REPO / "results" / "bench_loop.json"))
    args = parser.parse_args()
    torch.set_num_threads(1)  # as the CLI does: pytorch-kinematics IK is 5-15x faster single-threaded
    result = {"benchmark": "bench_loop", "command": "python benchmarks/bench_loop.py " + " ".join(sys.argv[1:]),
              "policy": args.policy, "seeds": args.seeds, "modes": {}}
    for mode in ("arm", "floating"):
        m = result["modes"][mode] = attempt_floor(args.policy, tuple(args.seeds), mode)
        print(f"{mode:8s}: {m['attempts']} attempts, {m['attempt_s_mean']:.3f} s each vs a {m['floor_s_mean']:.3f} s "
              f"physics floor ({m['steps_mean']:.0f} steps): {m['ratio_to_floor']:.2f}x; IK "
              f"{100 * m['ik_share_of_attempt']:.0f} % of the attempt, {100 * m['ik_share_of_overhead']:.0f} % of the "
              "time outside physics")
    with tempfile.TemporaryDirectory() as tmp:
        before = Path(tmp) / "before"
        before.mkdir()
        archive = subprocess.run(["git", "archive", args.before], cwd=REPO, check=True, capture_output=True).stdout
        subprocess.run(["tar", "-x", "-C", str(before)], input=archive, check=True)
        now = REPO
        if args.after is not None:
            now = Path(tmp) / "after"
            now.mkdir()
            archive = subprocess.run(["git", "archive", args.after], cwd=REPO, check=True, capture_output=True).stdout
            subprocess.run(["tar", "-x", "-C", str(now)], input=archive, check=True)
        times: dict[str, list[float]] = {"before": [], "now": []}
        for _ in range(args.rounds):
            times["before"].append(suite_time(before, args.policy, args.seeds))
            times["now"].append(suite_time(now, args.policy, args.seeds))
    before_s, now_s = statistics.median(times["before"]), statistics.median(times["now"])
    subject = lambda rev: subprocess.run(["git", "log", "-1", "--format=%h %s", rev], cwd=REPO, capture_output=True,
                                         text=True).stdout.strip()
    result["suite"] = {"before": subject(args.before), "after": subject(args.after) if args.after else "working tree", "before_s": [round(t, 2) for t in times["before"]],
                       "now_s": [round(t, 2) for t in times["now"]], "speedup_median": round(before_s / now_s, 2)}
    print(f"suite ({args.policy}, seeds {args.seeds}): {before_s:.1f} s at {args.before}, {now_s:.1f} s now: "
          f"{before_s / now_s:.2f}x")
    print(f"  each run (s): before {result['suite']['before_s']}, now {result['suite']['now_s']}")
    Path(args.out).write_text(json.dumps(result, indent=2) + "\n")
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
