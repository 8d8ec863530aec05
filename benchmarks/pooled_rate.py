"""One policy's rates pooled over several result folders, with a 95 % bootstrap interval over (scene, seed).

The folders are runs of one policy on one suite. Runs on disjoint seeds widen the sample; runs on the same
seeds that differ only by a physically null setting (``--set executor.open_margin_m=0.02001``, see
benchmarks/null_comparisons.py) are draws of the same quantity, and their counts add up per (scene, seed).
Either way each (scene, seed) is one unit: its successes and attempts summed over every run that holds it,
and the interval is the percentile bootstrap over units of ``grasp-bench compare`` (taken against a
baseline of zero, as ``grasp-bench plot`` does). A unit held by some runs and not others is an error:
pooling must not weight some episodes more than others by accident.

    python benchmarks/pooled_rate.py RUN_A RUN_B ... [--out results/.../pooled.json]
"""
from __future__ import annotations

import argparse
from dataclasses import replace
from pathlib import Path

import numpy as np

from _json_report import emit

from grasp_bench.errors import ConfigError
from grasp_bench.protocol.compare import METRICS, UnitCounts, load_result, paired_bootstrap

REPORTED = ("success_rate", "completion_rate")


def pooled_counts(paths: list[Path]) -> tuple[UnitCounts, dict[tuple[int, int], int], dict[str, dict]]:
    """(counts summed per unit over the runs, runs per unit, each run's own rates)."""
    per_unit: dict[tuple[int, int], list[np.ndarray]] = {}
    draws: dict[tuple[int, int], int] = {}
    runs = {}
    policies = set()
    for path in paths:
        result = load_result(path)
        policies.add(result.label)
        num, den = result.counts.totals()
        runs[str(path)] = {m: float(num[METRICS.index(m)] / den[METRICS.index(m)]) for m in REPORTED}
        for unit, n, d in zip(result.counts.units, result.counts.numerators, result.counts.denominators):
            acc = per_unit.setdefault(unit, [np.zeros_like(n), np.zeros_like(d)])
            acc[0] += n
            acc[1] += d
            draws[unit] = draws.get(unit, 0) + 1
    if len(policies) > 1:
        raise ConfigError(f"the runs are of different policies ({', '.join(sorted(policies))}); pool one policy's runs")
    counts_per_unit = set(draws.values())
    if len(counts_per_unit) > 1:
        raise ConfigError(f"some (scene, seed) units are held by {min(counts_per_unit)} runs and others by "
                          f"{max(counts_per_unit)}; give every seed set the same number of draws")
    units = tuple(sorted(per_unit))
    counts = UnitCounts(units, np.array([per_unit[u][0] for u in units]), np.array([per_unit[u][1] for u in units]))
    return counts, draws, runs


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("runs", type=Path, nargs="+")
    parser.add_argument("--out", type=Path, default=None)
    args = parser.parse_args()
    try:
        counts, draws, runs = pooled_counts(args.runs)
    except ConfigError as exc:
        raise SystemExit(f"pooled_rate: error: {exc}") from None
    zero = replace(counts, numerators=np.zeros_like(counts.numerators))
    entries = paired_bootstrap(zero, counts)
    emit({"runs": runs,
          "units": len(counts.units),
          "draws_per_unit": next(iter(draws.values())),
          "seeds": sorted({seed for _, seed in counts.units}),
          "pooled": {m: {"numerator": entries[m]["candidate"]["numerator"],
                         "denominator": entries[m]["candidate"]["denominator"],
                         "value": entries[m]["candidate"]["value"],
                         "ci_low": entries[m]["ci_low"], "ci_high": entries[m]["ci_high"]} for m in REPORTED}},
         args.out)


if __name__ == "__main__":
    main()
