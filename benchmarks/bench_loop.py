"""Time the closed loop: wall time per attempt (arm and floating-hand modes), per episode, and for the
whole delicate suite with one analytic policy.

    python benchmarks/bench_loop.py [--policy antipodal] [--seeds 0] [--out results/bench_loop.json]

Per-attempt time is the env step (filter + IK + simulated approach/close/lift/hold + settle + the next
camera frame), without the policy; the suite time includes everything (scene builds, policy calls).
Both modes run in the same process, one after the other, so their ratio is measured side by side.
Targets (issue "The closed loop", 2-core CPU): <= 0.3 s per attempt with the arm, <= 0.15 s floating,
<= 60 s for the delicate suite with one analytic policy.
"""

from __future__ import annotations

import argparse
import json
import statistics
import tempfile
import time
from pathlib import Path

import torch

from grasp_bench.config import resolve
from grasp_bench.policies.registry import make_policy
from grasp_bench.protocol.runner import EPISODES_FILE, RunConfig, read_rows, run_suite

REPO = Path(__file__).resolve().parents[1]


def summarise(rows: list[dict], wall_s: float) -> dict:
    attempts = [r for r in rows if r["kind"] == "attempt"]
    episodes = [r for r in rows if r["kind"] == "episode"]
    step = [r["timing"]["step_s"] for r in attempts]
    plan = [r["timing"]["plan_s"] for r in attempts]
    return {
        "attempts": len(attempts),
        "episodes": len(episodes),
        "step_s_median": round(statistics.median(step), 4),
        "step_s_mean": round(statistics.fmean(step), 4),
        "plan_s_median": round(statistics.median(plan), 4),
        "episode_s_mean": round(wall_s / max(len(episodes), 1), 3),
        "suite_wall_s": round(wall_s, 2),
        "success_rate": sum(r["outcome"] == "success" for r in attempts) / max(len(attempts), 1),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--policy", default="antipodal")
    parser.add_argument("--seeds", type=int, nargs="+", default=[0])
    parser.add_argument("--out", default=str(REPO / "results" / "bench_loop.json"))
    args = parser.parse_args()
    torch.set_num_threads(1)  # pytorch-kinematics IK is 5-15x faster single-threaded on 2 cores
    result = {"benchmark": "bench_loop", "command": "python benchmarks/bench_loop.py", "policy": args.policy,
              "seeds": args.seeds, "modes": {}}
    for mode in ("arm", "floating"):
        policy = make_policy(args.policy)
        with tempfile.TemporaryDirectory() as tmp:
            t = time.perf_counter()
            bench = resolve(executor_mode=mode)
            run_suite(policy, RunConfig(policy=args.policy, seeds=tuple(args.seeds), bench=bench), Path(tmp))
            wall = time.perf_counter() - t
            rows = read_rows(Path(tmp) / EPISODES_FILE)
        result["modes"][mode] = summarise(rows, wall)
        m = result["modes"][mode]
        print(f"{mode:8s}: {m['attempts']} attempts, step median {m['step_s_median']:.3f} s, plan median "
              f"{m['plan_s_median']:.3f} s, suite {m['suite_wall_s']:.1f} s, success {m['success_rate']:.2f}")
    arm, flo = result["modes"]["arm"], result["modes"]["floating"]
    result["ratio_arm_over_floating_step"] = round(arm["step_s_median"] / flo["step_s_median"], 2)
    Path(args.out).write_text(json.dumps(result, indent=2))
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
