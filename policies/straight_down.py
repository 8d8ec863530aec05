"""Turn near-vertical grasps straight down.

GraspNet's approach lattice (300 views on a Fibonacci sphere, ``simgraspnet.labels.grasp_rotations``,
and the same templates in the networks' view heads) has no view straight down; its nearest views are a
few degrees off. On a thin object lying flat (the 2 mm key) that tilt drops one pad corner to the
executor's table clearance and lifts the opposite one above the object's top edge, and the oracle keeps
such objects within 3 degrees of vertical (``policies/oracle.py``). Turning an approach that is already
within a few degrees of straight down onto it changes the grasp by less than the lattice's own spacing.
It reads only the grasp and the world's up direction, so any policy may apply it.
"""

from __future__ import annotations

import numpy as np

from grasp_bench.grasp import ROTATION, GraspSet

__all__ = ["straight_down"]


def straight_down(grasps_world: GraspSet, max_deg: float) -> GraspSet:
    """``grasps_world`` with every approach within ``max_deg`` (degrees) of world -z turned onto -z by the
    smallest rotation (about approach x down), the grasp point kept; the others unchanged."""
    arr = grasps_world.array.copy()
    R = grasps_world.rotations
    down = np.array([0.0, 0.0, -1.0])
    approach = R[:, :, 0]
    cos = np.clip(approach @ down, -1.0, 1.0)
    turn = np.flatnonzero((cos >= np.cos(np.radians(max_deg))) & (cos < 1.0))
    if turn.size:
        from scipy.spatial.transform import Rotation

        axis = np.cross(approach[turn], down)
        axis /= np.linalg.norm(axis, axis=1, keepdims=True)
        rot = Rotation.from_rotvec(axis * np.arccos(cos[turn])[:, None]).as_matrix()
        arr[turn, ROTATION] = (rot @ R[turn]).reshape(len(turn), 9)
    return GraspSet(arr)
