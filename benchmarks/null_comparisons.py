"""How often `grasp-bench compare` calls a difference between runs that differ by nothing that matters.

Give it result folders of one policy on one suite and seeds whose only difference is a physically
negligible setting (e.g. ``--set executor.open_margin_m=0.02001`` against ``0.02``, a 10 um wider jaw
opening). Every pair is compared with the same paired bootstrap as ``compare`` (``--vary`` names the
setting that differs); under such a null a 95 % interval should give a verdict about 5 % of the time.
Prints, and keeps with --out, each run's rates and each pair's differences and verdicts.

    python benchmarks/null_comparisons.py RUN_A RUN_B RUN_C ... --vary executor.open_margin_m \\
        --out results/cpu_kernels/command_grids/null_margin/null_comparisons.json
"""
from __future__ import annotations

import argparse
import itertools
from pathlib import Path

import numpy as np

from _json_report import emit

from grasp_bench.protocol.compare import METRICS as ALL_METRICS
from grasp_bench.protocol.compare import NO_DIFFERENCE, compare_results, load_result

METRICS = ("success_rate", "completion_rate")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("runs", type=Path, nargs="+")
    parser.add_argument("--vary", action="append", default=[], help="the setting the runs differ in (repeatable)")
    parser.add_argument("--out", type=Path, default=None)
    args = parser.parse_args()
    if len(args.runs) < 2:
        raise SystemExit("give at least two result folders")
    rates = {}
    for run in args.runs:
        num, den = load_result(run).counts.totals()
        rates[str(run)] = {m: float(num[ALL_METRICS.index(m)] / den[ALL_METRICS.index(m)]) for m in METRICS}
    pairs = []
    for a, b in itertools.combinations(args.runs, 2):
        metrics = compare_results([a, b], vary=args.vary)["comparisons"][0]["metrics"]
        pairs.append({"baseline": str(a), "candidate": str(b),
                      **{m: {k: metrics[m][k] for k in ("difference", "ci_low", "ci_high", "verdict")} for m in METRICS}})
    emit({"runs": rates,
          "spread": {m: {"mean": float(np.mean([r[m] for r in rates.values()])),
                         "std": float(np.std([r[m] for r in rates.values()], ddof=1)),
                         "min": min(r[m] for r in rates.values()), "max": max(r[m] for r in rates.values())}
                     for m in METRICS},
          "pairs": len(pairs),
          "verdicts": {m: sum(p[m]["verdict"] != NO_DIFFERENCE for p in pairs) for m in METRICS},
          "comparisons": pairs}, args.out)


if __name__ == "__main__":
    main()
