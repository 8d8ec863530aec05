"""`grasp-bench replay RUN --scene K --seed S [--attempt N] [--record rerun video]`: the command-line face
of protocol/replay.py (hooked into cli.build_parser), and the ``--record`` flag shared with `evaluate`.

Exit codes: 0 the replay reproduced every recorded attempt; 1 it did not (the differing fields are
printed) or the run cannot be replayed (said in one line on stderr).
"""

from __future__ import annotations

import argparse
from pathlib import Path

EXIT_OK, EXIT_DIFFERS = 0, 1


def add_record_argument(parser: argparse.ArgumentParser) -> None:
    """``--record KIND [KIND ...]`` (rerun, video): recordings of every episode, written under --out."""
    from grasp_bench.recording.recorder import RECORD_KINDS

    parser.add_argument("--record", nargs="+", default=[], choices=RECORD_KINDS, metavar="KIND",
                        help=f"record every episode: {', '.join(RECORD_KINDS)} (rerun: OUT/rerun/*.rrd, open with "
                             "`rerun FILE`; video: OUT/videos/*.mp4 from a viewer camera that shows the robot)")


def _facts(row: dict) -> str:
    """One line of what decided a failed attempt: its phase, the grasp, the contacts and the rise."""
    parts = [f"failed in {row.get('failed_phase')}: {row.get('detail')}"]
    grasp = row.get("grasp")
    if grasp is not None:
        x, y, z = (grasp["T_world_grasp"][i][3] for i in range(3))
        parts.append(f"grasp rank {grasp['rank']} score {grasp['score']:.3f} width {grasp['width_m'] * 1000:.1f} mm "
                     f"depth {grasp['depth_m'] * 1000:.1f} mm at ({x:.3f}, {y:.3f}, {z:.3f}) m")
    physics = row.get("physics") or {}
    close = physics.get("contacts_at_close")
    if close is not None:
        parts.append(f"after the close: width {physics['finger_width_after_close_m'] * 1000:.1f} mm, "
                     + ", ".join(f"{side} pad {c['points']} contacts {c['force_n']:.1f} N on objects {c['objects']}"
                                 for side, c in close.items()))
    lift = physics.get("rise_after_lift_m")
    if lift is not None and row.get("object_index") is not None:
        parts.append(f"object {row['object_index']} ({row.get('object_name')}) rose "
                     f"{lift[str(row['object_index'])] * 1000:.1f} mm in the lift")
    return "; ".join(parts)


def _kernels_note(result) -> str:
    """Why a replay may differ: the CPU kernels the run was recorded on against this machine's."""
    here = result.kernels_here
    if not result.same_grids:
        recorded = ("before the executor put its commands on grids" if result.recorded_grids is None else
                    f"with command grids {result.recorded_grids}")
        return (f"note: this run was made {recorded}; this code rounds IK answers and jaw openings to "
                f"{result.grids_here} (grasp_bench.protocol.provenance.command_grids): a marginal grasp can end "
                f"otherwise on any machine, so a difference here need not be a defect (docs/seeds.md)")
    if result.same_kernels is None:
        return (f"note: this run does not record its CPU kernels (runs before versions.cpu_kernels); this machine's "
                f"are {here}. A bit-for-bit replay holds on the recording's kernels only: on other SIMD kernels "
                f"the IK's last bits differ and a marginal grasp can end otherwise (docs/seeds.md)")
    if not result.same_kernels:
        return (f"note: recorded on CPU kernels {result.recorded_kernels}, replayed on {here}: a bit-for-bit replay "
                f"holds on the recording's kernels only, so a difference here need not be a defect (docs/seeds.md)")
    return (f"note: recorded and replayed on the same CPU kernels {here}: this difference is not explained by the "
            f"machine; check the software versions in summary.json against this install")


def cmd_replay(args) -> int:
    """Run ``grasp-bench replay``; prints each attempt, recorded against replayed."""
    from grasp_bench.protocol.replay import replay_episode
    from grasp_bench.recording.recorder import make_recorder

    out = Path(args.out)
    recorder = make_recorder(args.record, out)
    result = replay_episode(Path(args.run), args.scene, args.seed, attempt=args.attempt,
                            rerun_policy=args.rerun_policy, recorder=recorder)
    print(f"replay of {args.run} scene {args.scene} seed {args.seed} from the {result.source}:")
    for a in result.attempts:
        replayed = a.replayed["outcome"] if a.replayed else "-"
        verdict = "reproduced" if not a.differences else "DIFFERS: " + "; ".join(a.differences[:4])
        print(f"  attempt {a.attempt}: recorded {a.recorded['outcome']}, replayed {replayed} ({verdict})")
        if a.replayed is not None and a.replayed["outcome"] != "success":
            print(f"    {_facts(a.replayed)}")
    if not result.reproduced:
        print(_kernels_note(result))
    for member in (recorder.members if recorder is not None else []):
        for path in member.paths:
            print(f"recording: {path}")
    return EXIT_OK if result.reproduced else EXIT_DIFFERS


def add_replay_parser(sub) -> None:
    p = sub.add_parser("replay", help="rebuild one recorded episode from its seed, execute it again and check that "
                                      "it gives the recorded attempts; optionally record it")
    p.add_argument("run", metavar="RUN", help="a result folder written by `grasp-bench evaluate`")
    p.add_argument("--scene", type=int, required=True, help="scene index of the episode")
    p.add_argument("--seed", type=int, required=True, help="evaluation seed of the episode")
    p.add_argument("--attempt", type=int, default=None, metavar="N",
                   help="stop after attempt N (0-based; the attempts before it are replayed to rebuild the state)")
    p.add_argument("--rerun-policy", action="store_true",
                   help="ask the run's policy again instead of replaying the grasps the rows carry "
                        "(rows written before they carried grasps always use the policy)")
    add_record_argument(p)
    p.add_argument("--out", default="replays", help="folder for the recordings (default: ./replays)")
    p.set_defaults(func=cmd_replay)
