"""Time recording against none: the per-attempt cost of ``--record rerun`` and ``--record video``.

    python benchmarks/bench_recording.py [--scenes 0 1] [--seeds 0] [--max-attempts 3] [--rounds 2]
                                         [--out results/bench_recording.json]

Each mode (off, rerun, video) plays the same episodes with the same in-process antipodal policy, each
on its own env made once (as ``evaluate`` makes one per run); the modes alternate within every round,
so all three see the same load on a shared machine. An episode's time runs from its reset to its last
row (reset, policy calls, attempts, the recorder's hooks and its file), divided by its attempts. The
rows of every mode are checked equal (timings aside): a recording that changed an outcome would be a
bug, not a cost. File sizes are per attempt.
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

REPO = Path(__file__).resolve().parents[1]
MODES = {"off": [], "rerun": ["rerun"], "video": ["video"]}


def _episode(env, policy, config, scene: int, seed: int, recorder) -> tuple[float, list[dict]]:
    from grasp_bench.protocol.runner import run_episode

    t = time.perf_counter()
    rows = list(run_episode(env, policy, config, scene, seed, recorder))
    return time.perf_counter() - t, [r for r in rows if r["kind"] == "attempt"]


def measure(scenes: list[int], seeds: list[int], max_attempts: int, rounds: int) -> dict:
    """Per-attempt seconds of each mode, side by side (see the module doc)."""
    import torch

    from grasp_bench.config import BenchConfig, with_overrides
    from grasp_bench.policies.registry import make_policy
    from grasp_bench.protocol.runner import RunConfig, make_env
    from grasp_bench.recording.recorder import make_recorder

    torch.set_num_threads(1)
    bench = with_overrides(BenchConfig(), {"protocol.max_attempts": max_attempts})
    config = RunConfig(policy="antipodal", seeds=tuple(seeds), scenes=tuple(scenes), bench=bench)
    policy = make_policy("antipodal")
    folder = Path(tempfile.mkdtemp(prefix="bench_recording_"))
    recorders = {mode: make_recorder(kinds, folder / mode) for mode, kinds in MODES.items()}
    envs = {mode: make_env(config, render_mode=None if r is None else r.render_mode) for mode, r in recorders.items()}
    seconds = {mode: [] for mode in MODES}
    attempts = {mode: 0 for mode in MODES}
    rows_of: dict[str, list[dict]] = {}
    try:
        for _ in range(rounds):
            for mode in MODES:
                rows_now = []
                for scene in scenes:
                    for seed in seeds:
                        wall, rows = _episode(envs[mode], policy, config, scene, seed, recorders[mode])
                        seconds[mode].append(wall / len(rows))
                        attempts[mode] += len(rows)
                        rows_now += [{k: v for k, v in r.items() if k != "timing"} for r in rows]
                if rows_of.setdefault(mode, rows_now) != rows_now or rows_now != rows_of["off"]:
                    raise RuntimeError(f"recording mode {mode} changed the rows")
    finally:
        for env in envs.values():
            env.close()
    off = statistics.median(seconds["off"])
    result = {}
    for mode in MODES:
        per_attempt = statistics.median(seconds[mode])
        files = [p for p in (folder / mode).rglob("*") if p.is_file()]
        result[mode] = {
            "episodes_timed": len(seconds[mode]),
            "attempts_timed": attempts[mode],
            "per_attempt_s_median": round(per_attempt, 3),
            "per_attempt_s_min": round(min(seconds[mode]), 3),
            "overhead_s_per_attempt": round(per_attempt - off, 3),
            "ratio_to_off": round(per_attempt / off, 3),
            "file_bytes_per_attempt": round(sum(p.stat().st_size for p in files) / max(1, attempts[mode] / rounds)),
        }
    return result


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenes", type=int, nargs="+", default=[0, 1])
    parser.add_argument("--seeds", type=int, nargs="+", default=[0])
    parser.add_argument("--max-attempts", type=int, default=3)
    parser.add_argument("--rounds", type=int, default=2)
    parser.add_argument("--out", default=str(REPO / "results" / "bench_recording.json"))
    args = parser.parse_args()
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    load_before = os.getloadavg()[0]
    t = time.perf_counter()
    modes = measure(args.scenes, args.seeds, args.max_attempts, args.rounds)
    commit = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=REPO, capture_output=True, text=True).stdout.strip()
    report = {
        "command": "python benchmarks/bench_recording.py " + " ".join(sys.argv[1:]),
        "commit": commit,
        "policy": "antipodal",
        "scenes": args.scenes, "seeds": args.seeds, "max_attempts": args.max_attempts, "rounds": args.rounds,
        "what": "seconds per attempt from reset to the episode's last row (policy, physics, recorder hooks, "
                "files), median over episodes; modes alternate within each round on one machine",
        "modes": modes,
        "machine": {"cpus": os.cpu_count(), "load_1min_before": round(load_before, 2),
                    "load_1min_after": round(os.getloadavg()[0], 2)},
        "wall_s": round(time.perf_counter() - t, 1),
    }
    Path(args.out).write_text(json.dumps(report, indent=2) + "\n")
    print(json.dumps(report, indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
