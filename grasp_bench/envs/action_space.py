"""The env's action space: a variable-length set of GraspNet-1Billion grasp rows in the camera frame.

An element is an N x 17 float64 array (``grasp_bench.grasp``: ``[score, width, height, depth, R (9,
row-major), t (3), object_id]``), any N >= 0, the layout every policy's ``GraspSet.array`` already has.
``contains`` is exactly the env's own check of an action (finite values, orthonormal rotations with
det +1, widths within ``[0, 0.1]`` m), so a policy's output is in the space whenever the env executes it.

Why a custom space rather than a padded Box with a validity mask: no Box can sample orthonormal
rotations, and a mask would make every policy pad its rows to a fixed count. Gymnasium supports
variable-length custom spaces the way it supports its own ``Sequence`` and ``Graph``: ``check_env``
and the env checker accept them, and a vector env batches one as a ``Tuple`` of per-env copies, so
``vec_env.step`` takes a tuple of N_i x 17 arrays (``vec_env.action_space.sample()`` gives one).
"""

from __future__ import annotations

from typing import Any

import numpy as np
from gymnasium.spaces import Space

from grasp_bench.errors import GraspBenchError
from grasp_bench.grasp import GRASP_ARRAY_LEN, MAX_WIDTH_M, GraspSet, approach_to_rotation
from grasp_bench.workspace import Workspace

SAMPLE_MAX_ROWS = 8
"""Most rows ``GraspRows.sample`` draws when no row count is given (a short, quick-to-execute set)."""


def as_grasp_set(action: Any) -> GraspSet:
    """The GraspSet of an action (a GraspSet or an N x 17 array), validated; raises PolicyError (or the
    ValueError / TypeError of a value that is no array) naming the first problem."""
    grasps = action if isinstance(action, GraspSet) else GraspSet(np.asarray(action, dtype=np.float64))
    grasps.validate()
    return grasps


class GraspRows(Space[np.ndarray]):
    """N x 17 GraspNet-1B grasp rows (camera frame), any N >= 0 up to ``max_grasps`` (None: no cap).

    ``sample(mask=n)`` draws ``n`` valid grasps (default: 1 to ``SAMPLE_MAX_ROWS``, uniformly) that the
    robot can attempt: centres uniform in ``workspace`` above the table, approaches from the upper
    hemisphere (pointing down), in-plane angle uniform, widths uniform within the Franka Hand's stroke
    (0-0.08 m), depths 0.01-0.04 m, scores uniform in [0, 1), object id -1, all expressed in the camera
    frame of ``T_world_camera``.
    """

    def __init__(self, T_world_camera: np.ndarray, workspace: Workspace | None = None,
                 max_grasps: int | None = None, seed: int | np.random.Generator | None = None):
        self.T_world_camera = np.array(T_world_camera, dtype=np.float64)
        self.workspace = workspace if workspace is not None else Workspace()
        self.max_grasps = max_grasps
        super().__init__(shape=None, dtype=np.float64, seed=seed)

    @property
    def is_np_flattenable(self) -> bool:
        return False  # the row count varies

    def sample(self, mask: Any = None, probability: Any = None) -> np.ndarray:
        """``mask``: the number of rows to draw (an int), or None for 1 to ``SAMPLE_MAX_ROWS``."""
        if probability is not None:
            raise ValueError("GraspRows.sample takes no probability")
        rng = self.np_random
        cap = SAMPLE_MAX_ROWS if self.max_grasps is None else max(1, min(SAMPLE_MAX_ROWS, self.max_grasps))
        n = int(rng.integers(1, cap + 1)) if mask is None else int(mask)
        if n < 0 or (self.max_grasps is not None and n > self.max_grasps):
            raise ValueError(f"GraspRows.sample: cannot draw {n} rows (max_grasps={self.max_grasps})")
        ws = self.workspace
        centres = np.column_stack([
            ws.center_xy[0] + rng.uniform(-ws.half_extent_m, ws.half_extent_m, n),
            ws.center_xy[1] + rng.uniform(-ws.half_extent_m, ws.half_extent_m, n),
            rng.uniform(ws.z_min_m, min(ws.z_max_m, 0.05), n),
        ])
        z = -rng.random(n)
        phi = rng.uniform(0.0, 2 * np.pi, n)
        r = np.sqrt(1.0 - z**2)
        approach = np.column_stack([r * np.cos(phi), r * np.sin(phi), z])
        world = GraspSet.from_components(
            scores=rng.random(n), widths=rng.uniform(0.0, MAX_WIDTH_M, n), depths=rng.uniform(0.01, 0.04, n),
            rotations=approach_to_rotation(approach, rng.uniform(0.0, np.pi, n)) if n else np.zeros((0, 3, 3)),
            translations=centres,
        )
        return world.transformed(np.linalg.inv(self.T_world_camera)).array

    def contains(self, x: Any) -> bool:
        """True for a GraspSet or an N x 17 array the env executes (it records anything else as a
        ``policy_error`` attempt)."""
        try:
            grasps = as_grasp_set(x)
        except (GraspBenchError, ValueError, TypeError):
            return False
        return self.max_grasps is None or len(grasps) <= self.max_grasps

    def to_jsonable(self, sample_n) -> list:
        return [np.asarray(s, dtype=np.float64).tolist() for s in sample_n]

    def from_jsonable(self, sample_n: list) -> list[np.ndarray]:
        return [np.asarray(s, dtype=np.float64).reshape(-1, GRASP_ARRAY_LEN) for s in sample_n]

    def __repr__(self) -> str:
        return f"GraspRows(N x {GRASP_ARRAY_LEN}, max_grasps={self.max_grasps})"

    def __eq__(self, other: object) -> bool:
        return (isinstance(other, GraspRows) and self.max_grasps == other.max_grasps
                and self.workspace == other.workspace and np.array_equal(self.T_world_camera, other.T_world_camera))
