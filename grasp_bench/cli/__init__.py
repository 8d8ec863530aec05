"""`grasp-bench`: the command line. The only place that prints or chooses exit codes.

``args`` builds the flags shared by ``evaluate`` and ``compare``; ``compare`` is that subcommand;
``console`` the progress and the filtering of libraries' noise; ``interrupt`` the Ctrl-C handling.
"""

from __future__ import annotations

import argparse
import json
import logging
import os
import sys
from dataclasses import dataclass
from pathlib import Path

from grasp_bench.cli.args import (add_config_arguments, add_run_arguments, choices_text, config_from_args,
                                  parse_seeds)
from grasp_bench.cli.console import EpisodeProgress, pybullet_banner_filtered, quiet_torch_logs
from grasp_bench.cli.interrupt import children_stopped_on_interrupt
from grasp_bench.config import BenchConfig, flatten
from grasp_bench.errors import ConfigError, GraspBenchError

EXIT_OK, EXIT_ERROR, EXIT_USAGE = 0, 1, 2

DESCRIPTION = ("A closed-loop grasp benchmark: a simulated FR3 + Franka Hand clears tables of small objects seen "
               "through a D435-like depth camera; every grasp is judged physically. "
               "Start with `grasp-bench evaluate --policy antipodal --out out/antipodal`.")

_INTERRUPTED = {
    "evaluate": "rows written so far are kept (rerun with --resume)",
    "compare": "rows written so far are kept (rerun with --resume)",
    "dataset": "finished scenes and object labels are kept (rerun the same command to continue)",
    "train": "checkpoints saved so far are kept (rerun with --resume to continue)",
    "sweep": "finished episodes of every cell are kept (rerun the same sweep to finish it)",
}
"""What a Ctrl-C leaves behind, by command."""

NEURAL_POLICIES = ("gsnet", "economicgrasp", "finegrasp")
"""Policies on the spconv backbone (the ``neural`` extra)."""


def _policy_args(pairs: list[str]) -> dict[str, str]:
    options = {}
    for pair in pairs or []:
        if "=" not in pair:
            raise argparse.ArgumentTypeError(f"--policy-arg takes KEY=VALUE, got {pair!r}")
        key, value = pair.split("=", 1)
        options[key.strip()] = value.strip()
    return options


# -- commands --------------------------------------------------------------------------------------
def _seed_value(text: str) -> int:
    """An evaluation seed from the command line: an int >= 0 (Gymnasium refuses negative seeds)."""
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"--seed must be an int >= 0, got {text!r}") from None
    if value < 0:
        raise argparse.ArgumentTypeError(f"--seed must be an int >= 0, got {value}; seeds start at 0")
    return value


def cmd_scene(args) -> int:
    from grasp_bench.scene.preview import write_scene_files

    out = write_scene_files(args.suite, args.scene, args.seed, args.noise, args.camera, Path(args.out))
    print(f"wrote {', '.join(sorted(p.name for p in out))} to {args.out}")
    return EXIT_OK


def cmd_list(args) -> int:
    from grasp_bench.policies.registry import available_policies
    from grasp_bench.scene.object_set import list_object_sets, load_object_set
    from grasp_bench.scene.suites import SUITES

    print("suites:")
    for name, suite in sorted(SUITES.items()):
        print(f"  {name:12s} {suite.description}")
    print("  pile         random piles of any object set (ClutterClear-Pile-v0)")
    print("policies:")
    for name, target in sorted(available_policies().items()):
        print(f"  {name:12s} {target}")
    from grasp_bench.grounding.registry import available_grounders

    print("grounders (grounding suites, --grounder):")
    for name, target in available_grounders().items():
        print(f"  {name:12s} {target}")
    print("object sets:")
    for name in list_object_sets():
        s = load_object_set(name)
        print(f"  {name:12s} {len(s.objects)} objects, sha256 {s.content_hash[:12]}")
    return EXIT_OK


@dataclass(frozen=True)
class _QuietPolicySpec:
    """A PolicySpec built in the policy's worker after torch's ``is_fx_tracing`` warning is silenced there
    (the worker is a fresh process: the CLI's logging settings do not reach it)."""

    spec: object

    @property
    def name(self) -> str:
        return self.spec.name

    def __call__(self):
        quiet_torch_logs()
        return self.spec()


