"""D435 camera: intrinsics presets, tripod pose, ray-cast rendering and the noise tiers (real renders)."""

from __future__ import annotations

import pickle

import numpy as np
import pytest
import trimesh

from grasp_bench.errors import ConfigError
from grasp_bench.sensors.camera import CameraFrame, D435Camera
from grasp_bench.sensors.intrinsics import (
    INTRINSICS_PRESETS,
    SensorModel,
    intrinsics_preset,
    sensor_model_preset,
)
from grasp_bench.sensors.mount import TripodMount, look_at
from grasp_bench.sensors.noise import NOISE_TIERS, D435NoiseParams, apply_noise
from grasp_bench.sensors.raycast import MeshInstance, RaycastRenderer, render

CAMERA_AT_ORIGIN = np.eye(4)  # world frame = camera frame in the synthetic scenes below


@pytest.fixture(scope="module")
def renderer() -> RaycastRenderer:
    return RaycastRenderer()


def box(extents, center, segment_id=1, rgb=(200, 200, 200)) -> MeshInstance:
    mesh = trimesh.creation.box(extents=extents)
    T = np.eye(4)
    T[:3, 3] = center
    return MeshInstance(mesh.vertices, mesh.faces, T, segment_id, rgb)


def wall(z, segment_id=0) -> MeshInstance:
    """A 4 x 4 m slab whose front face is the plane camera-z = ``z``, facing the camera."""
    return box((4.0, 4.0, 0.1), (0.0, 0.0, z + 0.05), segment_id)


def formula_rms(z, sensor: SensorModel, subpixel_px) -> float:
    """Intel's plane-fit RMS: z^2 s / (f B) (research/depth_sim.md §1.2)."""
    return z * z * subpixel_px / (sensor.stereo_focal_px * sensor.baseline_m)


def plane_fit_rms(depth: np.ndarray) -> float:
    """RMS residual of a least-squares plane z = a u + b v + c over the valid pixels."""
    v, u = np.nonzero(depth > 0)
    z = depth[v, u].astype(float)
    A = np.column_stack([u, v, np.ones_like(u)]).astype(float)
    coef, *_ = np.linalg.lstsq(A, z, rcond=None)
    return float(np.sqrt(np.mean((z - A @ coef) ** 2)))


# --- presets -------------------------------------------------------------------------------------------


def test_presets_and_unknown_name():
    assert INTRINSICS_PRESETS == ("d435_848x480", "graspnet_1280x720")
    d435 = intrinsics_preset("d435_848x480")
    assert (d435.width, d435.height, d435.fx, d435.cx, d435.cy) == (848, 480, 430.14, 425.16, 235.28)
    gn = intrinsics_preset("graspnet_1280x720")
    assert (gn.width, gn.height, gn.fx, gn.fy) == (1280, 720, 927.17, 927.37)
    # Min-Z = f B / 126: 171 mm at 848x480, 254 mm for IR at 1280x720 (research/depth_sim.md §1.2).
    assert sensor_model_preset("d435_848x480").min_depth_m == pytest.approx(0.1707, abs=1e-3)
    assert sensor_model_preset("graspnet_1280x720").min_depth_m == pytest.approx(0.254, abs=1e-3)
    with pytest.raises(ConfigError, match="d435_848x480, graspnet_1280x720"):
        intrinsics_preset("d415")
    with pytest.raises(ConfigError, match="baseline_m"):
        SensorModel(intrinsics=d435, stereo_focal_px=430.0, baseline_m=0.0)


# --- mount ---------------------------------------------------------------------------------------------


def test_look_at_is_a_rotation_pointing_at_the_target():
    eye, target = np.array([0.9, -0.2, 0.5]), np.array([0.45, 0.05, 0.02])
    T = look_at(eye, target)
    R = T[:3, :3]
    np.testing.assert_allclose(R.T @ R, np.eye(3), atol=1e-12)
    assert np.linalg.det(R) == pytest.approx(1.0)
    np.testing.assert_allclose(R[:, 2], (target - eye) / np.linalg.norm(target - eye), atol=1e-12)
    np.testing.assert_allclose(T[:3, 3], eye)
    # Up in the world is up in the image (OpenCV y points down).
    above = np.linalg.inv(T) @ np.append(target + [0, 0, 0.01], 1.0)
    assert above[1] < 0
    with pytest.raises(ConfigError, match="parallel to up"):
        look_at((0.5, 0, 1.0), (0.5, 0, 0.0))
    with pytest.raises(ConfigError, match="coincide"):
        look_at(eye, eye)


