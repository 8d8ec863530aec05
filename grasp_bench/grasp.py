"""Grasp sets in the GraspNet-1Billion convention: plain data, no simulator imports.

A GraspSet is an N x 17 float array, one row per grasp, in the camera frame (OpenCV: x right, y down,
z forward), metres and radians:

    [score, width, height, depth, R (3x3, row-major, 9 values), t (3), object_id]

The gripper frame of a grasp has x = approach direction, y = closing (width) direction, z = finger
height. ``t`` is the grasp point; the fingertips reach ``t + depth * x`` (graspnetAPI's
ModelFreeCollisionDetector places the fingers over ``depth - 0.06 < x < depth``). ``object_id`` is -1
when unknown. The layout matches graspnetAPI's ``GraspGroup.grasp_group_array`` (GRASP_ARRAY_LEN = 17).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from grasp_bench.errors import PolicyError

GRASP_ARRAY_LEN = 17
SCORE, WIDTH, HEIGHT, DEPTH = 0, 1, 2, 3
ROTATION = slice(4, 13)
TRANSLATION = slice(13, 16)
OBJECT_ID = 16

# Franka Hand stroke: two fingers of 0-0.04 m each (franka_description finger joint limits).
MAX_WIDTH_M = 0.08


@dataclass(frozen=True)
class GraspSet:
    """A ranked set of parallel-jaw grasps in the camera frame (GraspNet-1B 17-column rows)."""

    array: np.ndarray

    def __post_init__(self) -> None:
        arr = np.asarray(self.array, dtype=np.float64)
        if arr.ndim == 1 and arr.size == 0:
            arr = arr.reshape(0, GRASP_ARRAY_LEN)
        if arr.ndim != 2 or arr.shape[1] != GRASP_ARRAY_LEN:
            raise PolicyError(
                f"a GraspSet needs an N x {GRASP_ARRAY_LEN} array "
                f"[score, width, height, depth, R(9), t(3), object_id]; got shape {np.shape(self.array)}"
            )
        object.__setattr__(self, "array", arr)

    # -- construction ---------------------------------------------------------------------------
    @classmethod
    def empty(cls) -> "GraspSet":
        """A set with no grasps."""
        return cls(np.zeros((0, GRASP_ARRAY_LEN)))

    @classmethod
    def from_components(
        cls,
        scores: np.ndarray,
        widths: np.ndarray,
        depths: np.ndarray,
        rotations: np.ndarray,
        translations: np.ndarray,
        heights: np.ndarray | float = 0.02,
        object_ids: np.ndarray | float = -1,
    ) -> "GraspSet":
        """Build a set from per-grasp arrays (rotations N x 3 x 3, translations N x 3, metres)."""
        scores = np.asarray(scores, dtype=np.float64).reshape(-1)
        n = scores.shape[0]
        arr = np.zeros((n, GRASP_ARRAY_LEN))
        arr[:, SCORE] = scores
        arr[:, WIDTH] = np.broadcast_to(np.asarray(widths, dtype=np.float64).reshape(-1), (n,))
        arr[:, HEIGHT] = np.broadcast_to(np.asarray(heights, dtype=np.float64).reshape(-1), (n,))
        arr[:, DEPTH] = np.broadcast_to(np.asarray(depths, dtype=np.float64).reshape(-1), (n,))
        arr[:, ROTATION] = np.asarray(rotations, dtype=np.float64).reshape(n, 9)
        arr[:, TRANSLATION] = np.asarray(translations, dtype=np.float64).reshape(n, 3)
        arr[:, OBJECT_ID] = np.broadcast_to(np.asarray(object_ids, dtype=np.float64).reshape(-1), (n,))
        return cls(arr)

    # -- views ----------------------------------------------------------------------------------
    def __len__(self) -> int:
        return int(self.array.shape[0])

    def __getitem__(self, index) -> "GraspSet":
        return GraspSet(np.atleast_2d(self.array[index]).reshape(-1, GRASP_ARRAY_LEN))

    @property
    def scores(self) -> np.ndarray:
        return self.array[:, SCORE]

    @property
    def widths(self) -> np.ndarray:
        """Jaw opening (m)."""
        return self.array[:, WIDTH]

    @property
    def heights(self) -> np.ndarray:
        return self.array[:, HEIGHT]

    @property
    def depths(self) -> np.ndarray:
        """How far the fingertips reach past the grasp point along the approach axis (m)."""
        return self.array[:, DEPTH]

    @property
    def rotations(self) -> np.ndarray:
        """N x 3 x 3; columns are the gripper's approach, closing and height axes in the camera frame."""
        return self.array[:, ROTATION].reshape(-1, 3, 3)

    @property
    def translations(self) -> np.ndarray:
        """N x 3 grasp points (m, camera frame)."""
        return self.array[:, TRANSLATION]

    @property
    def object_ids(self) -> np.ndarray:
        return self.array[:, OBJECT_ID]

    def poses(self) -> np.ndarray:
        """N x 4 x 4 homogeneous poses T_camera_grasp."""
        T = np.tile(np.eye(4), (len(self), 1, 1))
        T[:, :3, :3] = self.rotations
        T[:, :3, 3] = self.translations
        return T

    # -- operations -----------------------------------------------------------------------------
    def sorted(self) -> "GraspSet":
        """Highest score first; ties keep their order (stable), so ranking is deterministic."""
        order = np.argsort(-self.scores, kind="stable")
        return GraspSet(self.array[order])

    def nms(self, translation_m: float = 0.03, rotation_rad: float = np.pi / 6) -> "GraspSet":
        """Greedy non-maximum suppression, best score first: a grasp is dropped when a kept one lies within
        ``translation_m`` (m, centre distance) and ``rotation_rad`` (rad, the angle of the relative
        rotation) of it. The defaults are GraspNet-1Billion's evaluation thresholds (3 cm, 30 deg; graspnetAPI
        ``eval_scene``). Returns the kept grasps, sorted; any frame (both tests are frame-invariant)."""
        ranked = self.sorted()
        t, R = ranked.translations, ranked.rotations
        # relative angle from the trace: cos(theta) = (tr(Ri^T Rj) - 1) / 2
        cos_limit = np.cos(rotation_rad)
        kept: list[int] = []
        for i in range(len(ranked)):
            if kept:
                k = np.asarray(kept)
                near = np.linalg.norm(t[k] - t[i], axis=1) < translation_m
                if near.any():
                    trace = np.einsum("nij,ij->n", R[k[near]], R[i])
                    if ((trace - 1.0) / 2.0 > cos_limit).any():
                        continue
            kept.append(i)
        return GraspSet(ranked.array[np.asarray(kept, dtype=int)]) if kept else GraspSet.empty()

    def transformed(self, T_new_camera: np.ndarray) -> "GraspSet":
        """The same grasps expressed in another frame: rows' R and t mapped by the 4x4 ``T_new_camera``."""
        T = np.asarray(T_new_camera, dtype=np.float64)
        arr = self.array.copy()
        arr[:, ROTATION] = np.einsum("ij,njk->nik", T[:3, :3], self.rotations).reshape(-1, 9)
        arr[:, TRANSLATION] = self.translations @ T[:3, :3].T + T[:3, 3]
        return GraspSet(arr)

    def validate(self, atol: float = 1e-3) -> None:
        """Raise PolicyError naming the first problem: non-finite values, non-rotations, bad widths."""
        if not np.all(np.isfinite(self.array)):
            bad = int(np.argwhere(~np.all(np.isfinite(self.array), axis=1))[0, 0])
            raise PolicyError(f"grasp row {bad} has NaN or inf values")
        R = self.rotations
        ortho = np.abs(np.einsum("nji,njk->nik", R, R) - np.eye(3)).max(axis=(1, 2)) if len(self) else np.zeros(0)
        det = np.linalg.det(R) if len(self) else np.zeros(0)
        bad_rot = np.flatnonzero((ortho > atol) | (np.abs(det - 1.0) > atol))
        if bad_rot.size:
            raise PolicyError(f"grasp row {int(bad_rot[0])} has a rotation that is not orthonormal with det +1")
        bad_w = np.flatnonzero((self.widths < 0) | (self.widths > 0.1 + 1e-9))
        if bad_w.size:
            raise PolicyError(f"grasp row {int(bad_w[0])} has width {self.widths[bad_w[0]]:.4f} m outside [0, 0.1]")

    # -- graspnetAPI interop ----------------------------------------------------------------------
    def to_graspnet_array(self) -> np.ndarray:
        """The graspnetAPI ``GraspGroup.grasp_group_array`` (float64 N x 17), camera frame."""
        return self.array.copy()

    @classmethod
    def from_graspnet_array(cls, array: np.ndarray) -> "GraspSet":
        """Wrap a graspnetAPI ``GraspGroup.grasp_group_array``; rows are kept in the given order."""
        return cls(np.array(array, dtype=np.float64))


