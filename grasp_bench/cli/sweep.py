"""`grasp-bench sweep CONFIG`: the command-line face of protocol/sweep.py (hooked into cli.build_parser).

Prints one line per cell as it finishes (stderr), then the comparison table (stdout). Exit codes: 0
every cell finished; 1 a cell failed after its retries (the others' results stand; rerun the same
command to retry only what is missing) or the config is bad (one line naming the key).
"""

from __future__ import annotations

import sys
from pathlib import Path

EXIT_OK, EXIT_CELL_FAILED = 0, 1


def cmd_sweep(args) -> int:
    """Run ``grasp-bench sweep``; returns the exit code (config errors reach the CLI's handler)."""
    from grasp_bench.errors import ConfigError
    from grasp_bench.protocol.sweep import SWEEP_MD, load_sweep_config, run_sweep

    config = load_sweep_config(Path(args.config))
    out = Path(args.out) if args.out else config.out
    if out is None:
        raise ConfigError(f"{args.config} names no `out` folder; pass --out DIR")
    if args.num_cpus is not None and args.address is not None:
        raise ConfigError("--num-cpus sizes the local Ray that sweep starts; a cluster given by --address has its own")
    total = len(config.cells)
    print(f"sweep {config.name}: {total} cells into {out}/", file=sys.stderr)
    finished = []

    def progress(outcome) -> None:
        finished.append(outcome)
        where = outcome.folder.relative_to(out.resolve()).as_posix()
        state = "done" if outcome.ok else f"FAILED ({(outcome.error or '').splitlines()[0][:200]})"
        print(f"[{len(finished)}/{total}] {where}: {state} after {outcome.wall_s:.0f} s", file=sys.stderr)

    outcomes = run_sweep(config, out, address=args.address, num_cpus=args.num_cpus, on_cell=progress,
                         ray_logs=args.ray_logs)
    print((out / SWEEP_MD).read_text(encoding="utf-8"))
    failed = [o for o in outcomes if not o.ok]
    if failed:
        print(f"grasp-bench sweep: {len(failed)} of {total} cells failed; rerun the same command to finish them "
              f"(finished episodes are kept)", file=sys.stderr)
        return EXIT_CELL_FAILED
    print(f"results in {out}/ (one evaluate folder per cell; {SWEEP_MD}, sweep.json)")
    return EXIT_OK


def add_sweep_parser(sub) -> None:
    p = sub.add_parser("sweep", help="run a grid of evaluations (policies x checkpoints x noise x suites, every "
                                     "seed) as Ray tasks and print one comparison table (the `ray` extra)")
    p.add_argument("config", metavar="CONFIG", help="a .toml (or .yaml) sweep file; see benchmarks/sweep_example.toml")
    p.add_argument("--out", help="the sweep folder (default: the config's `out`)")
    p.add_argument("--address", help="a running Ray cluster (e.g. auto, or ray://HEAD:10001); default: start a "
                                     "local Ray")
    p.add_argument("--num-cpus", type=int, default=None, metavar="N", help="CPUs of the local Ray (default: all)")
    p.add_argument("--ray-logs", action="store_true", help="show the Ray workers' output")
    p.set_defaults(func=cmd_sweep)