def _planned_episodes(config, out: Path, resume: bool) -> tuple[int, int]:
    """(episodes the run will play, episodes already in ``out`` that --resume keeps), for the progress."""
    from grasp_bench.protocol.runner import EPISODES_FILE, read_rows
    from grasp_bench.scene.suites import get_suite

    if config.scenes is not None:
        scenes = set(config.scenes)
    else:
        scenes = {0} if config.suite == "pile" else set(range(len(get_suite(config.suite).scenes)))
    planned = {(scene, seed) for scene in scenes for seed in config.seeds}
    done = 0
    if resume and (out / EPISODES_FILE).is_file():
        try:
            done = len({(r["scene"], r["seed"]) for r in read_rows(out / EPISODES_FILE) if r.get("kind") == "episode"}
                       & planned)
        except (GraspBenchError, KeyError, OSError):
            done = 0  # run_suite reports a damaged file itself
    return len(planned) - done, done


def cmd_evaluate(args) -> int:
    from grasp_bench.protocol.runner import RunConfig, render_markdown, run_suite
    from grasp_bench.protocol.worker import PolicySpec

    options = _policy_args(args.policy_arg)
    checkpoint = Path(args.checkpoint) if args.checkpoint else None
    if checkpoint is not None:
        from grasp_bench.policies.neural.checkpoint import check_checkpoint_path

        check_checkpoint_path(checkpoint)
    bench = config_from_args(args)  # settings are checked before a policy loads its weights
    # built in a worker process by run_suite, which can then stop a plan() past --plan-timeout
    policy = _QuietPolicySpec(PolicySpec(args.policy, options, str(checkpoint) if checkpoint else None))
    grounding = None
    if (args.grounder is not None or args.grounder_arg or args.mask_fallback is not None
            or args.grounder_timeout is not None):
        grounding = {"grounder": args.grounder or "oracle", "grounder_options": _policy_args(args.grounder_arg),
                     "fallback": args.mask_fallback or "none"}
        if args.grounder_timeout is not None:  # only when given: runs recorded before the flag still resume
            grounding["grounder_timeout_s"] = args.grounder_timeout
    config = RunConfig(
        policy=args.policy, seeds=args.seeds, scenes=tuple(args.scenes) if args.scenes is not None else None,
        policy_options=options, checkpoint=str(checkpoint) if checkpoint else None, bench=bench, grounding=grounding,
    )
    total, _ = _planned_episodes(config, Path(args.out), args.resume)
    recording = {}
    if args.record:  # rerun / video files of every episode under --out (grasp_bench.recording)
        from grasp_bench.recording.recorder import make_recorder

        if args.jobs != 1:
            raise GraspBenchError("--record runs in one process: drop --jobs (or pass --jobs 1)")
        recording = {"recorder": make_recorder(args.record, Path(args.out))}
    progress = EpisodeProgress(total, f"{args.policy} on {config.suite}", quiet=args.quiet)
    try:
        if args.jobs != 1:  # episodes across worker processes; the same rows, in the same order
            from functools import partial

            from grasp_bench.protocol.jobs import run_suite_jobs

            run_suite = partial(run_suite_jobs, jobs=args.jobs)
        summary = run_suite(policy, config, Path(args.out), resume=args.resume, overwrite=args.overwrite,
                            on_attempt=progress.on_attempt, on_episode=progress.on_episode, **recording)
    finally:
        progress.close()
    print(render_markdown([(args.policy, summary)]))
    print(f"results in {args.out}/ (episodes.jsonl, summary.json, summary.md)")
    return EXIT_OK


_SETUP_KEYS = ("suite", "noise", "camera", "executor_mode", "backend")


def _span(values) -> str:
    """Sorted ints as ranges: [0, 1, 2, 4] -> "0-2, 4"."""
    values, parts = sorted(set(values)), []
    for v in values:
        if parts and v == parts[-1][1] + 1:
            parts[-1][1] = v
        else:
            parts.append([v, v])
    return ", ".join(str(a) if a == b else f"{a}-{b}" for a, b in parts)


