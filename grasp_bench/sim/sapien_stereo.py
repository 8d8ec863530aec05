"""The ``sapien_stereo`` sensor tier: SAPIEN's own active-stereo depth sensor, set up as our D435 preset.

SAPIEN's ``StereoDepthSensor`` renders the two IR views with a projected dot pattern (Vulkan) and matches
them with SimSense (CUDA): census transform, SGM, left-right check (``research/depth_sim.md`` §2). It needs
a GPU, so this tier is never needed for CI; on CPU the ``stereo`` tier (``sensors/stereo.py``) is our own
model of the same pipeline.

Two parts with different needs:

* :func:`stereo_settings` / :func:`sapien_config`: the sensor's configuration from a camera preset, every
  value traced to the preset or the digest. Pure; needs sapien installed for the second, never a GPU.
* :class:`SapienStereoCamera`: a render scene holding the bodies it is given (the same ``MeshInstance``
  values, posed by the physics world, that the ray caster draws) and the sensor at the observation pose.
  It checks for a render device first and raises ConfigError when there is none.

Frames: our poses are OpenCV (x right, y down, z forward); a SAPIEN camera entity looks along its +x with
+y left and +z up, so poses are converted with ``T_CV_SAPIEN`` at this boundary.
"""

from __future__ import annotations

import subprocess
import sys
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from grasp_bench.errors import ConfigError
from grasp_bench.sensors.intrinsics import SensorModel
from grasp_bench.sensors.noise import D435NoiseParams
from grasp_bench.sensors.raycast import MeshInstance
from grasp_bench.sim.sapien_world import import_sapien

__all__ = ["T_CV_SAPIEN", "SapienStereoCamera", "SapienStereoSettings", "render_device_error",
           "require_render_device", "sapien_config", "stereo_settings"]

T_CV_SAPIEN = np.array([[0.0, -1.0, 0.0, 0.0], [0.0, 0.0, -1.0, 0.0], [1.0, 0.0, 0.0, 0.0], [0.0, 0.0, 0.0, 1.0]])
"""Pose of a SAPIEN camera frame (x forward, y left, z up) in the OpenCV camera frame at the same point."""

PROJECTOR_RIGHT_OF_LEFT_IR_M = 0.029
"""The D435 projector sits 29 mm right of the left IR imager (depth_sim.md §1 and §2.2: SAPIEN's D435
preset places it at -44 mm lateral from RGB, the left IR at -14.9 mm)."""
PROJECTOR_FOV_RAD = float(np.deg2rad(102.0))
"""Projector field of view of SAPIEN's D435 preset (depth_sim.md §2.2), radians."""
IR_1280x720_CY_PX = 354.0
"""Principal point y of the D435 IR imager at 1280x720: twice the 640x360 mode's 177.0 (depth_sim.md §1,
realsense-ros#2788), as the preset's fx 640.3 and cx 639.2 are."""

# SimSense matching parameters: SAPIEN's D435 preset, unchanged (depth_sim.md §2.2). max_disp is SimSense's
# search range (non-inclusive); the D4's 126 px Min-Z is enforced by min_depth_m instead, since SimSense's
# kernels have only been run by SAPIEN at its default of 128.
_SIMSENSE_DEFAULTS = {"census": (7, 7), "block": (7, 7), "max_disp": 128, "p1_penalty": 8, "p2_penalty": 32,
                      "uniqueness_ratio": 15, "lr_max_diff": 1, "median_filter_size": 3}


@dataclass(frozen=True)
class SapienStereoSettings:
    """SAPIEN StereoDepthSensor configuration, in our units and OpenCV frames."""

    rgb_resolution: tuple[int, int]
    """(width, height) of the camera SAPIEN reports depth in: the preset's depth image, pixels."""
    rgb_K: np.ndarray
    """3 x 3 intrinsics of that camera (the preset's depth intrinsics), pixels."""
    ir_resolution: tuple[int, int]
    """(width, height) of both IR imagers, pixels."""
    ir_K: np.ndarray
    """3 x 3 intrinsics of both IR imagers (the preset's stereo focal length and principal point), pixels."""
    T_rgb_ir_left: np.ndarray
    """4 x 4 pose of the left IR imager in the depth camera, OpenCV frames, metres."""
    T_rgb_ir_right: np.ndarray
    """4 x 4 pose of the right IR imager in the depth camera: the left one plus the baseline along x."""
    T_rgb_projector: np.ndarray
    """4 x 4 pose of the IR projector in the depth camera, OpenCV frames, metres."""
    projector_fov_rad: float
    """Projector field of view, radians."""
    min_depth_m: float
    """Nearest valid depth: the preset's Min-Z, f B / 126, metres."""
    max_depth_m: float
    """Farthest valid depth (non-inclusive): the noise parameters' ``max_range_m``, metres."""
    ir_noise_seed: int
    """Seed of SimSense's IR speckle and thermal noise."""


def _pinhole(fx: float, fy: float, cx: float, cy: float) -> np.ndarray:
    return np.array([[fx, 0.0, cx], [0.0, fy, cy], [0.0, 0.0, 1.0]])


