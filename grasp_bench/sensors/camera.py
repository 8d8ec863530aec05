"""The benchmark's D435: a sensor model on a tripod, a ray-cast renderer and a noise tier.

The camera knows nothing about the arm or the simulator: it receives the bodies to draw as
:class:`~grasp_bench.sensors.raycast.MeshInstance` values and a Generator for its noise.
RGB is rendered from the depth camera's own viewpoint and intrinsics (the D435's colour camera sits
~15 mm to the side; that offset is not modelled).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from grasp_bench.errors import ConfigError
from grasp_bench.observation import CameraIntrinsics, Observation
from grasp_bench.sensors.intrinsics import SensorModel, sensor_model_preset
from grasp_bench.sensors.mount import TripodMount
from grasp_bench.sensors.materials import instance_materials
from grasp_bench.sensors.noise import MATERIAL_TIERS, SCENE_TIERS, D435NoiseParams, apply_noise, check_tier
from grasp_bench.sensors.raycast import MeshInstance, RaycastRenderer

__all__ = ["CameraFrame", "D435Camera"]


@dataclass(frozen=True, eq=False)
class CameraFrame:
    """One captured frame."""

    depth: np.ndarray
    """H x W float32, metres along the camera z axis, after sensor noise; 0 = no return."""
    rgb: np.ndarray
    """H x W x 3 uint8."""
    segmentation: np.ndarray
    """H x W int32, ground-truth segment ids of the noise-free render, -1 = background (privileged)."""
    intrinsics: CameraIntrinsics
    """Pinhole model of all three images."""
    T_world_camera: np.ndarray
    """4 x 4 pose of the camera (OpenCV frame) in the world."""

    def to_observation(self, privileged: bool = False) -> Observation:
        """The frame as a policy receives it; ``privileged`` adds the segmentation (oracle use only)."""
        extra = {"segmentation": self.segmentation} if privileged else {}
        return Observation(
            depth=self.depth,
            rgb=self.rgb,
            intrinsics=self.intrinsics,
            T_world_camera=self.T_world_camera,
            privileged=extra,
        )


@dataclass(frozen=True)
class D435Camera:
    """A D435-like depth camera on a tripod."""

    sensor_model: SensorModel = field(default_factory=lambda: sensor_model_preset("d435_848x480"))
    """Image intrinsics and stereo geometry (see ``intrinsics.INTRINSICS_PRESETS``)."""
    mount: TripodMount = field(default_factory=TripodMount)
    """Where the camera stands and what it looks at (world metres)."""
    noise_tier: str = "fast"
    """One of ``noise.NOISE_TIERS``."""
    noise_params: D435NoiseParams = field(default_factory=D435NoiseParams)
    """Parameters of the noise tiers; its ``max_range_m`` also bounds the render."""
    _renderer: RaycastRenderer = field(
        default_factory=RaycastRenderer, init=False, repr=False, compare=False
    )
    _stereo_rig: dict = field(default_factory=dict, init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        check_tier(self.noise_tier)
        if not isinstance(self.sensor_model, SensorModel):
            raise ConfigError(
                f"D435Camera.sensor_model must be a SensorModel, got {type(self.sensor_model).__name__}; "
                "use intrinsics.sensor_model_preset(name)"
            )
        if not isinstance(self.mount, TripodMount):
            raise ConfigError(f"D435Camera.mount must be a TripodMount, got {type(self.mount).__name__}")
        if not isinstance(self.noise_params, D435NoiseParams):
            raise ConfigError(
                f"D435Camera.noise_params must be a D435NoiseParams, got {type(self.noise_params).__name__}"
            )

    @classmethod
    def from_preset(cls, preset: str = "d435_848x480", **kwargs) -> D435Camera:
        """A camera with the named sensor preset; other fields as keyword arguments."""
        return cls(sensor_model=sensor_model_preset(preset), **kwargs)

    @property
    def intrinsics(self) -> CameraIntrinsics:
        """Pinhole model of the captured images."""
        return self.sensor_model.intrinsics

    @property
    def T_world_camera(self) -> np.ndarray:
        """4 x 4 pose of the camera (OpenCV frame) in the world."""
        return self.mount.T_world_camera

    def _stereo(self):
        from grasp_bench.sensors.stereo import StereoRig  # lazy: needs OpenCV (the [stereo] extra)

        rig = self._stereo_rig.get("rig")
        if rig is None:
            rig = self._stereo_rig["rig"] = StereoRig(self.sensor_model, self.noise_params, self._renderer)
        return rig

    def capture(self, instances: Sequence[MeshInstance], rng: np.random.Generator) -> CameraFrame:
        """Render ``instances`` and pass the depth through the noise tier, drawing from ``rng``."""
        T_world_camera = self.T_world_camera
        frame = self._renderer.render(
            instances, self.intrinsics, T_world_camera, self.noise_params.max_range_m
        )
        if self.noise_tier in SCENE_TIERS:
            depth = self._stereo().capture(instances, frame, T_world_camera, rng)
        else:
            material = instance_materials(instances, frame.segmentation) if self.noise_tier in MATERIAL_TIERS else None
            depth = apply_noise(frame.depth, self.sensor_model, self.noise_tier, rng, self.noise_params, material)
        return CameraFrame(
            depth=depth,
            rgb=frame.rgb,
            segmentation=frame.segmentation,
            intrinsics=self.intrinsics,
            T_world_camera=T_world_camera,
        )
