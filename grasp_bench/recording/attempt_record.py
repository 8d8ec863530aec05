"""What an attempt row keeps so the attempt can be replayed and looked at: plain data, no simulator.

Three blocks join the row (``AttemptResult.record``), beside the fields rows always had:
- ``proposals``: the grasps the executor examined (the policy's top ``executor.max_candidates`` by score,
  best first), camera frame, exact: float64 GraspNet-1B rows, base64 of little-endian bytes, so a replay
  feeds the executor bit-identical input; plus their original indices and rounded scores to read;
- ``grasp``: the executed grasp, world frame (GraspNet gripper frame pose, width, height, depth, score,
  rank) and the TCP pose the hand was sent to (after the table-clearance shift and hand flip);
- ``failed_phase`` and ``physics``: the phase the attempt failed in (None on success) and the facts that
  decided the outcome (finger contacts and normal forces after the close, how far the objects rose).
Rows written before these blocks existed simply lack them; readers use ``.get``.
"""

from __future__ import annotations

import base64
from collections.abc import Sequence

import numpy as np

from grasp_bench.errors import ResultsError
from grasp_bench.grasp import GRASP_ARRAY_LEN, GraspSet

__all__ = ["PHASES", "decode_proposals", "encode_proposals", "finger_contacts", "grasp_record", "pose_list", "top_ranked"]

PHASES = ("plan", "filter", "pregrasp", "approach", "close", "lift", "hold")
"""Where an attempt can fail, in order: the policy's call, the feasibility filter, the pre-grasp pose,
the straight approach, the close, the lift, the hold."""

_POSE_DECIMALS = 6
"""Poses in rows are rounded to the micrometre: readable, and far below any physical tolerance."""


def top_ranked(grasps: GraspSet, k: int) -> np.ndarray:
    """Indices of the ``k`` best grasps by score, best first, ties in their given order (the order the
    executor's filter examines them in)."""
    return np.argsort(-grasps.scores, kind="stable")[:k]


def encode_proposals(grasps: GraspSet, ranked: np.ndarray) -> dict:
    """The examined grasps ``grasps[ranked]`` (camera frame) as a JSON-able block; exact float64."""
    rows = np.ascontiguousarray(grasps.array[ranked], dtype="<f8")
    return {
        "frame": "camera",
        "count": int(len(ranked)),
        "index": [int(i) for i in ranked],
        "scores": [round(float(s), 4) for s in rows[:, 0]],
        "rows_f64_b64": base64.b64encode(rows.tobytes()).decode("ascii"),
    }


def decode_proposals(block: dict) -> GraspSet:
    """The GraspSet of a ``proposals`` block (camera frame, best first), bit-identical to what was
    examined; raises ResultsError when the block is damaged."""
    try:
        raw = base64.b64decode(block["rows_f64_b64"], validate=True)
        rows = np.frombuffer(raw, dtype="<f8").reshape(int(block["count"]), GRASP_ARRAY_LEN)
    except (KeyError, ValueError, TypeError) as exc:
        raise ResultsError(f"an attempt row's proposals block is damaged ({exc}); the row cannot be replayed "
                           f"from its grasps: replay with --rerun-policy") from exc
    return GraspSet(rows.astype(np.float64))


def pose_list(T: np.ndarray) -> list[list[float]]:
    """A 4 x 4 pose as nested lists rounded to the micrometre (rows' and recordings' format)."""
    return [[round(float(v), _POSE_DECIMALS) for v in row] for row in np.asarray(T)]


def grasp_record(grasp_world: GraspSet, rank: int, T_world_tcp: np.ndarray, opening_m: float) -> dict:
    """The executed grasp (one world-frame row), its rank in the policy's set and the TCP pose it ran with."""
    return {
        "rank": int(rank),
        "score": round(float(grasp_world.scores[0]), 6),
        "width_m": round(float(grasp_world.widths[0]), 6),
        "height_m": round(float(grasp_world.heights[0]), 6),
        "depth_m": round(float(grasp_world.depths[0]), 6),
        "T_world_grasp": pose_list(grasp_world.poses()[0]),
        "T_world_tcp": pose_list(T_world_tcp),
        "opening_m": round(float(opening_m), 6),
    }


def finger_contacts(contacts: Sequence[Sequence[tuple[object, float]]], finger_ids: Sequence[object],
                    indices: Sequence[int]) -> dict:
    """Per finger ("left", "right"): contact points with objects, their summed normal force (N) and the
    scene indices touched. ``contacts[k]`` are (robot link, force) pairs with object ``indices[k]``."""
    out = {}
    for side, link in zip(("left", "right"), finger_ids):
        points, force, touched = 0, 0.0, []
        for index, pairs in zip(indices, contacts):
            mine = [f for lk, f in pairs if lk == link]
            if mine:
                points += len(mine)
                force += sum(mine)
                touched.append(int(index))
        out[side] = {"points": points, "force_n": round(force, 4), "objects": touched}
    return out
