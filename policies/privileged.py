"""The ground truth a privileged policy reads from ``observation.privileged``, checked once for all of them."""

from __future__ import annotations

import numpy as np

from grasp_bench.errors import PolicyError

__all__ = ["object_poses_and_meshes"]


def object_poses_and_meshes(privileged: dict, who: str) -> tuple[dict, dict]:
    """``({scene index: 4 x 4 T_world_object float64}, {scene index: visual mesh path})`` from the
    privileged state, keys as given. ``who`` names the policy in the errors: a missing key, a pose
    without a mesh, or a pose that is not a finite 4 x 4 matrix is a PolicyError that says what to pass."""
    for key in ("object_poses", "object_meshes"):
        if key not in privileged:
            raise PolicyError(
                f"{who} needs observation.privileged[{key!r}] (object_poses: {{scene index: 4x4 "
                "T_world_object}, object_meshes: {scene index: OBJ path}); run it through an env that "
                "fills privileged state for policies with requires_privileged = True"
            )
    poses, paths = privileged["object_poses"], privileged["object_meshes"]
    missing = sorted(set(poses) - set(paths), key=str)
    if missing:
        raise PolicyError(f"privileged['object_meshes'] lacks the objects {missing} that object_poses lists")
    checked = {}
    for index, T in poses.items():
        T = np.asarray(T, dtype=np.float64)
        if T.shape != (4, 4) or not np.all(np.isfinite(T)):
            raise PolicyError(f"privileged['object_poses'][{index!r}] is not a finite 4 x 4 pose")
        checked[index] = T
    return checked, dict(paths)
