"""Step 3 of the paper's semantic pipeline, in one place: keep the grasps that fall inside the mask.

The test is on the grasp centre: the GraspNet-1B translation ``t`` of each grasp (the point between the
fingers on the approach axis, camera frame), projected with the camera's intrinsics, must land on a mask
pixel. The centre rather than the contact points, because that is what the paper's pipeline can do with
a mask and a grasp (FineGrasp §III-E: "grasp candidates are filtered, retaining only those within the
semantic mask") and what a real robot can do: the contact points need the object's surface, which only
the simulator knows. A grasp behind the camera or outside the image is outside the mask.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from grasp_bench.errors import ConfigError
from grasp_bench.grasp import GraspSet

__all__ = ["FALLBACKS", "MaskFilterResult", "filter_grasps", "grasp_pixels"]

FALLBACKS = ("none", "unfiltered")
"""What runs when no grasp is in the mask: ``none`` executes nothing (the trial fails as
``no_grasp_in_mask``); ``unfiltered`` executes the policy's whole set (the row says so)."""


@dataclass(frozen=True, eq=False)
class MaskFilterResult:
    """The grasps kept, and the counts a row records."""

    kept: GraspSet
    """The grasps whose centre is in the mask, in their original (score) order."""
    indices: np.ndarray
    """Their positions in the input set (ints, ascending)."""
    n_total: int
    """Grasps proposed."""

    def to_dict(self) -> dict:
        """JSON-able counts for the row."""
        return {"n_proposed": self.n_total, "n_in_mask": int(len(self.indices))}


def grasp_pixels(grasps: GraspSet, K: np.ndarray) -> np.ndarray:
    """N x 2 int pixel (u, v) of each grasp centre (camera frame, OpenCV), rounded to the nearest pixel
    centre; (-1, -1) for a centre at or behind the camera plane."""
    t = grasps.translations
    z = t[:, 2]
    out = np.full((len(grasps), 2), -1, dtype=np.int64)
    front = z > 1e-9
    uvw = t[front] @ np.asarray(K, float).T
    out[front] = np.rint(uvw[:, :2] / uvw[:, 2:3]).astype(np.int64)
    return out


def filter_grasps(grasps: GraspSet, mask: np.ndarray, K: np.ndarray) -> MaskFilterResult:
    """The grasps of ``grasps`` (camera frame) whose centre projects, through ``K`` (3 x 3), onto a True
    pixel of ``mask`` (H x W bool, same camera)."""
    mask = np.asarray(mask)
    if mask.ndim != 2 or mask.dtype != bool:
        raise ConfigError(f"the grounding mask must be an H x W bool array, got {mask.dtype} {mask.shape}")
    uv = grasp_pixels(grasps, K)
    h, w = mask.shape
    inside = (uv[:, 0] >= 0) & (uv[:, 0] < w) & (uv[:, 1] >= 0) & (uv[:, 1] < h)
    keep = np.zeros(len(grasps), bool)
    keep[inside] = mask[uv[inside, 1], uv[inside, 0]]
    indices = np.flatnonzero(keep)
    return MaskFilterResult(kept=grasps[indices], indices=indices, n_total=len(grasps))
