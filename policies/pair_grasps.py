"""Parallel-jaw grasps from antipodal contact pairs, in the world frame (z up, table top at z = 0).

Shared by the analytic policies: given two contact points, the closing axis is their direction, the grasp
centre their midpoint, and the approach is one of a fan of directions perpendicular to the closing axis,
starting from the most top-down one (world -z projected off the closing axis) and tilted about the
closing axis. The fingertips are placed so that the pads (``pad_length_m`` behind the tips) are centred
on the contacts, and raised if that would put a fingertip corner below ``table_clearance_m``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from grasp_bench.pointcloud import GripperGeometry

__all__ = ["PairGrasps", "diverse_top_k", "grasps_from_contact_pairs", "tilt_angles"]

_DOWN = np.array([0.0, 0.0, -1.0])


@dataclass(frozen=True)
class PairGrasps:
    """M grasp candidates (world frame) built from contact pairs; ``pair`` indexes the input pairs."""

    rotations: np.ndarray  # M x 3 x 3, columns: approach, closing, height
    translations: np.ndarray  # M x 3 grasp points t (fingertips at t + depth * approach)
    widths: np.ndarray  # M, jaw opening (m)
    depths: np.ndarray  # M (m)
    pair: np.ndarray  # M, index of the contact pair
    verticality: np.ndarray  # M, -approach_z in [0, 1]: 1 = straight down

    def __len__(self) -> int:
        return int(self.pair.shape[0])


def tilt_angles(num_approaches: int, max_tilt_deg: float) -> np.ndarray:
    """Tilts (rad) about the closing axis: 0 first, then alternating +-, up to ``max_tilt_deg``."""
    n = max(int(num_approaches), 1)
    if n == 1 or max_tilt_deg <= 0:
        return np.zeros(1)
    steps = np.linspace(0.0, np.deg2rad(max_tilt_deg), (n + 1) // 2 + (n + 1) % 2)[1:]
    angles = [0.0]
    for s in steps:
        angles += [s, -s]
    return np.asarray(angles[:n])


def grasps_from_contact_pairs(
    p1: np.ndarray,
    p2: np.ndarray,
    geometry: GripperGeometry,
    tilts_rad: np.ndarray,
    width_margin_m: float,
    max_width_m: float,
    table_clearance_m: float,
    top_z: np.ndarray | float | None = None,
    min_depth_m: float = 0.01,
    max_depth_m: float = 0.03,
    max_closing_slope: float = 0.5,
) -> PairGrasps:
    """Grasp candidates for contact pairs ``p1``/``p2`` (K x 3 world points), ``len(tilts_rad)`` per pair.

    A pair is dropped when its closing axis rises more than ``max_closing_slope`` (sine of the angle to
    the table plane) or when even fingertips at the contacts would go below the table; a candidate is
    dropped when its approach points upwards. ``top_z`` (per pair or scalar) is the local top of the
    object: the grasp point is put there (depth clipped to [min_depth_m, max_depth_m])."""
    p1 = np.asarray(p1, dtype=np.float64).reshape(-1, 3)
    p2 = np.asarray(p2, dtype=np.float64).reshape(-1, 3)
    k = p1.shape[0]
    tilts = np.asarray(tilts_rad, dtype=np.float64).reshape(-1)
    diff = p2 - p1
    dist = np.linalg.norm(diff, axis=1)
    y = diff / np.maximum(dist, 1e-12)[:, None]
    mid = (p1 + p2) / 2
    width = np.minimum(dist + width_margin_m, max_width_m)
    top = mid[:, 2] if top_z is None else np.broadcast_to(np.asarray(top_z, dtype=np.float64), (k,))

    a0 = _DOWN - y * y[:, 2:3] * _DOWN[2]
    a0_norm = np.linalg.norm(a0, axis=1)
    ok_pair = (np.abs(y[:, 2]) <= max_closing_slope) & (dist <= max_width_m) & (dist > 0) & (a0_norm > 1e-6)
    a0 = a0 / np.maximum(a0_norm, 1e-12)[:, None]
    b = np.cross(a0, y)

    # Candidates: pair-major, tilt-minor.
    pi = np.repeat(np.arange(k), len(tilts))
    phi = np.tile(tilts, k)
    a = np.cos(phi)[:, None] * a0[pi] + np.sin(phi)[:, None] * b[pi]
    yy = y[pi]
    zz = np.cross(a, yy)
    R = np.stack([a, yy, zz], axis=2)

    fw, h = geometry.finger_width_m, geometry.height_m
    w = width[pi]
    # Lowest fingertip corner relative to the fingertip centre f = mid + delta * a.
    corner_drop = np.abs(yy[:, 2]) * (w / 2 + fw) + np.abs(zz[:, 2]) * (h / 2)
    room = mid[pi, 2] - table_clearance_m - corner_drop  # how far below mid the fingertip may go
    down = -a[:, 2]
    with np.errstate(divide="ignore", invalid="ignore"):
        delta_table = np.where(down > 1e-6, room / down, np.where(room >= 0, np.inf, -np.inf))
    delta = np.minimum(geometry.pad_length_m / 2, delta_table)
    # delta < 0: the fingertips stop short of the contacts; allow a little, as the pads are compliant.
    ok = ok_pair[pi] & (down > 0.0) & (delta >= -0.25 * geometry.pad_length_m)
    delta = np.where(ok, delta, 0.0)
    tip = mid[pi] + delta[:, None] * a
    rise = np.maximum(top[pi] - mid[pi, 2], 0.0) / np.maximum(down, 0.5)
    depth = np.clip(delta + rise, min_depth_m, max_depth_m)
    t = tip - depth[:, None] * a
    return PairGrasps(
        rotations=R[ok],
        translations=t[ok],
        widths=w[ok],
        depths=depth[ok],
        pair=pi[ok],
        verticality=np.clip(down[ok], 0.0, 1.0),
    )


def diverse_top_k(scores: np.ndarray, groups: np.ndarray, k: int, min_per_group: int = 5) -> np.ndarray:
    """Indices of ``k`` grasps, highest scores first, keeping the best ``max(k // groups, min_per_group)``
    of every group (object) before the remaining places go to the best of the rest. The result is sorted
    by score, so ranking is unchanged; only which grasps make the cut is. Ties keep the input order."""
    scores = np.asarray(scores, dtype=np.float64)
    order = np.argsort(-scores, kind="stable")
    if len(order) <= k:
        return order
    g = np.asarray(groups)[order]
    _, inverse = np.unique(g, return_inverse=True)
    quota = max(k // max(int(inverse.max()) + 1, 1), min_per_group)
    # Rank of each grasp within its group, in score order.
    rank = np.empty(len(order), dtype=np.int64)
    by_group = np.argsort(inverse, kind="stable")
    starts = np.r_[0, np.flatnonzero(np.diff(inverse[by_group])) + 1]
    counts = np.diff(np.r_[starts, len(order)])
    rank[by_group] = np.arange(len(order)) - np.repeat(starts, counts)
    first = order[rank < quota][:k]
    rest = order[rank >= quota][: k - len(first)]
    chosen = np.concatenate([first, rest])
    return chosen[np.argsort(-scores[chosen], kind="stable")]
