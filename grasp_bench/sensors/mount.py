"""Where the camera stands: a look-at pose in the OpenCV camera convention, and the benchmark's tripod.

Layout (world frame, z up, table top at z = 0): the FR3 base sits at the origin facing +x, the 0.3 x 0.3 m
workspace (``grasp_bench.workspace.Workspace``) is centred at (0.5, 0, 0), and the D435 stands on a tripod
across the table from the robot (larger x), looking back and down at the workspace centre, as in
GraspNet-1Billion's RealSense scenes (about 0.45-0.59 m from the objects, research/depth_sim.md §1.4).

Named mounts (:data:`MOUNT_PRESETS`, ``grasp-bench evaluate --mount NAME``): ``tripod_30deg``, the default,
30 degrees from vertical; ``graspnet_rig``, 17.5 degrees from vertical, the steeper view of the
GraspNet-style rigs (issue 17: "about 15-20 deg from vertical"), at the same 0.5 m so that only the tilt
changes. docs/sensors.md has what each sees (results/camera_presets.md).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from grasp_bench.errors import ConfigError
from grasp_bench.workspace import Workspace

__all__ = ["MOUNT_PRESETS", "TripodMount", "look_at", "mount_preset"]


def look_at(eye, target, up=(0.0, 0.0, 1.0)) -> np.ndarray:
    """T_world_camera for a camera at ``eye`` looking at ``target`` (world metres).

    The camera frame is OpenCV's: z forward (towards the target), x to the right of the image, y down,
    with "down" chosen so that ``up`` points towards the top of the image.
    """
    eye = np.asarray(eye, dtype=float).reshape(3)
    target = np.asarray(target, dtype=float).reshape(3)
    up = np.asarray(up, dtype=float).reshape(3)
    forward = target - eye
    distance = np.linalg.norm(forward)
    if not distance > 1e-9:
        raise ConfigError(f"look_at: eye {eye.tolist()} and target {target.tolist()} coincide; move the eye")
    z = forward / distance
    right = np.cross(z, up)
    norm = np.linalg.norm(right)
    if not norm > 1e-9 * max(1.0, np.linalg.norm(up)):
        raise ConfigError(
            f"look_at: the viewing direction {z.round(6).tolist()} is parallel to up {up.tolist()}; "
            "pass an up vector that is not along the line of sight"
        )
    x = right / norm
    y = np.cross(z, x)
    T = np.eye(4)
    T[:3, 0], T[:3, 1], T[:3, 2], T[:3, 3] = x, y, z, eye
    return T


@dataclass(frozen=True)
class TripodMount:
    """A camera on a tripod: where it stands and what it looks at (world frame, metres).

    The default puts the camera 0.5 m from the workspace centre (``Workspace().center``), on the far side
    of the table from the robot, 60 degrees below horizontal. At that tilt the FR3 base at the origin is about 32
    degrees above the optical axis, outside the D435's +-29 degree vertical field of view at 848x480,
    while the whole workspace is in view. (At 0.5 m the 0.3 m workspace spans about a third of the
    D435's 90 degree wide image; filling the frame would need a camera closer than its Min-Z allows.)
    """

    eye: tuple[float, float, float] = (0.75, 0.0, 0.4330127018922193)
    """Camera (left IR imager) position, world metres: (0.5 + 0.5 cos 60 deg, 0, 0.5 sin 60 deg), which
    is ``looking_at()``'s eye (a test holds them equal)."""
    target: tuple[float, float, float] = Workspace().center
    """Point on the optical axis the camera looks at, world metres (the workspace centre)."""
    up: tuple[float, float, float] = (0.0, 0.0, 1.0)
    """World direction that appears towards the top of the image."""

    @classmethod
    def looking_at(
        cls,
        target=Workspace().center,
        distance_m: float = 0.5,
        elevation_deg: float = 60.0,
        azimuth_deg: float = 0.0,
    ) -> TripodMount:
        """A tripod ``distance_m`` from ``target``, ``elevation_deg`` below horizontal, placed at azimuth
        ``azimuth_deg`` about the world z axis (0: on the +x side of the target, looking towards -x)."""
        if not (distance_m > 0 and math.isfinite(distance_m)):
            raise ConfigError(f"TripodMount.looking_at: distance_m must be positive, got {distance_m!r}")
        if not -90.0 < elevation_deg < 90.0:
            raise ConfigError(
                f"TripodMount.looking_at: elevation_deg must lie strictly between -90 and 90, got "
                f"{elevation_deg!r} (a camera looking straight down needs an explicit up vector)"
            )
        el, az = math.radians(elevation_deg), math.radians(azimuth_deg)
        t = tuple(float(c) for c in target)
        eye = (
            t[0] + distance_m * math.cos(el) * math.cos(az),
            t[1] + distance_m * math.cos(el) * math.sin(az),
            t[2] + distance_m * math.sin(el),
        )
        return cls(eye=eye, target=t)

    @property
    def T_world_camera(self) -> np.ndarray:
        """4 x 4 pose of the camera (OpenCV frame) in the world."""
        return look_at(self.eye, self.target, self.up)

    @property
    def distance_m(self) -> float:
        """Distance from the camera to its target, metres."""
        return float(np.linalg.norm(np.subtract(self.target, self.eye)))

    def overrides(self) -> dict[str, str]:
        """This mount as ``--set`` assignments of the config tree (``sensor.mount.eye`` = "x,y,z", ...)."""
        return {f"sensor.mount.{name}": ",".join(repr(float(c)) for c in getattr(self, name))
                for name in ("eye", "target", "up")}


MOUNT_PRESETS: dict[str, TripodMount] = {
    # The benchmark's tripod: 60 deg below horizontal (30 deg from vertical), 0.5 m from the workspace centre.
    "tripod_30deg": TripodMount(),
    # A GraspNet-style rig looking down 17.5 deg from vertical (the middle of issue 17's 15-20 deg), same
    # distance and azimuth, so that a comparison with the default isolates the tilt.
    "graspnet_rig": TripodMount.looking_at(distance_m=0.5, elevation_deg=72.5),
}
"""Named camera mounts; ``tripod_30deg`` is ``TripodMount()``, the default of every suite."""


def mount_preset(name: str) -> TripodMount:
    """The mount called ``name`` (:data:`MOUNT_PRESETS`); ConfigError naming the presets otherwise."""
    try:
        return MOUNT_PRESETS[name]
    except (KeyError, TypeError):
        raise ConfigError(f"unknown camera mount {name!r}; choose one of: {', '.join(MOUNT_PRESETS)}") from None
