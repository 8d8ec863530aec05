"""What running the policy in a worker process (the --plan-timeout boundary) costs per plan() call.

    python benchmarks/bench_plan_worker.py [--repeats 10] [--out results/bench_plan_worker.json]

One observation of delicate scene 0 (seed 0, `fast` noise, the default camera) is planned on
`repeats` times by each policy, alternating the same policy in this process and in a PolicyWorker
(both reset to the same seed before each call, so they do the same work), so a busy shared machine
slows both alike. Also timed: starting the worker (spawn + building the policy) and its first call,
which imports what the policy imports lazily.
"""

from __future__ import annotations

import argparse
import json
import platform
import statistics
import time
from pathlib import Path

from grasp_bench.observation import Observation
from grasp_bench.policies.registry import make_policy
from grasp_bench.protocol.runner import RunConfig, make_env
from grasp_bench.protocol.worker import PolicySpec, PolicyWorker


def _timed(call) -> float:
    t0 = time.perf_counter()
    call()
    return time.perf_counter() - t0


def bench(policy_name: str, observation: Observation, repeats: int) -> dict:
    local = make_policy(policy_name, {})
    t0 = time.perf_counter()
    worker = PolicyWorker(PolicySpec(policy_name), timeout_s=120, name=policy_name)
    start_s = time.perf_counter() - t0
    try:
        worker.reset(0)
        first_s = _timed(lambda: worker.plan(observation))
        local.reset(0)
        local.plan(observation)  # warm: the same lazy imports, in this process
        in_process, in_worker = [], []
        for _ in range(repeats):
            local.reset(0)
            in_process.append(_timed(lambda: local.plan(observation)))
            worker.reset(0)
            in_worker.append(_timed(lambda: worker.plan(observation)))
    finally:
        worker.close()
    median_local, median_worker = statistics.median(in_process), statistics.median(in_worker)
    return {"worker_start_s": round(start_s, 3), "worker_first_plan_s": round(first_s, 4),
            "plan_s_in_process_median": round(median_local, 4), "plan_s_in_worker_median": round(median_worker, 4),
            "overhead_s_median": round(median_worker - median_local, 4),
            "overhead_pct": round(100 * (median_worker - median_local) / median_local, 1),
            "plan_s_in_process": [round(t, 4) for t in in_process], "plan_s_in_worker": [round(t, 4) for t in in_worker]}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=10)
    parser.add_argument("--policies", nargs="+", default=["random", "antipodal"])
    parser.add_argument("--out", default="results/bench_plan_worker.json")
    args = parser.parse_args()
    env = make_env(RunConfig(policy="bench"))
    obs, info = env.reset(seed=0, options={"scene": 0})
    observation = Observation.from_gym(obs)
    env.close()
    report = {"machine": platform.processor() or platform.machine(), "repeats": args.repeats,
              "observation": {"depth": list(observation.depth.shape), "rgb": list(observation.rgb.shape)},
              "policies": {name: bench(name, observation, args.repeats) for name in args.policies}}
    Path(args.out).write_text(json.dumps(report, indent=2) + "\n")
    print(json.dumps({name: {k: v for k, v in r.items() if not isinstance(v, list)}
                      for name, r in report["policies"].items()}, indent=2))


if __name__ == "__main__":
    main()
