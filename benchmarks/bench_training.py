"""Training throughput of one model on 1 and on N CPU processes (data-parallel, gloo), side by side.

    python benchmarks/bench_training.py --data DIR [--model gsnet] [--steps 6] [--batch-size 4] [--processes 2]

Each configuration first runs one warm-up step (allocations, first spconv plans), then ``--steps`` timed
optimiser steps of ``--batch-size`` views; the ratio of the two views-per-second figures is the scaling
of one model over the processes. Run it on an otherwise idle machine: both figures come from the same
run, but a busy neighbour slows the multi-process one most. Writes results/bench_training.json.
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

    from grasp_bench.simgraspnet.train import TrainConfig, train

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
        results[f"views_per_s_{procs}_processes"] = s["steps"] * args.batch_size / seconds
        results[f"seconds_per_step_{procs}_processes"] = seconds / max(s["steps"], 1)
    results["scaling"] = results[f"views_per_s_{args.processes}_processes"] / results["views_per_s_1_processes"]
    results["machine"] = {"cpu_count": torch.get_num_threads(), "platform": platform.platform()}
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(json.dumps(results, indent=2))
    print(json.dumps(results, indent=2))


if __name__ == "__main__":
    main()
