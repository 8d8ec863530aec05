"""What a policy sees: one camera frame. Plain data, no simulator imports.

``Observation.from_gym`` and ``Observation.to_gym`` convert between it and the ClutterClear envs' Gym
observation dict; ``grasp_bench.envs.gym_policy.GymPolicy`` wraps a policy to act on the dict.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from grasp_bench.workspace import Workspace


@dataclass(frozen=True)
class CameraIntrinsics:
    """Pinhole intrinsics of a depth camera (pixels); the image is ``width`` x ``height``."""

    width: int
    height: int
    fx: float
    fy: float
    cx: float
    cy: float

    @property
    def K(self) -> np.ndarray:
        """The 3 x 3 intrinsic matrix."""
        return np.array([[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]])


@dataclass(frozen=True)
class Observation:
    """One frame as a policy receives it.

    depth: H x W float32, metres along the camera z axis, 0 = no return.
    rgb: H x W x 3 uint8.
    intrinsics: the camera's pinhole model.
    T_world_camera: 4 x 4, maps camera-frame (OpenCV) points into the world frame (z up, table at z = 0).
    privileged: ground truth for oracle policies only (segmentation, object poses); empty for others.
    workspace: the table region the scene's objects lie in (world frame); policies crop the cloud with it
      rather than with constants of their own. Defaults to the benchmark's workspace.
    """

    depth: np.ndarray
    rgb: np.ndarray
    intrinsics: CameraIntrinsics
    T_world_camera: np.ndarray
    privileged: dict = field(default_factory=dict)
    workspace: Workspace = field(default_factory=Workspace)

    @classmethod
    def from_gym(cls, obs: dict, privileged: dict | None = None) -> "Observation":
        """The Observation of a ClutterClear Gym observation dict (depth, rgb, K, T_world_camera and
        ``workspace``, a ``Workspace.as_array()`` vector; the default workspace where the dict has none);
        ``privileged`` is the env's ``info["privileged"]`` for oracle policies, None for the rest."""
        depth = obs["depth"]
        K = np.asarray(obs["K"], dtype=np.float64)
        intrinsics = CameraIntrinsics(width=int(depth.shape[1]), height=int(depth.shape[0]), fx=float(K[0, 0]),
                                      fy=float(K[1, 1]), cx=float(K[0, 2]), cy=float(K[1, 2]))
        return cls(depth=depth, rgb=obs["rgb"], intrinsics=intrinsics,
                   T_world_camera=np.array(obs["T_world_camera"], dtype=np.float64),
                   privileged=dict(privileged) if privileged else {},
                   workspace=Workspace.from_array(obs["workspace"]) if "workspace" in obs else Workspace())

    def to_gym(self) -> dict:
        """The ClutterClear Gym observation dict of this frame (the inverse of ``from_gym``; the
        privileged ground truth stays out, as the env keeps it in ``info``): ``depth`` H x W float32,
        ``rgb`` H x W x 3 uint8, ``K`` 3 x 3, ``T_world_camera`` 4 x 4 and ``workspace`` (6 float64),
        every array a fresh copy."""
        return {
            "depth": np.array(self.depth, dtype=np.float32),
            "rgb": np.array(self.rgb, dtype=np.uint8),
            "K": self.intrinsics.K,
            "T_world_camera": np.array(self.T_world_camera, dtype=np.float64),
            "workspace": self.workspace.as_array(),
        }
