"""Depth-camera presets: the pinhole model of the image a policy receives, plus the stereo geometry
that the noise tiers need (``research/depth_sim.md`` §1).

Two presets:

* ``d435_848x480``: the D435 depth stream in its best-precision mode (Intel, "Tuning depth cameras for
  best performance": 848x480 is the D435's optimal depth resolution). Depth is reported in the left IR
  imager's frame, so the image and the stereo matcher share one focal length.
* ``graspnet_1280x720``: depth aligned to the colour camera at 1280x720, as GraspNet-1Billion's RealSense
  frames are. Stereo still runs on the IR pair (fx ~ 640 px at 1280x720), so the noise model uses the IR
  focal length while the image uses the colour one.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from types import MappingProxyType

from grasp_bench.errors import ConfigError
from grasp_bench.observation import CameraIntrinsics

__all__ = [
    "D435_848x480",
    "GRASPNET_REALSENSE_1280x720",
    "INTRINSICS_PRESETS",
    "SensorModel",
    "intrinsics_preset",
    "sensor_model_preset",
]

# SAPIEN's D435 preset, K_ir at 848x480 (haosulab/SAPIEN python/py_package/sensor/stereodepth.py,
# StereoDepthSensorConfig("D435")). Calibrated units differ by about 1% (realsense-ros#2788 reports
# fx ~ 424.2 at this mode), which is below what a grasp policy can notice.
D435_848x480 = CameraIntrinsics(width=848, height=480, fx=430.14, fy=430.14, cx=425.16, cy=235.28)

# GraspNet's RealSense colour intrinsics at 1280x720 (graspnet/anygrasp_sdk grasp_detection/demo.py);
# GraspNet depth is registered into this camera.
GRASPNET_REALSENSE_1280x720 = CameraIntrinsics(
    width=1280, height=720, fx=927.17, fy=927.37, cx=651.32, cy=349.62
)


@dataclass(frozen=True)
class SensorModel:
    """A depth image's pinhole model together with the stereo rig that produced its depth.

    The noise tiers work in the stereo matcher's disparity, d = f_stereo * B / z, so they need the IR
    focal length even when the depth image has been registered into another camera.
    """

    intrinsics: CameraIntrinsics
    """Pinhole model of the output depth (and RGB) image, pixels."""
    stereo_focal_px: float
    """Focal length of the left IR imager at the stereo matching resolution, pixels."""
    baseline_m: float = 0.050
    """Distance from the left to the right IR imager, metres (D435: 50 mm, Intel community thread 676278)."""
    max_disparity_px: float = 126.0
    """Largest disparity the matcher searches, pixels; sets Min-Z = f*B/d_max (D4 ASIC: 126 px,
    realsense-ros#2367)."""
    stereo_cx_px: float | None = None
    """Principal point x of the left IR imager, pixels; None: the depth image is the IR image (use its cx)."""
    ir_offset_x_m: float = 0.0
    """Position of the left IR imager along the depth image's camera x axis, metres; 0 when the depth image
    is the IR image, +0.0149 when it is registered to the colour camera (SAPIEN D435 preset: the left IR
    sits 14.9 mm to the right of the RGB camera)."""

    def __post_init__(self) -> None:
        for name in ("stereo_focal_px", "baseline_m", "max_disparity_px"):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
                raise ConfigError(f"SensorModel.{name} must be a positive number, got {value!r}")

    @property
    def min_depth_m(self) -> float:
        """Min-Z: the nearest depth the matcher can return, f*B/d_max (metres)."""
        return self.stereo_focal_px * self.baseline_m / self.max_disparity_px

    @property
    def stereo_cx(self) -> float:
        """Principal point x of the left IR imager, pixels."""
        return self.intrinsics.cx if self.stereo_cx_px is None else self.stereo_cx_px


_SENSOR_MODELS = MappingProxyType(
    {
        "d435_848x480": SensorModel(intrinsics=D435_848x480, stereo_focal_px=430.14),
        # IR imager at 1280x720: fx ~ 640.3 with the principal point near the image centre
        # (realsense-ros#2788, twice the 640x360 mode's 320.2 / 319.6).
        "graspnet_1280x720": SensorModel(
            intrinsics=GRASPNET_REALSENSE_1280x720,
            stereo_focal_px=640.3,
            stereo_cx_px=639.2,
            ir_offset_x_m=0.0149,
        ),
    }
)

INTRINSICS_PRESETS: tuple[str, ...] = tuple(_SENSOR_MODELS)
"""Names accepted by :func:`intrinsics_preset` and :func:`sensor_model_preset`."""


def sensor_model_preset(name: str) -> SensorModel:
    """The sensor model registered under ``name`` (one of :data:`INTRINSICS_PRESETS`)."""
    try:
        return _SENSOR_MODELS[name]
    except (KeyError, TypeError):
        raise ConfigError(
            f"unknown camera preset {name!r}; choose one of: {', '.join(INTRINSICS_PRESETS)}"
        ) from None


def intrinsics_preset(name: str) -> CameraIntrinsics:
    """The output image's pinhole model for the preset ``name`` (one of :data:`INTRINSICS_PRESETS`)."""
    return sensor_model_preset(name).intrinsics
