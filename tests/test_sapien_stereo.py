"""The ``sapien_stereo`` tier: its configuration equals our D435 presets (CPU), it is refused outside the
SAPIEN backend and, without a GPU, refused with a clear error; the rendering check runs only on a GPU."""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("sapien")

from grasp_bench.config import BenchConfig, resolve, with_overrides  # noqa: E402
from grasp_bench.errors import ConfigError, GraspBenchError  # noqa: E402
from grasp_bench.sensors.camera import D435Camera  # noqa: E402
from grasp_bench.sensors.intrinsics import INTRINSICS_PRESETS, sensor_model_preset  # noqa: E402
from grasp_bench.sensors.noise import D435NoiseParams  # noqa: E402
from grasp_bench.sensors.raycast import MeshInstance  # noqa: E402
from grasp_bench.sim.sapien_stereo import (  # noqa: E402
    T_CV_SAPIEN, SapienStereoCamera, render_device_error, sapien_config, stereo_settings)


@pytest.fixture(scope="module")
def device_error() -> str | None:
    return render_device_error()


@pytest.mark.parametrize("preset", INTRINSICS_PRESETS)
def test_config_matches_the_preset(preset):
    sensor = sensor_model_preset(preset)
    config = sapien_config(stereo_settings(sensor, D435NoiseParams(max_range_m=3.0), ir_noise_seed=7))
    image = sensor.intrinsics
    assert config.rgb_resolution == (image.width, image.height)
    np.testing.assert_allclose(config.rgb_intrinsic, [[image.fx, 0, image.cx], [0, image.fy, image.cy], [0, 0, 1]])
    assert config.ir_intrinsic[0, 0] == config.ir_intrinsic[1, 1] == sensor.stereo_focal_px
    assert config.ir_intrinsic[0, 2] == sensor.stereo_cx
    assert config.min_depth == pytest.approx(sensor.stereo_focal_px * sensor.baseline_m / 126.0)
    assert config.max_depth == 3.0 and config.ir_noise_seed == 7
    assert config.max_disp == 128 and config.rectified


def test_d435_ir_pair_is_the_depth_camera_and_its_baseline():
    config = sapien_config(stereo_settings(sensor_model_preset("d435_848x480")))
    assert config.ir_resolution == (848, 480)
    np.testing.assert_allclose(config.ir_intrinsic, config.rgb_intrinsic)  # depth is the left IR image


@pytest.mark.parametrize("preset", INTRINSICS_PRESETS)
def test_ir_pair_sits_on_the_camera_x_axis(preset):
    sensor = sensor_model_preset(preset)
    config = sapien_config(stereo_settings(sensor))
    # Back from SAPIEN's camera frames to OpenCV ones: pure translations along x (right).
    to_cv = lambda pose: T_CV_SAPIEN @ pose.to_transformation_matrix() @ np.linalg.inv(T_CV_SAPIEN)  # noqa: E731
    left, right, projector = (to_cv(p) for p in (config.trans_pose_l, config.trans_pose_r, config.pose_rgb_irproj))
    for T in (left, right, projector):
        np.testing.assert_allclose(T[:3, :3], np.eye(3), atol=1e-6)
        np.testing.assert_allclose(T[1:3, 3], 0.0, atol=1e-7)
    assert left[0, 3] == pytest.approx(sensor.ir_offset_x_m, abs=1e-7)
    assert right[0, 3] - left[0, 3] == pytest.approx(sensor.baseline_m, abs=1e-7)
    assert projector[0, 3] - left[0, 3] == pytest.approx(0.029, abs=1e-7)  # depth_sim.md §1
    # SAPIEN's own D435 preset places the pair the same way: to the camera's right is SAPIEN's -y.
    assert config.trans_pose_r.p[1] < config.trans_pose_l.p[1] <= 0.0


def test_bad_settings_are_refused():
    with pytest.raises(ConfigError, match="SensorModel"):
        stereo_settings("d435_848x480")
    with pytest.raises(ConfigError, match="ir_noise_seed"):
        stereo_settings(sensor_model_preset("d435_848x480"), ir_noise_seed=-1)


def test_tier_needs_the_sapien_backend():
    with pytest.raises(ConfigError, match="physics.backend=sapien"):
        resolve(noise="sapien_stereo")
    with pytest.raises(ConfigError, match="physics.backend=sapien"):
        with_overrides(BenchConfig(), {"sensor.noise": "sapien_stereo", "physics.backend": "pybullet"})
    # Order of the overrides does not matter; the default tiers are untouched.
    for order in (("sensor.noise", "physics.backend"), ("physics.backend", "sensor.noise")):
        values = {"sensor.noise": "sapien_stereo", "physics.backend": "sapien"}
        config = with_overrides(BenchConfig(), {k: values[k] for k in order})
        assert (config.sensor.noise, config.physics.backend) == ("sapien_stereo", "sapien")
    assert BenchConfig().sensor.noise == "fast"


def test_ray_caster_refuses_the_tier_by_name():
    with pytest.raises(ConfigError, match="sim.sapien_stereo"):
        D435Camera(noise_tier="sapien_stereo")


def test_env_with_the_tier_fails_before_any_episode_without_a_gpu(device_error):
    """The env takes the tier (SAPIEN's depth, the ray caster's RGB and segmentation) and, on a machine
    without a render device, refuses at construction with the reason and the CPU alternative."""
    if device_error is None:
        pytest.skip("a render device is present; the GPU test below covers this machine")
    import gymnasium as gym

    with pytest.raises(GraspBenchError, match="no usable GPU.*noise=stereo"):
        gym.make("ClutterClear-Delicate-v0", backend="sapien", noise="sapien_stereo")


def test_no_gpu_gives_a_clear_error(device_error):
    if device_error is None:
        pytest.skip("a render device is present; the GPU test below covers this machine")
    settings = stereo_settings(sensor_model_preset("d435_848x480"))
    with pytest.raises(GraspBenchError, match="no usable GPU.*noise=stereo"):
        SapienStereoCamera(settings, np.eye(4))


def _plane(z_m: float, half_m: float = 2.0) -> MeshInstance:
    """A square facing the camera at depth ``z_m``, in the camera's own (OpenCV) frame as the world."""
    vertices = np.array([[-half_m, -half_m, z_m], [half_m, -half_m, z_m], [half_m, half_m, z_m], [-half_m, half_m, z_m]])
    return MeshInstance(vertices=vertices, triangles=np.array([[0, 2, 1], [0, 3, 2], [0, 1, 2], [0, 2, 3]]),
                        T_world_body=np.eye(4), segment_id=0)


def test_renders_a_plane_at_its_distance(device_error):
    if device_error is not None:
        pytest.skip(f"needs a SAPIEN render device: {device_error}")
    sensor = sensor_model_preset("d435_848x480")
    camera = SapienStereoCamera(stereo_settings(sensor), T_world_camera=np.eye(4))
    depth = camera.capture([_plane(0.5)])
    assert depth.shape == (480, 848) and depth.dtype == np.float32
    valid = depth[:, 200:] > 0  # the left band (f B / z = 43 px here) has no match
    assert valid.mean() > 0.9
    # D435 RMS at 0.5 m: z^2 * 0.08 px / (f B) = 0.9 mm (depth_sim.md §1); allow 2 % of z for SGM's bias.
    assert abs(float(np.median(depth[:, 200:][valid])) - 0.5) < 0.01
