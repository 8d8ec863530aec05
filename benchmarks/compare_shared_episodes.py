"""grasp-bench compare's paired bootstrap on the (scene, seed) episodes two runs share.

`grasp-bench compare` refuses runs made on different seed sets, rightly for a verdict; this script is for a
diagnostic run made on fewer seeds than its baseline (e.g. one too slow to run on all of them). Usage:
`python benchmarks/compare_shared_episodes.py BASELINE_RUN CANDIDATE_RUN`; prints each metric's rates,
difference and 95 % interval (10000 resamples, seed 0, as compare).
"""
import json
import sys
from pathlib import Path

from grasp_bench.protocol.compare import UnitCounts, paired_bootstrap, unit_counts


def _rows(run: str) -> list[dict]:
    return [json.loads(line) for line in (Path(run) / "episodes.jsonl").read_text().splitlines() if line.strip()]


def _subset(counts: UnitCounts, units: list) -> UnitCounts:
    idx = [counts.units.index(u) for u in units]
    return UnitCounts(tuple(units), counts.numerators[idx], counts.denominators[idx])


def main(baseline: str, candidate: str) -> None:
    a, b = unit_counts(_rows(baseline), baseline), unit_counts(_rows(candidate), candidate)
    shared = sorted(set(a.units) & set(b.units))
    if not shared:
        sys.exit(f"{baseline} and {candidate} share no (scene, seed) episode")
    report = paired_bootstrap(_subset(a, shared), _subset(b, shared))
    print(f"{len(shared)} shared episodes; candidate - baseline, points [95 % CI]")
    for metric, e in report.items():
        if e["baseline"] is None or e["candidate"] is None or e["baseline"]["denominator"] == 0:
            continue
        print(f"{metric}: {e['baseline']['numerator']}/{e['baseline']['denominator']} -> "
              f"{e['candidate']['numerator']}/{e['candidate']['denominator']}: {100 * e['difference']:+.1f} "
              f"[{100 * e['ci_low']:+.1f}, {100 * e['ci_high']:+.1f}] {e['verdict']}")


if __name__ == "__main__":
    if len(sys.argv) != 3:
        sys.exit("usage: python benchmarks/compare_shared_episodes.py BASELINE_RUN CANDIDATE_RUN")
    main(sys.argv[1], sys.argv[2])
