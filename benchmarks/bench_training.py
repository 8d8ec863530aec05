"""Training throughput of one model on 1 and on N CPU processes (data-parallel, gloo), side by side.

    python benchmarks/bench_training.py --data DIR [--model gsnet] [--steps 6] [--batch-size 4] [--processes 2]

Each configuration first runs one warm-up step (allocations, first spconv plans), then ``--steps`` timed
optimiser steps of ``--batch-size`` views; the ratio of the two steady-state views-per-second figures
(timed between the first and last step of each run, from the log rows' ``wall_s``; the whole call, with
process start-up and the final save, is ``run_seconds_*``) is the scaling of one model over the
processes. Run it on an otherwise idle machine: both figures come from the same run, but a busy
neighbour slows the multi-process one most. Writes results/bench_training.json.
"""

from __future__ import annotations

import argparse
import json
import platform
import tempfile
import time
from pathlib import Path

import torch


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--data", required=True, help="a `grasp-bench dataset make` folder")
    ap.add_argument("--model", default="gsnet", choices=("gsnet", "economicgrasp", "finegrasp"))
    ap.add_argument("--steps", type=int, default=6)
    ap.add_argument("--batch-size", type=int, default=4)
    ap.add_argument("--processes", type=int, default=2)
    ap.add_argument("--num-points", type=int, default=15000)
    ap.add_argument("--num-seeds", type=int, default=256)
    ap.add_argument("--out", default="results/bench_training.json")
    args = ap.parse_args()

    from grasp_bench.simgraspnet.train import TrainConfig, log_path, train

    tmp = Path(tempfile.mkdtemp(prefix="bench_training_"))
    cfg = TrainConfig(model=args.model, steps=args.steps + 1, batch_size=args.batch_size,
                      num_points=args.num_points, num_seeds=args.num_seeds, lr=1e-4)
    results = {"model": args.model, "batch_size": args.batch_size, "steps": args.steps,
               "num_points": args.num_points, "num_seeds": args.num_seeds}
    for procs in (1, args.processes):
        ckpt = tmp / f"p{procs}.tar"
        train(args.data, ckpt, cfg, max_steps=1, processes=procs)  # warm-up, saved for the resume below
        t = time.perf_counter()
        s = train(args.data, ckpt, cfg, resume=True, processes=procs)
        seconds = time.perf_counter() - t  # includes process start-up and the final save
        # Steady state, from the rows' clocks: step 1 of the resumed run to its last, so start-up (spawn,
        # imports, gloo) and the save do not count; what a long run sees per step.
        rows = [json.loads(line) for line in log_path(ckpt).read_text().splitlines()][-s["steps"]:]
        steady = (rows[-1]["wall_s"] - rows[0]["wall_s"]) / max(len(rows) - 1, 1)
        results[f"seconds_per_step_{procs}_processes"] = steady
        results[f"views_per_s_{procs}_processes"] = args.batch_size / steady
        results[f"run_seconds_{procs}_processes"] = seconds  # the whole call, start-up included
    results["scaling"] = results[f"views_per_s_{args.processes}_processes"] / results["views_per_s_1_processes"]
    results["machine"] = {"cpu_count": torch.get_num_threads(), "platform": platform.platform()}
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(json.dumps(results, indent=2))
    print(json.dumps(results, indent=2))


if __name__ == "__main__":
    main()
