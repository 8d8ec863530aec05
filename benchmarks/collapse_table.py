"""Every committed held-out score file against the shipping thresholds (simgraspnet.score.COLLAPSE_THRESHOLDS).

    python benchmarks/collapse_table.py [--glob '{results,checkpoints}/**/score_*val6000*.json'] [--out results/collapse_thresholds.md]

One row per `grasp-bench checkpoint score` JSON: the grasp-head diagnostics the thresholds read, and the
thresholds each file misses today. A score file written before a diagnostic existed shows it as missing
(and fails that threshold), so rescore such a checkpoint rather than read its row as a verdict.
"""

from __future__ import annotations

import argparse
import glob
import json
from pathlib import Path

COLUMNS = ("top50_views", "top50_views_nms", "top50_views_labelled", "top50_views_label_best",
           "seed_views_distinct", "widths_distinct", "score_std", "score_spearman", "score_spearman_low",
           "score_spearman_high", "top50_good_all")


def table(paths: list[Path]) -> str:
    """A markdown table of the score files at ``paths`` (named as given), the thresholds above it."""
    from grasp_bench.simgraspnet.score import COLLAPSE_THRESHOLDS, score_file_failures

    nan = float("nan")
    floors = ", ".join(f"{k} {'>' if k == 'score_spearman' else '>='} {v:g}" for k, v in COLLAPSE_THRESHOLDS.items())
    lines = [f"Thresholds: {floors}.", "", "| score file | family | " + " | ".join(COLUMNS) + " | misses |",
             "|---" * (len(COLUMNS) + 3) + "|"]
    for path in paths:
        row = json.loads(path.read_text())
        misses = [line.split(" ")[0] for line in score_file_failures(row)]
        cells = [f"{v:.3g}" if v == v else "-" for v in (row.get(k, nan) for k in COLUMNS)]
        lines.append(f"| `{path}` | {row.get('family', '?')} | " + " | ".join(cells)
                     + f" | {', '.join(misses) or 'none'} |")
    return "\n".join(lines) + "\n"


def _alternatives(pattern: str) -> list[str]:
    """Expand one leading ``{a,b}`` group (glob has none): ``{x,y}/**`` -> ``x/**``, ``y/**``."""
    if pattern.startswith("{") and "}" in pattern:
        head, rest = pattern[1:].split("}", 1)
        return [alt + rest for alt in head.split(",")]
    return [pattern]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--glob", default="{results,checkpoints}/**/score_*val6000*.json",
                    help="score files (recursive glob; {a,b} alternatives allowed)")
    ap.add_argument("--out", default="results/collapse_thresholds.md")
    args = ap.parse_args()
    paths = sorted({Path(p) for pattern in _alternatives(args.glob) for p in glob.glob(pattern, recursive=True)})
    if not paths:
        raise SystemExit(f"no score files match {args.glob!r}; run `grasp-bench checkpoint score` first")
    text = table(paths)
    Path(args.out).write_text(text)
    print(text, end="")


if __name__ == "__main__":
    main()
