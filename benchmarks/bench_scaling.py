"""Attempts per second against the number of local worker processes (``evaluate --jobs N``).

    python benchmarks/bench_scaling.py [--workers 1 2 ...] [--policy antipodal] [--seeds 0 1 ...]
                                       [--rounds 1] [--scene-cache warm|off] [--out results/bench_scaling.json]

Each point is one full ``run_suite_jobs`` of the delicate suite (every scene x ``--seeds``) with that
many workers, timed from the call to the summary: worker start-up (imports, the policy's own worker)
included, as a user sees it. Efficiency is the speed-up over one worker divided by the workers. The
defaults fit the machine the script runs on, so it measures a bigger one unchanged: workers 1, 2, 4, ...
up to the core count (and the core count itself), and enough seeds that the largest count gets at least
two episodes per worker (5 scenes a seed; on 2 cores: workers 1 2, seeds 0 1). Settled scenes come from a
private cache warmed before the first timed run (``--scene-cache warm``), so every point does the same
work; ``--scene-cache off`` settles in every reset, as before the cache. ``--rounds`` repeats the sweep,
alternating the worker counts, and keeps each count's fastest run. The rows of every run are checked
against the first (timings aside): a parallel run must write the serial run's rows.
Issue 15's target on the 2-core machine: ~1.8x with 2 workers.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]


SCENES_PER_SEED = 5
"""Episodes one seed of the delicate suite plays."""


def default_workers(cores: int) -> list[int]:
    """1, 2, 4, ... up to ``cores``, and ``cores`` itself: the points of a scaling curve on this machine."""
    counts = [1]
    while counts[-1] * 2 <= cores:
        counts.append(counts[-1] * 2)
    return counts if counts[-1] == cores else [*counts, cores]


def warm_scene_cache(config) -> None:
    """Settle every (scene, seed) of ``config`` once into the cache that GRASP_BENCH_CACHE names, by the
    env's own reset, so no timed run pays for a settle the others skip."""
    from grasp_bench.protocol.runner import _suite_scenes, make_env
    from grasp_bench.seeding import env_reset_seed

    env = make_env(config)
    try:
        for scene in _suite_scenes(config):
            for seed in config.seeds:
                env.reset(seed=env_reset_seed(config.suite, scene, seed), options={"scene": scene})
    finally:
        env.close()


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--workers", type=int, nargs="+", default=None,
                        help="worker counts (default: 1, 2, 4, ... up to the core count, and the core count)")
    parser.add_argument("--policy", default="antipodal")
    parser.add_argument("--seeds", type=int, nargs="+", default=None,
                        help="evaluation seeds (default: enough for two episodes per worker of the largest count)")
    parser.add_argument("--rounds", type=int, default=1)
    parser.add_argument("--scene-cache", choices=("warm", "off"), default="warm")
    parser.add_argument("--out", default=str(REPO / "results" / "bench_scaling.json"))
    args = parser.parse_args()
    for var in ("OMP_NUM_THREADS", "MKL_NUM_THREADS"):  # as the CLI: one thread per process
        os.environ.setdefault(var, "1")
    from grasp_bench.config import resolve
    from grasp_bench.protocol.jobs import run_suite_jobs
    from grasp_bench.protocol.runner import EPISODES_FILE, RunConfig, read_rows
    from grasp_bench.protocol.worker import PolicySpec
    from grasp_bench.scene.cache import CACHE_ENV_VAR

    args.workers = args.workers or default_workers(os.cpu_count() or 1)
    args.seeds = args.seeds or list(range(max(2, -(-2 * max(args.workers) // SCENES_PER_SEED))))
    config = RunConfig(policy=args.policy, seeds=tuple(args.seeds), bench=resolve())
    cache = tempfile.TemporaryDirectory()
    os.environ[CACHE_ENV_VAR] = cache.name if args.scene_cache == "warm" else "off"  # the workers inherit it
    if args.scene_cache == "warm":
        warm_scene_cache(config)
    load_before = os.getloadavg()
    best: dict[int, dict] = {}
    reference = None
    for _ in range(args.rounds):
        for workers in args.workers:
            with tempfile.TemporaryDirectory() as tmp:
                cpu0 = resource.getrusage(resource.RUSAGE_CHILDREN)
                t = time.perf_counter()
                run_suite_jobs(PolicySpec(args.policy), config, Path(tmp) / "run", workers)
                wall = time.perf_counter() - t
                cpu1 = resource.getrusage(resource.RUSAGE_CHILDREN)  # the workers and their policy workers
                cpu = (cpu1.ru_utime - cpu0.ru_utime) + (cpu1.ru_stime - cpu0.ru_stime)
                rows = [{k: v for k, v in r.items() if k != "timing"} for r in read_rows(Path(tmp) / "run" / EPISODES_FILE)]
            reference = rows if reference is None else reference
            if rows != reference:
                sys.exit(f"{workers} workers wrote other rows than the first run: a parallel run must not move rows")
            attempts = sum(r["kind"] == "attempt" for r in rows)
            point = {"workers": workers, "wall_s": round(wall, 2), "attempts": attempts,
                     "attempts_per_s": round(attempts / wall, 3), "cpu_s": round(cpu, 1),
                     # cores the run got on average: near the worker count, the machine gave each worker a
                     # core; well below, other jobs took them and the speed-up measures the machine
                     "cores_used": round(cpu / wall, 2)}
            if workers not in best or wall < best[workers]["wall_s"]:
                best[workers] = point
            print(f"{workers:3d} workers: {attempts} attempts in {wall:.1f} s, {attempts / wall:.2f} attempts/s, "
                  f"{cpu / wall:.2f} cores used")
    base = best[min(best)]
    points = []
    for workers in sorted(best):
        p = best[workers]
        speedup = p["attempts_per_s"] / base["attempts_per_s"]
        points.append({**p, "speedup": round(speedup, 2),
                       "efficiency": round(speedup / (workers / base["workers"]), 2)})
    cache.cleanup()
    result = {"benchmark": "bench_scaling", "command": "python benchmarks/bench_scaling.py " + " ".join(sys.argv[1:]),
              "policy": args.policy, "seeds": args.seeds, "cpu_count": os.cpu_count(), "scene_cache": args.scene_cache,
              # other jobs on the machine take cores from the workers: a load above the core count
              # before the sweep means the speed-up measures the machine, not the code
              "load_average_1min": {"before": round(load_before[0], 2), "after": round(os.getloadavg()[0], 2)},
              "points": points}
    for p in points:
        print(f"{p['workers']:3d} workers: {p['attempts_per_s']:.2f} attempts/s, {p['speedup']:.2f}x, "
              f"efficiency {p['efficiency']:.2f}")
    Path(args.out).write_text(json.dumps(result, indent=2) + "\n")
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
