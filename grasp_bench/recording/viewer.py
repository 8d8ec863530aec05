"""A viewer camera that shows the robot: the env's ``render()`` frames and the episode videos.

The policy's D435 sees the table only (it knows nothing of the arm); this camera stands beside the
table, back and up, and draws the table, the objects and the FR3's links with the same ray caster
(``sensors/raycast.py``), so a frame depends only on the poses: deterministic for a seed.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from grasp_bench.observation import CameraIntrinsics
from grasp_bench.recording.robot_visuals import LinkVisual, robot_visuals
from grasp_bench.recording.sim_state import SimState
from grasp_bench.sensors.mount import look_at
from grasp_bench.sensors.raycast import MeshInstance, RaycastRenderer

__all__ = ["ViewerCamera", "viewer_intrinsics"]

ROBOT_SEGMENT_BASE = 1000
"""Segment ids of robot visuals start here (the table is 0, objects 1..N), so none collide."""


def viewer_intrinsics(width: int = 640, height: int = 360, horizontal_fov_deg: float = 60.0) -> CameraIntrinsics:
    """A pinhole with square pixels, the principal point at the image centre and the given field of view."""
    fx = 0.5 * width / math.tan(math.radians(horizontal_fov_deg) / 2)
    return CameraIntrinsics(width=width, height=height, fx=fx, fy=fx, cx=(width - 1) / 2, cy=(height - 1) / 2)


@dataclass
class ViewerCamera:
    """A fixed camera on the robot's right, looking at the arm and the table (world metres, OpenCV frame)."""

    visuals: list[LinkVisual]
    intrinsics: CameraIntrinsics = field(default_factory=viewer_intrinsics)
    eye: tuple[float, float, float] = (0.95, -1.05, 0.80)
    """Beside the table's far half, so the FR3 (base at the origin) and the workspace are both in view."""
    target: tuple[float, float, float] = (0.38, 0.02, 0.22)
    _renderer: RaycastRenderer = field(default_factory=RaycastRenderer, repr=False)

    @classmethod
    def for_robot(cls, description, **kwargs) -> "ViewerCamera":
        """A viewer drawing the robot of ``description`` (its resolved URDF's visuals)."""
        return cls(visuals=robot_visuals(description.urdf_path), **kwargs)

    @property
    def T_world_camera(self) -> np.ndarray:
        """4 x 4 pose of the viewer (OpenCV frame) in the world."""
        return look_at(self.eye, self.target)

    def robot_instances(self, link_poses: dict[str, np.ndarray]) -> list[MeshInstance]:
        """The robot's visuals at ``link_poses`` (links the robot lacks, e.g. the arm of a floating hand,
        are skipped)."""
        return [MeshInstance(vertices=v.vertices, triangles=v.triangles, T_world_body=link_poses[v.link],
                             segment_id=ROBOT_SEGMENT_BASE + k, rgb=v.rgb)
                for k, v in enumerate(self.visuals) if v.link in link_poses]

    def render(self, scene: list[MeshInstance], state: SimState) -> np.ndarray:
        """H x W x 3 uint8: ``scene`` (the world's table and objects) and the robot of ``state``."""
        frame = self._renderer.render([*scene, *self.robot_instances(state.link_poses)], self.intrinsics,
                                      self.T_world_camera, max_range_m=5.0)
        return frame.rgb
