"""`grasp-bench compare`: the command-line face of protocol/compare.py (hooked into cli.build_parser).

Exit codes: 0 no gate failed; 1 a ``--fail-if-worse`` gate failed (a regression); 2 the comparison could
not be made (incomparable or missing results, bad arguments, a failed evaluation). Keeping 1 for
regressions alone lets a CI step tell "the checkpoint got worse" from "the job is broken".
"""

from __future__ import annotations

import argparse
import json
import re
import sys
from pathlib import Path

from grasp_bench.cli.args import add_config_arguments, choices_text

EXIT_OK, EXIT_WORSE, EXIT_CANNOT_COMPARE = 0, 1, 2


class _PolicyAction(argparse.Action):
    """``--policy NAME``: starts a new entry; ``--checkpoint`` and ``--policy-arg`` attach to the last one."""

    def __call__(self, parser, namespace, values, option_string=None):
        entries = getattr(namespace, "policies", None) or []
        if option_string == "--policy":
            entries = [*entries, {"policy": values, "checkpoint": None, "options": {}}]
        elif not entries:
            parser.error(f"{option_string} belongs to a --policy; put it after the --policy it applies to")
        elif option_string == "--checkpoint":
            if entries[-1]["checkpoint"] is not None:
                parser.error(f"--policy {entries[-1]['policy']} has two --checkpoint values; repeat --policy "
                             "to compare two checkpoints")
            entries[-1]["checkpoint"] = values
        else:
            key, sep, value = values.partition("=")
            if not sep:
                parser.error(f"--policy-arg takes KEY=VALUE, got {values!r}")
            entries[-1]["options"][key.strip()] = value.strip()
        namespace.policies = entries


def add_compare_parser(subparsers) -> argparse.ArgumentParser:
    """Register the ``compare`` subcommand on ``subparsers`` (from ``ArgumentParser.add_subparsers``)."""
    p = subparsers.add_parser(
        "compare",
        help="paired comparison of result folders or policies/checkpoints: CIs, verdicts, regression gate",
        description="Compare result folders (the first is the baseline) or --policy/--checkpoint pairs "
                    "evaluated here on the same suite and seeds. Exit 0: no gate failed; 1: a --fail-if-worse "
                    "gate failed; 2: the results cannot be compared.",
    )
    p.add_argument("results", nargs="*", help="result folders; the first is the baseline")
    p.add_argument("--policy", action=_PolicyAction, dest="policies", default=[], metavar="NAME",
                   help=f"evaluate this policy first (repeatable; comes after any result folders): "
                        f"{choices_text('policy')}")
    p.add_argument("--checkpoint", action=_PolicyAction, dest="policies", metavar="PATH",
                   help="checkpoint of the preceding --policy")
    p.add_argument("--policy-arg", action=_PolicyAction, dest="policies", metavar="KEY=VALUE",
                   help="option of the preceding --policy (repeatable)")
    p.add_argument("--out", help="folder for the runs of --policy entries (one subfolder each)")
    p.add_argument("--scenes", type=int, nargs="+", help="scene indices (default: all)")
    p.add_argument("--seeds", nargs="+", default=["0-4"], help="seeds of --policy runs, e.g. 0-4 (default)")
    add_config_arguments(p)
    p.add_argument("--resume", action="store_true", help="finish interrupted --policy runs in --out")
    p.add_argument("--overwrite", action="store_true", help="replace --policy runs already in --out")
    p.add_argument("--fail-if-worse", action="append", default=[], metavar="METRIC[:MARGIN]",
                   help="exit 1 when the CI upper bound of (candidate - baseline) for METRIC is below -MARGIN "
                        "(absolute rate, default 0), e.g. success_rate:0.05; repeatable")
    p.add_argument("--vary", action="append", default=[], metavar="SETTING",
                   help="a setting the runs may differ in, the one being compared (repeatable), e.g. sensor.noise "
                        "or sensor.mount; every other setting must still match")
    p.add_argument("--resamples", type=int, default=10_000, help="bootstrap resamples (default 10000)")
    p.add_argument("--bootstrap-seed", type=int, default=0, help="seed of the bootstrap (default 0)")
    p.add_argument("--report-md", metavar="PATH", help="also write the Markdown report here")
    p.add_argument("--report-json", metavar="PATH", help="also write the JSON report here")
    p.add_argument("--figure", metavar="FIG.png", help="also draw `grasp-bench plot`'s figure of the compared runs "
                                                       "here (the plot extra; the same bootstrap settings)")
    p.set_defaults(func=cmd_compare)
    return p