def _shift_x(x_m: float) -> np.ndarray:
    T = np.eye(4)
    T[0, 3] = x_m
    return T


def _ir_imager(sensor: SensorModel) -> tuple[tuple[int, int], np.ndarray]:
    """Resolution and intrinsics of the IR imagers for a preset."""
    image = sensor.intrinsics
    if sensor.stereo_cx_px is None:
        # The depth image is the left IR image (d435_848x480): same size, same pinhole.
        return (image.width, image.height), _pinhole(image.fx, image.fy, image.cx, image.cy)
    if (image.width, image.height) == (1280, 720):
        # Registered to the colour camera (graspnet_1280x720); the IR pair runs at 1280x720 too.
        return (1280, 720), _pinhole(sensor.stereo_focal_px, sensor.stereo_focal_px, sensor.stereo_cx, IR_1280x720_CY_PX)
    raise ConfigError(
        f"sapien_stereo has no IR imager model for a {image.width}x{image.height} registered depth image; "
        "use camera=d435_848x480 or camera=graspnet_1280x720"
    )


def stereo_settings(sensor: SensorModel, noise: D435NoiseParams | None = None, ir_noise_seed: int = 0) -> SapienStereoSettings:
    """SAPIEN's stereo sensor set up as ``sensor`` (a camera preset): depth reported in the preset's image
    camera, IR pair at the preset's offset and baseline along the camera x axis (metres, OpenCV frames)."""
    if not isinstance(sensor, SensorModel):
        raise ConfigError(f"stereo_settings needs a SensorModel, got {type(sensor).__name__}; "
                          "use intrinsics.sensor_model_preset(name)")
    noise = D435NoiseParams() if noise is None else noise
    if isinstance(ir_noise_seed, bool) or not isinstance(ir_noise_seed, (int, np.integer)) or ir_noise_seed < 0:
        raise ConfigError(f"ir_noise_seed must be an int >= 0, got {ir_noise_seed!r}")
    image = sensor.intrinsics
    ir_resolution, ir_K = _ir_imager(sensor)
    return SapienStereoSettings(
        rgb_resolution=(image.width, image.height),
        rgb_K=_pinhole(image.fx, image.fy, image.cx, image.cy),
        ir_resolution=ir_resolution,
        ir_K=ir_K,
        T_rgb_ir_left=_shift_x(sensor.ir_offset_x_m),
        T_rgb_ir_right=_shift_x(sensor.ir_offset_x_m + sensor.baseline_m),
        T_rgb_projector=_shift_x(sensor.ir_offset_x_m + PROJECTOR_RIGHT_OF_LEFT_IR_M),
        projector_fov_rad=PROJECTOR_FOV_RAD,
        min_depth_m=sensor.min_depth_m,
        max_depth_m=noise.max_range_m,
        ir_noise_seed=int(ir_noise_seed),
    )


def _sapien_pose(sapien, T_cv: np.ndarray):
    """A sapien.Pose of a camera-frame offset given between OpenCV frames, as SAPIEN camera frames."""
    return sapien.Pose(np.linalg.inv(T_CV_SAPIEN) @ T_cv @ T_CV_SAPIEN)


def sapien_config(settings: SapienStereoSettings):
    """A ``sapien.sensor.StereoDepthSensorConfig`` holding ``settings``; builds no render object (no GPU)."""
    sapien = import_sapien()
    from sapien.sensor.stereodepth import StereoDepthSensorConfig

    config = StereoDepthSensorConfig("D435")  # its pattern file, exposure and IR noise scales are kept
    config.rgb_resolution = tuple(int(v) for v in settings.rgb_resolution)
    config.rgb_intrinsic = np.array(settings.rgb_K, dtype=np.float64)
    config.ir_resolution = tuple(int(v) for v in settings.ir_resolution)
    config.ir_intrinsic = np.array(settings.ir_K, dtype=np.float64)
    config.trans_pose_l = _sapien_pose(sapien, settings.T_rgb_ir_left)
    config.trans_pose_r = _sapien_pose(sapien, settings.T_rgb_ir_right)
    config.pose_rgb_irproj = _sapien_pose(sapien, settings.T_rgb_projector)
    config.active_light_fov = settings.projector_fov_rad
    config.min_depth = settings.min_depth_m
    config.max_depth = settings.max_depth_m
    config.ir_noise_seed = settings.ir_noise_seed
    config.rectified = True  # the pair differs by a pure x translation: one image plane
    config.census_width, config.census_height = _SIMSENSE_DEFAULTS["census"]
    config.block_width, config.block_height = _SIMSENSE_DEFAULTS["block"]
    for name in ("max_disp", "p1_penalty", "p2_penalty", "uniqueness_ratio", "lr_max_diff", "median_filter_size"):
        setattr(config, name, _SIMSENSE_DEFAULTS[name])
    return config


