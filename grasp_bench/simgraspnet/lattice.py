"""The grasps a GraspNet-style head can express: 300 template approach views in the camera frame x 12
in-plane angle bins, centred on an observed point.

GSNet, EconomicGrasp and FineGrasp pick, per seed (an observed cloud point), one of 300 template views
(``grasp_views(300)``, fixed in the camera frame) and one of 12 angle bins of 15 degrees; their training
targets are the object-frame labels re-indexed to the nearest template (``train.view_matching``). A label
grasp therefore reaches the robot rotated by the distance to its nearest template (up to about 6 degrees
of approach and 7.5 degrees in plane) and shifted to the seed (up to ``LABEL_RADIUS_M``). ``snap_grasps``
applies that same quantisation to any world-frame grasp, so that its cost can be measured in the closed
loop (the ``labels`` policy's ``snap`` option).
"""

from __future__ import annotations

import numpy as np

from grasp_bench.grasp import approach_to_rotation
from grasp_bench.policies.neural.ops import grasp_views

__all__ = ["NUM_TEMPLATE_VIEWS", "snap_rotations", "snap_centres"]

NUM_TEMPLATE_VIEWS = 300
_ANGLE_BIN = np.pi / 12


def snap_rotations(R_world: np.ndarray, T_world_camera: np.ndarray) -> np.ndarray:
    """N x 3 x 3 world-frame grasp rotations (x = approach, y = closing) moved to the nearest expressible
    one: the template view nearest the approach in the camera frame, then the nearest 15-degree in-plane
    bin of that template's frame (the jaws are symmetric, so bins are taken modulo 180 degrees)."""
    R_world = np.asarray(R_world, dtype=np.float64).reshape(-1, 3, 3)
    T = np.asarray(T_world_camera, dtype=np.float64)
    R_cam = np.einsum("ji,njk->nik", T[:3, :3], R_world)  # R_camera_world @ R_world
    views = grasp_views(NUM_TEMPLATE_VIEWS).astype(np.float64)
    t = np.argmax(-R_cam[:, :, 0] @ views.T, axis=1)  # the network's approach is minus its view
    frame0 = approach_to_rotation(-views[t], 0.0)
    closing = R_cam[:, :, 1]
    theta = np.arctan2(np.einsum("ij,ij->i", closing, frame0[:, :, 2]), np.einsum("ij,ij->i", closing, frame0[:, :, 1]))
    k = np.round(theta / _ANGLE_BIN).astype(np.int64) % 12
    snapped_cam = approach_to_rotation(-views[t], k * _ANGLE_BIN)
    return np.einsum("ij,njk->nik", T[:3, :3], snapped_cam)


def snap_centres(centres_world: np.ndarray, cloud_world: np.ndarray) -> np.ndarray:
    """N x 3 grasp centres (world, m) moved to their nearest observed cloud point, as a network grasps at
    a seed of the cloud rather than at a label point."""
    from scipy.spatial import cKDTree

    centres_world = np.asarray(centres_world, dtype=np.float64).reshape(-1, 3)
    if len(centres_world) == 0 or len(cloud_world) == 0:
        return centres_world.copy()
    _, nn = cKDTree(cloud_world).query(centres_world, k=1)
    return np.asarray(cloud_world, dtype=np.float64)[nn]