def _setup(summary: dict) -> dict[str, str]:
    """What a result folder ran: suite, scenes, seeds and the settings shown with them."""
    from grasp_bench.config import SHORTHANDS, recorded_settings

    config = summary["config"]
    settings = recorded_settings(config)
    setup = {"suite": str(settings[SHORTHANDS["suite"]]),
             "scenes": "all" if config.get("scenes") is None else _span(config["scenes"]),
             "seeds": _span(config["seeds"])}
    setup.update({key.split("_")[0]: str(settings[SHORTHANDS[key]]) for key in _SETUP_KEYS[1:]})
    defaults = flatten(BenchConfig())
    changed = [f"{k}={v}" for k, v in recorded_settings(config, fill_defaults=False).items()
               if defaults.get(k) != v and k not in SHORTHANDS.values()]
    setup["other settings"] = ", ".join(changed) or "defaults"
    return setup


def render_columns(columns: list[tuple[str, str, dict]], paper: bool = False) -> str:
    """``show``'s Markdown: one line per column naming its own folder, suite, scenes, seeds and settings
    (columns may differ), then the results table (with ``paper``: the FineGrasp paper's real-robot columns
    of the same suite beside ours) and the outcome counts."""
    from grasp_bench.protocol.paper_tables import paper_layout_table
    from grasp_bench.protocol.tables import outcome_table, results_table

    setups = [_setup(summary) for _, _, summary in columns]
    differing = [k for k in ("suite", "scenes", "seeds") if len({s[k] for s in setups}) > 1]
    labels = []
    for (label, _, _), setup in zip(columns, setups):
        if differing:  # the table's own header says which run each column is
            label += " (" + "; ".join(f"{k} {setup[k]}" for k in differing) + ")"
        labels.append(label)
    lines = ["Columns:", ""]
    for label, (_, path, summary), setup in zip(labels, columns, setups):
        made = summary.get("versions", {})
        lines.append(f"- `{label}` ({path}): " + ", ".join(f"{k} {v}" for k, v in setup.items())
                     + f"; grasp-bench {made.get('grasp_bench')}"
                     + (f" ({made['build']})" if made.get("build") else "")
                     + f", object set sha256 {(summary.get('object_set') or {}).get('content_hash', '')[:12]}.")
    if len({tuple(s.items()) for s in setups}) > 1:
        lines += ["", "Note: the columns were run on different suites, scenes, seeds or settings; compare cells "
                      "only where their setups agree."]
    pairs = [(label, summary["metrics"]) for label, (_, _, summary) in zip(labels, columns)]
    if paper:
        suites = sorted({s["suite"] for s in setups})
        if len(suites) > 1:
            raise ConfigError(f"--paper: the columns ran different suites ({', '.join(suites)}); the paper's "
                              f"table is per suite, so show one suite's results at a time")
        table = paper_layout_table(suites[0], pairs)
    else:
        table = results_table(pairs)
    return "\n".join(lines) + "\n\n" + table + "\nAttempt outcomes:\n\n" + outcome_table(pairs)


def cmd_show(args) -> int:
    from grasp_bench.protocol.runner import load_summary

    columns = []
    for path in args.results:
        summary = load_summary(Path(path))
        label = summary["config"]["policy"]
        label = label if all(label != c[0] for c in columns) else f"{label} ({path})"
        columns.append((label, path, summary))
    if args.json:
        print(json.dumps({label: s["metrics"] for label, _, s in columns}, indent=2))
    else:
        print(render_columns(columns, paper=args.paper))
    return EXIT_OK


def cmd_checkpoint_info(args) -> int:
    from grasp_bench.policies.neural.checkpoint import checkpoint_info, format_report

    report = checkpoint_info(Path(args.path))
    print(format_report(report))
    return EXIT_OK if report.loads else EXIT_ERROR


def cmd_checkpoint_half(args) -> int:
    from grasp_bench.policies.neural.checkpoint import export_half

    print(json.dumps(export_half(Path(args.src), Path(args.dst)), indent=2))
    return EXIT_OK