def approach_to_rotation(approach: np.ndarray, angle: np.ndarray | float = 0.0) -> np.ndarray:
    """Rotation matrices (N x 3 x 3) from approach vectors (N x 3) and in-plane angles (rad).

    Follows graspnet-baseline's ``batch_viewpoint_params_to_matrix``: x = approach, y = (-a_y, a_x, 0)
    normalised (or (0, 1, 0) when the approach is along z), z = x cross y, then a rotation by ``angle``
    about x.
    """
    a = np.atleast_2d(np.asarray(approach, dtype=np.float64))
    n = a.shape[0]
    x = a / np.linalg.norm(a, axis=1, keepdims=True)
    y = np.stack([-x[:, 1], x[:, 0], np.zeros(n)], axis=1)
    ny = np.linalg.norm(y, axis=1)
    degenerate = ny < 1e-9
    y[degenerate] = (0.0, 1.0, 0.0)
    y /= np.linalg.norm(y, axis=1, keepdims=True)
    z = np.cross(x, y)
    R1 = np.stack([x, y, z], axis=2)
    theta = np.broadcast_to(np.asarray(angle, dtype=np.float64).reshape(-1), (n,))
    c, s = np.cos(theta), np.sin(theta)
    R2 = np.zeros((n, 3, 3))
    R2[:, 0, 0] = 1.0
    R2[:, 1, 1], R2[:, 1, 2] = c, -s
    R2[:, 2, 1], R2[:, 2, 2] = s, c
    return R1 @ R2