def _folder_name(index: int, entry: dict) -> str:
    name = entry["policy"]
    if entry["checkpoint"]:
        name += "-" + Path(entry["checkpoint"]).stem
    return f"{index}-" + re.sub(r"[^A-Za-z0-9_.-]+", "_", name)


def _evaluate(args, seeds) -> list[Path]:
    from grasp_bench.cli.args import config_from_args
    from grasp_bench.errors import ConfigError
    from grasp_bench.policies.registry import make_policy
    from grasp_bench.protocol.runner import RunConfig, run_suite

    if not args.out:
        raise ConfigError("--policy needs --out, the folder its evaluation is written to")
    bench = config_from_args(args)
    folders = []
    for index, entry in enumerate(args.policies):
        checkpoint = Path(entry["checkpoint"]) if entry["checkpoint"] else None
        if checkpoint is not None and not checkpoint.is_file():
            raise ConfigError(f"checkpoint {checkpoint} does not exist")
        policy = make_policy(entry["policy"], entry["options"], checkpoint=checkpoint)
        config = RunConfig(
            policy=entry["policy"], seeds=seeds, scenes=tuple(args.scenes) if args.scenes is not None else None,
            policy_options=entry["options"], checkpoint=str(checkpoint) if checkpoint else None, bench=bench,
        )
        folder = Path(args.out) / _folder_name(index, entry)
        print(f"evaluating {entry['policy']}{' @ ' + str(checkpoint) if checkpoint else ''} -> {folder}",
              file=sys.stderr)
        run_suite(policy, config, folder, resume=args.resume, overwrite=args.overwrite)
        folders.append(folder)
    return folders


def cmd_compare(args) -> int:
    """Run ``grasp-bench compare``; prints the table and returns the exit code."""
    from grasp_bench.cli.args import parse_seeds
    from grasp_bench.errors import GraspBenchError
    from grasp_bench.protocol.compare import BootstrapConfig, compare_results, parse_gate, render_markdown

    try:
        gates = [parse_gate(g) for g in args.fail_if_worse]
        bootstrap = BootstrapConfig(resamples=args.resamples, seed=args.bootstrap_seed)
        try:
            seeds = parse_seeds(args.seeds)
        except argparse.ArgumentTypeError as exc:
            raise GraspBenchError(str(exc)) from None
        paths = [Path(p) for p in args.results]
        if args.policies:
            paths += _evaluate(args, seeds)
        report = compare_results(paths, gates, bootstrap, vary=args.vary)
    except GraspBenchError as exc:
        print(f"grasp-bench compare: error: {exc}", file=sys.stderr)
        return EXIT_CANNOT_COMPARE
    markdown = render_markdown(report)
    print(markdown, end="")
    try:
        if args.report_md:
            Path(args.report_md).parent.mkdir(parents=True, exist_ok=True)
            Path(args.report_md).write_text(markdown, encoding="utf-8")
        if args.report_json:
            Path(args.report_json).parent.mkdir(parents=True, exist_ok=True)
            Path(args.report_json).write_text(json.dumps(report, indent=2, sort_keys=True) + "\n", encoding="utf-8")
        if args.figure:
            from grasp_bench.protocol.plots import write_figure

            write_figure(paths, Path(args.figure), bootstrap)
    except ImportError:
        print("grasp-bench compare: error: --figure needs matplotlib; pip install 'grasp-bench[plot]'", file=sys.stderr)
        return EXIT_CANNOT_COMPARE
    except OSError as exc:
        print(f"grasp-bench compare: error: cannot write the report: {exc}", file=sys.stderr)
        return EXIT_CANNOT_COMPARE
    return EXIT_WORSE if report["gate_failed"] else EXIT_OK