def cmd_checkpoint_score(args) -> int:
    from grasp_bench.policies.neural.checkpoint import load_model
    from grasp_bench.simgraspnet.score import collapse_failures, score_checkpoint
    from grasp_bench.protocol.provenance import cpu_kernels, file_sha256
    from grasp_bench.simgraspnet.shipping import dataset_identity

    model = load_model(Path(args.path))
    identity = dataset_identity(args.data)
    points = args.num_points or (15000 if model.family == "gsnet" else 20000)  # the policies' defaults
    score = score_checkpoint(model, Path(args.data), points, args.graspness, args.views, args.seed,
                             lattice_masks=args.lattice_masks, ranking=args.ranking)
    print(json.dumps({"checkpoint": args.path, "checkpoint_sha256": file_sha256(Path(args.path)), "family": model.family,
                      "data": args.data, "data_identity": identity, "num_points": points,
                      "graspness": args.graspness, "lattice_masks": args.lattice_masks, "ranking": args.ranking,
                      # the figures are exact on these kernels only (docs/seeds.md, "Same seed, other CPU")
                      "cpu_kernels": cpu_kernels(),
                      **score.to_dict(),
                      # what tests/test_shipped_checkpoints.py would refuse (empty: these heads may ship)
                      "collapse_failures": collapse_failures(score)}, indent=2))
    return EXIT_OK