# Run in a child process: a broken Vulkan or CUDA driver can abort the interpreter instead of raising
# (SAPIEN here raises RuntimeError "failed to find a rendering device", but that is not promised).
_PROBE = """
import warnings
warnings.simplefilter("ignore")
import sapien, sapien.sensor
if not hasattr(sapien.sensor, "StereoDepthSensor"):
    raise SystemExit("this sapien build has no StereoDepthSensor (SimSense is built with CUDA only)")
sapien.render.RenderSystem()
"""


def render_device_error(timeout_s: float = 60.0) -> str | None:
    """Why SAPIEN cannot render on this machine (the probe's last message), or None when it can.
    Probes in a subprocess so that a crashing driver cannot take this process down."""
    import_sapien()  # the missing-package error first, in this process
    try:
        probe = subprocess.run([sys.executable, "-c", _PROBE], capture_output=True, text=True, timeout=timeout_s)
    except subprocess.TimeoutExpired:
        return f"SAPIEN's render-device probe did not finish in {timeout_s:.0f} s"
    if probe.returncode == 0:
        return None
    lines = [line for line in (probe.stderr + probe.stdout).splitlines() if line.strip()]
    return lines[-1] if lines else f"SAPIEN's render-device probe exited with status {probe.returncode}"


def require_render_device() -> None:
    """Raise ConfigError, naming the reason and the fix, unless SAPIEN can create a render device."""
    reason = render_device_error()
    if reason is not None:
        raise ConfigError(
            "noise=sapien_stereo renders with SAPIEN's Vulkan renderer and SimSense (CUDA); no usable GPU was "
            f"found on this machine ({reason}); use noise=stereo for our CPU active-stereo model, or run on "
            "a machine with an NVIDIA GPU and its Vulkan driver"
        )


def _vertex_normals(vertices: np.ndarray, triangles: np.ndarray) -> np.ndarray:
    """Unit per-vertex normals (area-weighted face normals), body frame."""
    faces = np.cross(vertices[triangles[:, 1]] - vertices[triangles[:, 0]], vertices[triangles[:, 2]] - vertices[triangles[:, 0]])
    normals = np.zeros_like(vertices)
    for corner in range(3):
        np.add.at(normals, triangles[:, corner], faces)
    length = np.linalg.norm(normals, axis=1, keepdims=True)
    return normals / np.where(length > 0, length, 1.0)


class SapienStereoCamera:
    """SAPIEN's active-stereo D435 at a fixed pose, drawing the bodies it is given. Needs a GPU."""

    def __init__(self, settings: SapienStereoSettings, T_world_camera: np.ndarray):
        """``T_world_camera``: 4 x 4 pose of the depth camera (OpenCV frame) in the world (z up), metres."""
        require_render_device()
        sapien = import_sapien()
        from sapien.sensor import StereoDepthSensor

        self._sapien = sapien
        self.settings = settings
        self.T_world_camera = np.array(T_world_camera, dtype=np.float64)
        self._scene = sapien.Scene([sapien.render.RenderSystem()])
        self._scene.set_ambient_light([0.3, 0.3, 0.3])  # RGB only; IR mode lights the scene by the projector
        mount = sapien.Entity()
        self._scene.add_entity(mount)
        self._sensor = StereoDepthSensor(sapien_config(settings), mount, sapien.Pose(self.T_world_camera @ T_CV_SAPIEN))
        self._bodies: dict[int, object] = {}

    def _body(self, instance: MeshInstance):
        body = self._bodies.get(instance.segment_id)
        if body is None:
            sapien = self._sapien
            vertices = np.asarray(instance.vertices, dtype=np.float32)
            triangles = np.asarray(instance.triangles, dtype=np.uint32)
            material = sapien.render.RenderMaterial(base_color=[*(c / 255.0 for c in instance.rgb), 1.0])
            shape = sapien.render.RenderShapeTriangleMesh(
                vertices, triangles, _vertex_normals(vertices, triangles).astype(np.float32),
                np.zeros((len(vertices), 2), np.float32), material)
            component = sapien.render.RenderBodyComponent()
            component.attach(shape)
            body = sapien.Entity()
            body.add_component(component)
            self._scene.add_entity(body)
            self._bodies[instance.segment_id] = body
        return body

    def capture(self, instances: Sequence[MeshInstance]) -> np.ndarray:
        """Depth of ``instances`` (H x W float32 metres along the camera z axis, 0 = no return) in the
        preset's depth image, as the Observation carries it."""
        present = {instance.segment_id for instance in instances}
        for segment_id in sorted(set(self._bodies) - present):
            self._scene.remove_entity(self._bodies.pop(segment_id))
        for instance in instances:
            self._body(instance).set_pose(self._sapien.Pose(np.asarray(instance.T_world_body, dtype=np.float64)))
        self._scene.update_render()
        self._sensor.take_picture(infrared_only=True)
        self._sensor.compute_depth()
        depth = np.asarray(self._sensor.get_depth(), dtype=np.float32)
        s = self.settings
        valid = np.isfinite(depth) & (depth >= s.min_depth_m) & (depth < s.max_depth_m)
        return np.where(valid, depth, 0.0).astype(np.float32)
