"""`grasp-bench plot`: the command-line face of protocol/plots.py (hooked into cli.build_parser).

Exit codes: 0 the figure was written; 2 it could not be made (a folder that is not a finished run, the
plot extra missing, an output that cannot be written), said in one line on stderr.
"""

from __future__ import annotations

import sys
from pathlib import Path

EXIT_OK, EXIT_CANNOT_PLOT = 0, 2


def cmd_plot(args) -> int:
    """Run ``grasp-bench plot``; prints where the figure went and returns the exit code."""
    from grasp_bench.errors import GraspBenchError

    try:
        import matplotlib  # noqa: F401  (only to say what to install)
    except ImportError:
        print("grasp-bench plot: error: matplotlib is not installed; pip install 'grasp-bench[plot]'", file=sys.stderr)
        return EXIT_CANNOT_PLOT
    from grasp_bench.protocol.plots import write_figure

    try:
        data = write_figure([Path(p) for p in args.results], Path(args.out))
    except (GraspBenchError, OSError) as exc:
        print(f"grasp-bench plot: error: {' '.join(str(exc).split())}", file=sys.stderr)
        return EXIT_CANNOT_PLOT
    print(f"figure of {', '.join(data.labels)} in {args.out}")
    return EXIT_OK


def add_plot_parser(sub) -> None:
    p = sub.add_parser("plot", help="draw success/completion with intervals, outcomes, size classes and scenes "
                                    "of result folders into one PNG")
    p.add_argument("results", nargs="+", metavar="RUN", help="result folders written by `grasp-bench evaluate`")
    p.add_argument("--out", required=True, metavar="FIG.png", help="where to write the figure (PNG)")
    p.set_defaults(func=cmd_plot)