# -- parser ----------------------------------------------------------------------------------------
def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="grasp-bench", description=DESCRIPTION)
    parser.add_argument("-v", "--verbose", action="store_true", help="log progress of the library")
    sub = parser.add_subparsers(dest="command", required=True)

    p = sub.add_parser("scene", help="build one scene and write what the camera sees (spec, depth, RGB, preview)")
    defaults = flatten(BenchConfig())
    p.add_argument("--suite", help=f"a fixed suite: {choices_text('suite')} (default: {defaults['scene.suite']})")
    p.add_argument("--scene", type=int, default=0, help="scene index in the suite (0-based)")
    p.add_argument("--seed", type=_seed_value, default=0, help="evaluation seed, an int >= 0 (0 = the canonical layout)")
    p.add_argument("--noise", help=f"sensor noise tier: {choices_text('noise')} (default: {defaults['sensor.noise']})")
    p.add_argument("--camera", help=f"camera preset: {choices_text('camera')} (default: {defaults['sensor.camera']})")
    p.add_argument("--out", required=True, help="output folder")
    p.set_defaults(func=cmd_scene)

    p = sub.add_parser("evaluate", help="run a policy on a suite and write episodes.jsonl, summary.json, summary.md")
    p.add_argument("--policy", required=True, metavar="NAME",
                   help=f"a registered policy: {choices_text('policy')} (`grasp-bench list` names plug-ins too; "
                        f"{', '.join(NEURAL_POLICIES)} need the `neural` extra and --checkpoint)")
    p.add_argument("--policy-arg", action="append", default=[], metavar="KEY=VALUE",
                   help="an option of the policy, e.g. num_samples=800 (repeatable)")
    p.add_argument("--checkpoint", help="weights of a neural policy (.tar or .safetensors)")
    p.add_argument("--scenes", type=int, nargs="+", help="scene indices (default: all)")
    p.add_argument("--seeds", nargs="+", default=["0"], help="e.g. 0 1 2, 0,1,2 or 0-4 (default: 0)")
    p.add_argument("--grounder", metavar="NAME", help="grounding suites: a registered grounder (oracle, noisy, "
                                                      "plug-ins; docs/grounding.md; default oracle)")
    p.add_argument("--grounder-arg", action="append", default=[], metavar="KEY=VALUE",
                   help="an option of the grounder, e.g. miss_rate=0.2 (repeatable)")
    p.add_argument("--mask-fallback", choices=("none", "unfiltered"),
                   help="grounding suites: what runs when no grasp is in the mask (default none: the trial fails)")
    p.add_argument("--grounder-timeout", type=float, metavar="SECONDS",
                   help="grounding suites: run the grounder in its own process and count a call past SECONDS "
                        "as a grounding failure (default: in-process, no limit; docs/grounding.md)")
    add_config_arguments(p)
    add_run_arguments(p)
    p.add_argument("--out", required=True)
    p.add_argument("--resume", action="store_true", help="finish an interrupted run in --out (refused if its arguments differ)")
    p.add_argument("--jobs", type=int, default=1, metavar="N",
                   help="play episodes in N worker processes (rows as a serial run's, in its order; default 1)")
    p.add_argument("--overwrite", action="store_true", help="replace results already in --out (the old files move to NAME.old once the new run starts)")
    p.add_argument("--quiet", action="store_true",
                   help="no progress (otherwise a bar on a terminal, one line per episode on stderr elsewhere)")
    from grasp_bench.cli.replay import add_record_argument, add_replay_parser
    add_record_argument(p)
    p.set_defaults(func=cmd_evaluate)

    p = sub.add_parser("checkpoint", help="inspect a neural-policy checkpoint before spending a CI job on it")
    ck = p.add_subparsers(dest="checkpoint_command", required=True)
    info = ck.add_parser("info", help="format, model family, parameters, missing/unexpected keys, shape mismatches")
    info.add_argument("path")
    info.set_defaults(func=cmd_checkpoint_info)
    half = ck.add_parser("half", help="write a float16 safetensors copy (half the size) and check that it loads")
    half.add_argument("src")
    half.add_argument("dst", help="*.safetensors")
    half.set_defaults(func=cmd_checkpoint_half)
    score = ck.add_parser("score", help="objectness and graspness of a checkpoint on SimGraspNet views (offline)")
    score.add_argument("path")
    score.add_argument("--data", required=True, help="a `grasp-bench dataset make` folder (other seeds than training)")
    score.add_argument("--graspness", choices=("scene", "instance"), default="scene", help="label to compare with")
    score.add_argument("--views", type=int, default=None, help="score this many views, evenly spread (default all)")
    score.add_argument("--num-points", type=int, default=None, help="points per view (default: the policy's)")
    score.add_argument("--seed", type=int, default=0)
    score.add_argument("--lattice-masks", action="store_true",
                       help="judge the decoded grasps with masks of the grasps as decoded (train --lattice-masks)")
    score.add_argument("--ranking", choices=("score", "graspness"), default="score",
                       help="the order the ranking figures are of: the grasp head's score (the papers' decode) or "
                            "the graspness head at each seed (the policies' --policy-arg ranking=graspness)")
    score.set_defaults(func=cmd_checkpoint_score)

    p = sub.add_parser("list", help="suites, policies and object sets")
    p.set_defaults(func=cmd_list)

    p = sub.add_parser("show", help="print the table of one or more result folders side by side")
    p.add_argument("results", nargs="+")
    p.add_argument("--json", action="store_true")
    p.add_argument("--paper", action="store_true",
                   help="print the FineGrasp paper's real-FR3 columns of the same suite beside ours (delicate, "
                        "object-grounding, part-grounding), in its table's layout")
    p.set_defaults(func=cmd_show)
    from grasp_bench.cli.compare import add_compare_parser
    add_compare_parser(sub)
    from grasp_bench.cli.simgraspnet import add_dataset_parser, add_train_parser
    add_dataset_parser(sub)
    add_train_parser(sub)
    from grasp_bench.cli.sensor_stats import add_sensor_stats_parser
    add_sensor_stats_parser(sub)
    from grasp_bench.cli.plot import add_plot_parser
    add_plot_parser(sub)
    from grasp_bench.cli.sweep import add_sweep_parser
    add_sweep_parser(sub)
    add_replay_parser(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    # Pin torch's intra-op threads (IK and the networks) before anything imports torch: unpinned, a busy
    # 2-core machine ran `evaluate` 2-3x slower with identical rows. An explicit setting is kept.
    for var in ("OMP_NUM_THREADS", "MKL_NUM_THREADS"):
        os.environ.setdefault(var, "1")
    parser = build_parser()
    args = parser.parse_args(argv)
    if getattr(args, "seeds", None) is not None and args.command == "evaluate":
        try:
            args.seeds = parse_seeds(args.seeds)
        except argparse.ArgumentTypeError as exc:
            parser.error(str(exc))
    logging.basicConfig(level=logging.INFO if args.verbose else logging.WARNING, format="%(levelname)s %(name)s: %(message)s")
    quiet_torch_logs()
    try:
        with children_stopped_on_interrupt(), pybullet_banner_filtered():
            return args.func(args)
    except argparse.ArgumentTypeError as exc:
        print(f"grasp-bench: error: {exc}", file=sys.stderr)
        return EXIT_USAGE
    except GraspBenchError as exc:
        print(f"grasp-bench: error: {exc}", file=sys.stderr)
        return EXIT_ERROR
    except KeyboardInterrupt:
        print(f"grasp-bench: interrupted; {_INTERRUPTED.get(args.command, 'nothing half-written is kept')}",
              file=sys.stderr)
        return 130