def project(K, T_world_camera, p_world):
    p = np.linalg.inv(T_world_camera) @ np.append(p_world, 1.0)
    uvw = K @ p[:3]
    return uvw[:2] / uvw[2], p[2]


@pytest.mark.parametrize("preset", INTRINSICS_PRESETS)
def test_default_tripod_sees_the_workspace_from_in_front(preset):
    mount = TripodMount()
    intr = intrinsics_preset(preset)
    T = mount.T_world_camera
    assert 0.4 <= mount.distance_m <= 0.6
    assert mount.eye[0] > 0.65  # beyond the far edge of the workspace: across the table from the robot
    tilt = np.degrees(np.arcsin(-T[2, 2]))  # optical axis below horizontal
    assert 50.0 <= tilt <= 60.0 + 1e-9
    (u, v), _ = project(intr.K, T, (0.5, 0.0, 0.0))
    assert abs(u - intr.width / 2) < 0.05 * intr.width and abs(v - intr.height / 2) < 0.05 * intr.height
    for x in (0.35, 0.65):
        for y in (-0.15, 0.15):
            (u, v), z = project(intr.K, T, (x, y, 0.0))
            assert z > 0 and 0 <= u < intr.width and 0 <= v < intr.height, (x, y, u, v)
    (u, v), _ = project(intr.K, T, (0.0, 0.0, 0.0))  # the robot base: above the top of the image
    assert v < 0


def test_default_tripod_render_of_the_table(renderer):
    intr = intrinsics_preset("d435_848x480")
    table = box((1.2, 1.2, 0.05), (0.5, 0.0, -0.025), segment_id=0)
    frame = renderer.render([table], intr, TripodMount().T_world_camera)
    u, v = round(intr.cx), round(intr.cy)
    assert frame.depth[v, u] == pytest.approx(0.5, abs=3e-3)
    assert frame.segmentation[v, u] == 0


# --- rendering -----------------------------------------------------------------------------------------


