"""The delicate suite with the settled-scene cache cold (empty) and warm, side by side.

    python benchmarks/bench_scene_cache.py [--policy antipodal] [--seeds 0] [--rounds 2]
                                           [--out results/bench_scene_cache.json]

Each round runs the suite (every scene x ``--seeds``) twice through ``run_suite``, as ``grasp-bench
evaluate`` does (the policy in its own worker process): first with an empty cache folder (every
``reset`` settles and writes its scene), then with the folder that run filled (every ``reset`` loads).
Wall time is from the call to the summary; ``sim_cpu_s`` is this process's CPU time, where the
simulation runs (the policy's CPU is in its worker), so it is the figure that other jobs on a shared
machine disturb least. Rounds alternate cold and warm and each mode keeps its fastest run. Every run's
rows are checked against the committed ``results/delicate/<policy>/episodes.jsonl`` for the same seeds
(every field the committed rows have, timings aside): the cache must not move a row.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]


def _rows(path: Path, seeds: set[int]) -> list[dict]:
    from grasp_bench.protocol.runner import read_rows

    return [{k: v for k, v in r.items() if k != "timing"} for r in read_rows(path) if r["seed"] in seeds]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--policy", default="antipodal")
    parser.add_argument("--seeds", type=int, nargs="+", default=[0])
    parser.add_argument("--rounds", type=int, default=2)
    parser.add_argument("--out", default=str(REPO / "results" / "bench_scene_cache.json"))
    args = parser.parse_args()
    for var in ("OMP_NUM_THREADS", "MKL_NUM_THREADS"):  # as the CLI: one thread per process
        os.environ.setdefault(var, "1")
    from grasp_bench.config import resolve
    from grasp_bench.protocol.runner import EPISODES_FILE, RunConfig, run_suite
    from grasp_bench.protocol.worker import PolicySpec
    from grasp_bench.scene.cache import CACHE_ENV_VAR

    reference_path = REPO / "results" / "delicate" / args.policy / EPISODES_FILE
    reference = _rows(reference_path, set(args.seeds))
    if not reference:
        sys.exit(f"{reference_path} holds no rows of seeds {args.seeds}: pick seeds it has")
    config = RunConfig(policy=args.policy, seeds=tuple(args.seeds), bench=resolve())
    load_before = os.getloadavg()
    best: dict[str, dict] = {}
    previous = os.environ.get(CACHE_ENV_VAR)
    try:
        for round_ in range(args.rounds):
            with tempfile.TemporaryDirectory() as tmp:
                os.environ[CACHE_ENV_VAR] = str(Path(tmp) / "cache")
                for mode in ("cold", "warm"):
                    out = Path(tmp) / mode
                    cpu, t = time.process_time(), time.perf_counter()
                    run_suite(PolicySpec(args.policy), config, out)
                    wall, cpu = time.perf_counter() - t, time.process_time() - cpu
                    # the committed rows' fields only: rows may since carry more (issue 16's attempt records)
                    written = _rows(out / EPISODES_FILE, set(args.seeds))
                    rows = [{k: r.get(k) for k in ref} for r, ref in zip(written, reference)] + written[len(reference):]
                    if rows != reference:
                        first = next((i for i, (a, b) in enumerate(zip(rows, reference)) if a != b), len(reference))
                        sys.exit(f"the {mode} run (round {round_}) wrote other rows than {reference_path}, from row "
                                 f"{first} ({len(rows)} rows, {len(reference)} committed): the cache must not move a row")
                    files = len(list((Path(tmp) / "cache" / "settled-scenes").glob("*.npz")))
                    point = {"wall_s": round(wall, 2), "sim_cpu_s": round(cpu, 2),
                             "attempts": sum(r["kind"] == "attempt" for r in rows),
                             "episodes": sum(r["kind"] == "episode" for r in rows), "cache_files": files}
                    print(f"round {round_} {mode}: {wall:.1f} s wall, {cpu:.1f} s simulation CPU, "
                          f"{point['attempts']} attempts, rows identical to {reference_path.relative_to(REPO)}")
                    if mode not in best or wall < best[mode]["wall_s"]:
                        best[mode] = point
    finally:
        if previous is None:
            os.environ.pop(CACHE_ENV_VAR, None)
        else:
            os.environ[CACHE_ENV_VAR] = previous
    cold, warm = best["cold"], best["warm"]
    result = {
        "benchmark": "bench_scene_cache",
        "command": "python benchmarks/bench_scene_cache.py " + " ".join(sys.argv[1:]),
        "policy": args.policy, "seeds": args.seeds, "rounds": args.rounds, "cpu_count": os.cpu_count(),
        # a load above the core count means other jobs shared the cores: compare sim_cpu_s then
        "load_average_1min": {"before": round(load_before[0], 2), "after": round(os.getloadavg()[0], 2)},
        "rows_identical_to": str(reference_path.relative_to(REPO)),
        "cold": cold, "warm": warm,
        "saved_wall_s": round(cold["wall_s"] - warm["wall_s"], 2),
        "saved_sim_cpu_s": round(cold["sim_cpu_s"] - warm["sim_cpu_s"], 2),
        "warm_over_cold_sim_cpu": round(warm["sim_cpu_s"] / cold["sim_cpu_s"], 3),
    }
    print(f"cold {cold['wall_s']} s / warm {warm['wall_s']} s wall; simulation CPU cold {cold['sim_cpu_s']} s, "
          f"warm {warm['sim_cpu_s']} s ({result['warm_over_cold_sim_cpu']:.2f}x)")
    Path(args.out).write_text(json.dumps(result, indent=2) + "\n")
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
