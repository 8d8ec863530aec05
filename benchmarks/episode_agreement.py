"""How many episodes of two runs of one suite went the same way, attempt by attempt.

Two runs of the same policy and seeds on one machine agree on every episode (determinism); on two CPU
kernel sets they need not (docs/seeds.md, "Same seed, other CPU"). Prints, and keeps with --out, the
episodes whose whole outcome sequence is equal, those whose rows are equal field for field (timings aside),
and those whose first attempt's outcome is.

    python benchmarks/episode_agreement.py results/delicate/antipodal results/cpu_kernels/antipodal_delicate_avx2 \\
        --out results/cpu_kernels/episode_agreement.json
"""
from __future__ import annotations

import argparse
from pathlib import Path

from _json_report import emit

from grasp_bench.protocol.runner import EPISODES_FILE, read_rows


def outcomes(run: Path) -> dict[tuple[int, int], list[str]]:
    """(scene, seed) -> the outcomes of its attempts, in order."""
    episodes: dict[tuple[int, int], list[str]] = {}
    for row in read_rows(run / EPISODES_FILE):
        if row["kind"] == "attempt":
            episodes.setdefault((row["scene"], row["seed"]), []).append(row["outcome"])
    return episodes


def rows_by_episode(run: Path) -> dict[tuple[int, int], list[dict]]:
    """(scene, seed) -> its rows in order, wall-clock timings left out (the one field no rerun reproduces)."""
    episodes: dict[tuple[int, int], list[dict]] = {}
    for row in read_rows(run / EPISODES_FILE):
        episodes.setdefault((row["scene"], row["seed"]), []).append({k: v for k, v in row.items() if k != "timing"})
    return episodes


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("run_a", type=Path)
    parser.add_argument("run_b", type=Path)
    parser.add_argument("--out", type=Path, default=None)
    args = parser.parse_args()
    a, b = outcomes(args.run_a), outcomes(args.run_b)
    shared = sorted(set(a) & set(b))
    if not shared:
        raise SystemExit(f"{args.run_a} and {args.run_b} share no (scene, seed) episode: run them on the same suite and seeds")
    rows_a, rows_b = rows_by_episode(args.run_a), rows_by_episode(args.run_b)
    emit({"runs": [str(args.run_a), str(args.run_b)], "episodes": len(shared),
          "same_outcome_sequence": sum(a[k] == b[k] for k in shared),
          # every field of every row (proposals, grasp poses, contact forces, rises) equal, timings aside
          "same_rows": sum(rows_a[k] == rows_b[k] for k in shared),
          "same_first_attempt": sum(a[k][0] == b[k][0] for k in shared),
          "differing": [{"scene": k[0], "seed": k[1], "a": a[k], "b": b[k]} for k in shared if a[k] != b[k]]},
         args.out)


if __name__ == "__main__":
    main()
