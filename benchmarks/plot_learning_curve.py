"""A training run's learning curve: the loss parts per step and the offline grasp-head scores at checkpoints.

    python benchmarks/plot_learning_curve.py RUN_DIR

RUN_DIR holds ``losses.jsonl`` (``grasp-bench train``'s per-step rows) and ``score_step<N>.json`` files
(``grasp-bench checkpoint score CKPT --data DIR > score_step<N>.json`` for the checkpoint of step N;
``grasp-bench train --keep-epochs`` keeps one per epoch).
Writes ``RUN_DIR/learning_curve.png``: top, each loss part as a rolling mean over ``--window`` steps
(log scale); bottom, the collapse diagnostics of each scored checkpoint (view-head top-1 good, share of
decoded grasps that are label grasps, Spearman of score vs label score, object coverage, and the share of
the 50 best-scored grasps that are label grasps where the score files have it).
"""

from __future__ import annotations

import argparse
import json
import re
from pathlib import Path

import numpy as np

SCORES = ("view_top1_good", "grasp_valid", "score_spearman", "object_coverage", "top50_good")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("run_dir")
    parser.add_argument("--window", type=int, default=50, help="rolling-mean window, steps")
    args = parser.parse_args()
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    run = Path(args.run_dir)
    rows = [json.loads(line) for line in (run / "losses.jsonl").read_text().splitlines() if line.strip()]
    if not rows:
        raise SystemExit(f"{run / 'losses.jsonl'} holds no rows")
    steps = np.array([r["step"] for r in rows])
    parts = [k for k in rows[0] if k not in ("epoch", "step", "lr", "loss", "labelled_seeds", "wall_s")]
    fig, (top, bottom) = plt.subplots(2, 1, figsize=(8, 7), sharex=True)
    kernel = np.ones(args.window) / args.window
    for name in parts:
        values = np.array([r.get(name, np.nan) for r in rows], dtype=float)
        if len(values) >= args.window:
            top.plot(steps[args.window - 1:], np.convolve(values, kernel, mode="valid"), label=name)
    top.set_yscale("log")
    top.set_ylabel(f"loss part (mean of {args.window} steps)")
    top.legend(fontsize=8)
    scored = sorted((int(re.search(r"(\d+)", p.stem).group(1)), json.loads(p.read_text()))
                    for p in run.glob("score_step*.json"))
    for key in SCORES:
        if all(key in d for _, d in scored):  # older score files lack the top-50 diagnostics
            bottom.plot([s for s, _ in scored], [d[key] for _, d in scored], "o-", label=key)
    bottom.axhline(0.0, color="grey", lw=0.5)
    bottom.set_xlabel("optimiser step")
    bottom.set_ylabel("offline score (the scored views)")
    bottom.legend(fontsize=8)
    fig.suptitle(run.name)
    fig.tight_layout()
    out = run / "learning_curve.png"
    fig.savefig(out, dpi=100)
    print(out)


if __name__ == "__main__":
    main()