@pytest.mark.parametrize("z", [0.3, 0.5, 0.7])
@pytest.mark.parametrize("preset", INTRINSICS_PRESETS)
def test_ideal_plane_depth(renderer, preset, z):
    sensor = sensor_model_preset(preset)
    frame = renderer.render([wall(z)], sensor.intrinsics, CAMERA_AT_ORIGIN)
    assert frame.depth.dtype == np.float32
    assert frame.depth.shape == (sensor.intrinsics.height, sensor.intrinsics.width)
    assert np.all(frame.depth > 0)
    np.testing.assert_allclose(frame.depth, z, atol=1e-4)
    ideal = apply_noise(frame.depth, sensor, "ideal", np.random.default_rng(0))
    assert ideal.dtype == np.float32 and ideal is not frame.depth
    np.testing.assert_array_equal(ideal, frame.depth)
    # Facing the light: full Lambert brightness, (0.3 + 0.7 cos) x 200 with cos ~ 1 near the centre.
    assert frame.rgb.dtype == np.uint8 and frame.rgb.shape[2] == 3
    c = frame.rgb[sensor.intrinsics.height // 2, sensor.intrinsics.width // 2]
    assert np.all(np.abs(c.astype(int) - 200) <= 1)


@pytest.mark.parametrize("preset", INTRINSICS_PRESETS)
def test_box_corner_projects_where_K_says(preset):
    """Put a box corner half a pixel past pixel (u0, v0)'s centre: with OpenCV's convention (pixel centres at
    integer coordinates) pixel (u0 + 1, v0 + 1) is on the box and its three other neighbours are not."""
    intr = intrinsics_preset(preset)
    u0, v0, z = 200, 100, 0.4  # upper-left quadrant, so the box's side faces stay hidden behind its front
    corner = np.array([(u0 + 0.5 - intr.cx) / intr.fx * z, (v0 + 0.5 - intr.cy) / intr.fy * z, z])
    size = np.array([0.1, 0.1, 0.1])
    frame = render([box(size, corner + size / 2, segment_id=5)], intr, CAMERA_AT_ORIGIN)
    assert frame.segmentation[v0 + 1, u0 + 1] == 5
    assert frame.depth[v0 + 1, u0 + 1] == pytest.approx(z, abs=1e-5)
    for v, u in ((v0, u0), (v0, u0 + 1), (v0 + 1, u0)):
        assert frame.segmentation[v, u] == -1 and frame.depth[v, u] == 0.0
    # The same with a posed camera: K [R | t] projects the world corner onto the same pixel.
    T_world_camera = look_at((1.0, 0.3, 0.6), (0.4, -0.1, 0.0))
    T_world_box = T_world_camera.copy()
    T_world_box[:3, 3] = T_world_camera[:3, :3] @ (corner + size / 2) + T_world_camera[:3, 3]
    mesh = trimesh.creation.box(extents=size)
    posed = render([MeshInstance(mesh.vertices, mesh.faces, T_world_box, 5, (0, 0, 0))], intr, T_world_camera)
    (u, v), _ = project(intr.K, T_world_camera, T_world_camera[:3, :3] @ corner + T_world_camera[:3, 3])
    assert (u, v) == pytest.approx((u0 + 0.5, v0 + 0.5), abs=1e-6)
    assert posed.segmentation[v0 + 1, u0 + 1] == 5
    for v, u in ((v0, u0), (v0, u0 + 1), (v0 + 1, u0)):
        assert posed.segmentation[v, u] == -1
    assert np.mean(posed.segmentation != frame.segmentation) < 1e-4


def test_segmentation_ids_are_the_instance_ids(renderer):
    intr = intrinsics_preset("d435_848x480")
    scene = [
        box((0.06, 0.06, 0.06), (-0.08, 0.0, 0.45), segment_id=3, rgb=(255, 0, 0)),
        box((0.06, 0.06, 0.06), (0.08, 0.0, 0.45), segment_id=7, rgb=(0, 255, 0)),
    ]
    frame = renderer.render(scene, intr, CAMERA_AT_ORIGIN)
    assert frame.segmentation.dtype == np.int32
    assert set(np.unique(frame.segmentation)) == {-1, 3, 7}
    for inst in scene:
        (u, v), _ = project(intr.K, CAMERA_AT_ORIGIN, inst.T_world_body[:3, 3])
        assert frame.segmentation[round(v), round(u)] == inst.segment_id
    red = frame.segmentation == 3
    assert np.all(frame.rgb[red][:, 1:] == 0) and np.all(frame.rgb[red][:, 0] >= 76)  # ambient 0.3 x 255
    assert np.all(frame.rgb[frame.segmentation == -1] == 40)  # dark grey background
    assert np.all(frame.depth[frame.segmentation == -1] == 0)
    frame = renderer.render(scene + [wall(0.6, segment_id=11)], intr, CAMERA_AT_ORIGIN)
    assert set(np.unique(frame.segmentation)) == {3, 7, 11}


# --- noise ---------------------------------------------------------------------------------------------


@pytest.mark.parametrize("z", [0.3, 0.5, 0.7])
@pytest.mark.parametrize("preset", INTRINSICS_PRESETS)
def test_fast_plane_rms_matches_intel_formula(renderer, preset, z):
    sensor = sensor_model_preset(preset)
    clean = renderer.render([wall(z)], sensor.intrinsics, CAMERA_AT_ORIGIN).depth
    # The formula describes the matcher's disparity noise; the 1 mm output unit adds its own q^2/12,
    # which at 0.3 m is as large as the noise, so it is switched off here and checked below.
    params = D435NoiseParams(depth_quant_m=0.0)
    noisy = apply_noise(clean, sensor, "fast", np.random.default_rng(1), params)
    assert plane_fit_rms(noisy) == pytest.approx(formula_rms(z, sensor, params.subpixel_px), rel=0.25)


@pytest.mark.parametrize("z", [0.5, 0.7])
@pytest.mark.parametrize("preset", INTRINSICS_PRESETS)
def test_fast_plane_rms_with_1mm_output_unit(renderer, preset, z):
    sensor = sensor_model_preset(preset)
    clean = renderer.render([wall(z)], sensor.intrinsics, CAMERA_AT_ORIGIN).depth
    params = D435NoiseParams()
    noisy = apply_noise(clean, sensor, "fast", np.random.default_rng(2), params)
    valid = noisy[noisy > 0].astype(np.float64)
    np.testing.assert_allclose(valid * 1000.0, np.round(valid * 1000.0), atol=1e-3)  # on the 1 mm grid
    expected = np.hypot(formula_rms(z, sensor, params.subpixel_px), params.depth_quant_m / np.sqrt(12.0))
    assert plane_fit_rms(noisy) == pytest.approx(expected, rel=0.25)


@pytest.mark.parametrize("preset", INTRINSICS_PRESETS)
def test_below_min_z_returns_nothing(renderer, preset):
    sensor = sensor_model_preset(preset)
    rng = np.random.default_rng(3)
    near = renderer.render([wall(0.9 * sensor.min_depth_m)], sensor.intrinsics, CAMERA_AT_ORIGIN).depth
    assert np.all(near > 0)
    assert np.all(apply_noise(near, sensor, "fast", rng) == 0)
    ok = renderer.render([wall(1.1 * sensor.min_depth_m)], sensor.intrinsics, CAMERA_AT_ORIGIN).depth
    assert np.mean(apply_noise(ok, sensor, "fast", rng) > 0) > 0.5


@pytest.mark.parametrize("z", [0.3, 0.5, 0.7])
def test_left_invalid_band_is_fB_over_Z_wide(renderer, z):
    sensor = sensor_model_preset("d435_848x480")
    clean = renderer.render([wall(z)], sensor.intrinsics, CAMERA_AT_ORIGIN).depth
    noisy = apply_noise(clean, sensor, "fast", np.random.default_rng(4))
    first_valid = np.argmax(noisy > 0, axis=1)
    expected = sensor.stereo_focal_px * sensor.baseline_m / z  # 71.7 / 43.0 / 30.7 px
    assert np.median(first_valid) == pytest.approx(expected, abs=2.0)
    assert np.all(noisy[:, : int(expected)] == 0)
    assert np.mean(noisy[:, int(expected) + 2 :] > 0) > 0.99


def test_colour_aligned_preset_has_no_left_band(renderer):
    """GraspNet's 1280x720 frame is the colour camera's (HFOV ~69 deg), which sits inside the right IR
    imager's 90 deg view at 0.5 m: the IR left band falls outside the image."""
    sensor = sensor_model_preset("graspnet_1280x720")
    clean = renderer.render([wall(0.5)], sensor.intrinsics, CAMERA_AT_ORIGIN).depth
    noisy = apply_noise(clean, sensor, "fast", np.random.default_rng(5))
    assert np.mean(noisy[:, :5] > 0) > 0.99


def test_occlusion_crescent_and_edge_dropout_sit_left_of_foreground(renderer):
    sensor = sensor_model_preset("d435_848x480")
    z_fg, z_bg = 0.4, 0.6
    scene = [wall(z_bg), box((0.1, 0.1, 0.05), (0.0, 0.0, z_fg + 0.025), segment_id=2)]
    frame = renderer.render(scene, sensor.intrinsics, CAMERA_AT_ORIGIN)
    rows = np.flatnonzero((frame.segmentation == 2).any(axis=1))[5:-5]
    left = np.argmax(frame.segmentation[rows] == 2, axis=1)  # first box column per row
    right = sensor.intrinsics.width - np.argmax(frame.segmentation[rows, ::-1] == 2, axis=1)

    no_dropout = apply_noise(frame.depth, sensor, "fast", np.random.default_rng(6),
                             D435NoiseParams(edge_dropout_prob=0.0))
    widths = [np.count_nonzero(no_dropout[r, max(c - 40, 0) : c] == 0) for r, c in zip(rows, left)]
    crescent = sensor.stereo_focal_px * sensor.baseline_m * (1 / z_fg - 1 / z_bg)  # 17.9 px
    assert np.median(widths) == pytest.approx(crescent, abs=2.0)
    right_holes = [np.count_nonzero(no_dropout[r, c : c + 10] == 0) for r, c in zip(rows, right)]
    assert sum(right_holes) == 0

    # A 1 cm step leaves almost no crescent; edge dropout then takes the left edge band only.
    low = [wall(0.5), box((0.1, 0.1, 0.05), (0.0, 0.0, 0.49 + 0.025), segment_id=2)]
    frame = renderer.render(low, sensor.intrinsics, CAMERA_AT_ORIGIN)
    rows = np.flatnonzero((frame.segmentation == 2).any(axis=1))[5:-5]
    left = np.argmax(frame.segmentation[rows] == 2, axis=1)
    right = sensor.intrinsics.width - np.argmax(frame.segmentation[rows, ::-1] == 2, axis=1)
    always = apply_noise(frame.depth, sensor, "fast", np.random.default_rng(7),
                         D435NoiseParams(edge_dropout_prob=1.0, occlusion_holes=False))
    never = apply_noise(frame.depth, sensor, "fast", np.random.default_rng(7),
                        D435NoiseParams(edge_dropout_prob=0.0, occlusion_holes=False))
    assert np.all(always[rows, left] == 0) and np.all(always[rows, left - 1] == 0)
    assert np.all(never[rows, left] > 0) and np.all(never[rows, left - 1] > 0)
    assert np.all(always[rows, right] > 0) and np.all(always[rows, right - 1] > 0)


def test_same_seed_same_depth_other_seed_other_depth(renderer):
    sensor = sensor_model_preset("d435_848x480")
    scene = [wall(0.55), box((0.05, 0.08, 0.04), (0.02, -0.03, 0.5), segment_id=4)]
    clean = renderer.render(scene, sensor.intrinsics, CAMERA_AT_ORIGIN).depth
    a = apply_noise(clean, sensor, "fast", np.random.default_rng(123))
    b = apply_noise(clean, sensor, "fast", np.random.default_rng(123))
    c = apply_noise(clean, sensor, "fast", np.random.default_rng(124))
    assert a.dtype == np.float32
    assert a.tobytes() == b.tobytes()
    assert not np.array_equal(a, c)
    assert a.tobytes() != clean.tobytes()


def test_bad_tier_and_inputs_raise_config_error():
    sensor = sensor_model_preset("d435_848x480")
    depth = np.full((480, 848), 0.5, np.float32)
    assert NOISE_TIERS[:2] == ("ideal", "fast")  # issue 17's tiers follow (tests/test_sensor_noise_tiers.py)
    with pytest.raises(ConfigError, match="ideal, fast"):
        apply_noise(depth, sensor, "kinect", np.random.default_rng(0))
    with pytest.raises(ConfigError, match="ideal, fast"):
        D435Camera(noise_tier="kinect")
    with pytest.raises(ConfigError, match="Generator"):
        apply_noise(depth, sensor, "fast", 0)
    with pytest.raises(ConfigError, match="sensor model's image"):
        apply_noise(depth[:100], sensor, "fast", np.random.default_rng(0))
    with pytest.raises(ConfigError, match="edge_dropout_prob"):
        D435NoiseParams(edge_dropout_prob=1.5)
    with pytest.raises(ConfigError, match="d435_848x480"):
        D435Camera.from_preset("realsense")


@pytest.mark.parametrize("tier", NOISE_TIERS)
def test_camera_capture(tier):
    camera = D435Camera.from_preset("d435_848x480", noise_tier=tier)
    scene = [
        box((1.0, 1.0, 0.04), (0.5, 0.0, -0.02), segment_id=0),
        box((0.04, 0.06, 0.03), (0.5, 0.02, 0.015), segment_id=1, rgb=(20, 120, 220)),
    ]
    frame = camera.capture(scene, np.random.default_rng(9))
    again = camera.capture(scene, np.random.default_rng(9))
    assert isinstance(frame, CameraFrame)
    assert frame.depth.shape == (480, 848) and frame.depth.dtype == np.float32
    assert frame.rgb.shape == (480, 848, 3) and frame.segmentation.shape == (480, 848)
    assert frame.intrinsics == camera.intrinsics
    np.testing.assert_allclose(frame.T_world_camera, TripodMount().T_world_camera)
    assert frame.depth.tobytes() == again.depth.tobytes()
    assert set(np.unique(frame.segmentation)) <= {-1, 0, 1} and np.any(frame.segmentation == 1)
    obj = frame.segmentation == 1
    assert np.median(frame.depth[obj & (frame.depth > 0)]) < np.median(frame.depth[frame.segmentation == 0])
    clone = pickle.loads(pickle.dumps(camera))  # e.g. shipped to a Ray worker after use
    assert clone == camera
    assert clone.capture(scene, np.random.default_rng(9)).depth.tobytes() == frame.depth.tobytes()
    obs = frame.to_observation(privileged=True)
    assert obs.privileged["segmentation"] is frame.segmentation
    assert frame.to_observation().privileged == {}
