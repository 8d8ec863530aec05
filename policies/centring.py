"""Centre a grasp's jaws on the object between them, as seen in the depth cloud.

GraspNet-1Billion's grasps (and so every SimGraspNet label and every network output here) put the
gripper's centre on a surface point of the object: the closing line passes through that point, which is
itself one contact, and the width reaches symmetrically to the far contact (``labels.evaluate_grasps``).
The Franka Hand closes both fingers together, so the near finger meets the object first and pushes it
sideways by up to half the width before the far finger arrives. A lying marker or lip balm rolls away
from that push: replaying the labels on the delicate suite, 9 of 93 attempts closed on nothing
(``empty_close``) and 8 slipped (docs/neural_collapse.md). This refinement moves each grasp along its
closing axis to the middle of the observed points inside its jaws, where the closed jaws would hold the
object. It reads only the depth cloud, so it is a fair post-processing step for any policy.

Measured, it did not pay: replaying the labels with it lowered success on delicate scene 1 from 23/31 to
13/24 (the partial cloud's extent is not the object's, and neighbours inside the open jaws pull the centre
off), so the policies keep it as an option, off by default.
"""

from __future__ import annotations

import numpy as np

from grasp_bench.grasp import WIDTH, GraspSet

__all__ = ["centre_on_cloud"]


def centre_on_cloud(grasps: GraspSet, points: np.ndarray, pad_length_m: float = 0.0185,
                    pad_half_height_m: float = 0.00875, min_points: int = 3, fit_width: bool = False) -> GraspSet:
    """The grasps shifted along their closing axes to the middle of the cloud ``points`` (N x 3, the
    grasps' frame, table removed, metres) that lie inside the open jaws.

    A point is inside when, in the grasp frame (x approach, y closing, z height), it lies within half the
    width along y, within ``pad_half_height_m`` along z, and along x between the fingertips (``depth``)
    and ``pad_length_m`` behind them: where the pads close. The shift is at most half the width; a grasp
    with fewer than ``min_points`` points inside keeps its place. With ``fit_width`` the width becomes the
    extent of those points along the closing axis, so the centred jaws (width plus the executor's margin)
    stay inside the region the original width swept: the collision test made there still holds."""
    if len(grasps) == 0 or len(points) == 0:
        return grasps
    from scipy.spatial import cKDTree

    pts = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    tree = cKDTree(pts)
    arr = grasps.array.copy()
    R, t, w, d = grasps.rotations, grasps.translations, grasps.widths, grasps.depths
    # Every point the pads can sweep lies within this radius of the grasp centre.
    radius = np.sqrt((w / 2) ** 2 + (np.abs(d) + pad_length_m) ** 2 + pad_half_height_m ** 2)
    for i, near in enumerate(tree.query_ball_point(t, radius)):
        if len(near) < min_points:
            continue
        local = (pts[near] - t[i]) @ R[i]  # rows are R^T (p - t)
        inside = ((np.abs(local[:, 1]) <= w[i] / 2) & (np.abs(local[:, 2]) <= pad_half_height_m)
                  & (local[:, 0] <= d[i]) & (local[:, 0] >= d[i] - pad_length_m))
        if inside.sum() < min_points:
            continue
        y = local[inside, 1]
        shift = float(np.clip((y.min() + y.max()) / 2, -w[i] / 2, w[i] / 2))
        arr[i, 13:16] = t[i] + shift * R[i][:, 1]
        if fit_width:
            arr[i, WIDTH] = float(min(y.max() - y.min(), w[i]))
    return GraspSet(arr)
