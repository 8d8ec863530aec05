"""Issue 17's sensor tiers: correlated error, per-unit noise levels, IR materials, the active-stereo tier,
and the fidelity statistics that compare them."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest
import trimesh

from grasp_bench.errors import ConfigError
from grasp_bench.scene.object_set import load_object_set
from grasp_bench.sensors.camera import D435Camera
from grasp_bench.sensors.correlated import D435_UNITS, correlated_field
from grasp_bench.sensors.fidelity import depth_statistics, format_statistics
from grasp_bench.sensors.intrinsics import sensor_model_preset
from grasp_bench.sensors.materials import (
    IR_MATERIAL_NAMES,
    instance_materials,
    load_ir_materials,
    material_from_rgb,
)
from grasp_bench.sensors.noise import NOISE_TIERS, apply_noise
from grasp_bench.sensors.raycast import MeshInstance, RaycastRenderer

SENSOR = sensor_model_preset("d435_848x480")
FB = SENSOR.stereo_focal_px * SENSOR.baseline_m


def tilted_plane(camera: D435Camera, z_centre: float, tilt_deg: float = 35.0) -> MeshInstance:
    """A large slab whose face crosses the optical axis at ``z_centre``, tilted about the camera x axis
    (so that the disparity varies across the image, as a table's does)."""
    mesh = trimesh.creation.box(extents=(3.0, 3.0, 0.02))
    T = trimesh.transformations.rotation_matrix(np.radians(tilt_deg), (1, 0, 0))
    T[:3, 3] = (0.0, 0.0, z_centre + 0.01)
    return MeshInstance(mesh.vertices, mesh.faces, camera.T_world_camera @ T, 0, ir_material="matte")


def table_with_boxes(material: str) -> list[MeshInstance]:
    table = trimesh.creation.box(extents=(1.0, 1.2, 0.05))
    T = np.eye(4)
    T[:3, 3] = (0.5, 0.0, -0.025)
    scene = [MeshInstance(table.vertices, table.faces, T, 0, (150, 140, 130), "matte")]
    for i, (x, y) in enumerate([(0.45, -0.08), (0.55, 0.0), (0.45, 0.08)]):
        box = trimesh.creation.box(extents=(0.06, 0.04, 0.03))
        Tb = np.eye(4)
        Tb[:3, 3] = (x, y, 0.015)
        scene.append(MeshInstance(box.vertices, box.faces, Tb, i + 1, (200, 200, 200), material))
    return scene


@pytest.fixture(scope="module")
def stereo_camera() -> D435Camera:
    pytest.importorskip("cv2")
    return D435Camera(noise_tier="stereo")


def band_rms(stats: dict) -> list[tuple[float, float]]:
    """(median depth, median RMS mm) of the bands with enough patches."""
    return [(b["median_depth_m"], b["median_rms_mm"]) for b in stats["plane_fit_rms_by_band"].values()
            if b["patches"] >= 8]


# --- registry -----------------------------------------------------------------------------------------


def test_new_tiers_are_registered_and_fast_is_unchanged_by_a_material_map():
    for tier in ("fast_correlated", "fast_correlated_noisy", "stereo"):
        assert tier in NOISE_TIERS
    depth = np.full((SENSOR.intrinsics.height, SENSOR.intrinsics.width), 0.5, np.float32)
    dark = np.full(depth.shape, IR_MATERIAL_NAMES.index("dark"), np.uint8)
    plain = apply_noise(depth, SENSOR, "fast", np.random.default_rng(0))
    with_map = apply_noise(depth, SENSOR, "fast", np.random.default_rng(0), material=dark)
    np.testing.assert_array_equal(plain, with_map)  # `fast` reads no material: its output cannot move
    with pytest.raises(ConfigError, match="D435Camera"):
        apply_noise(depth, SENSOR, "stereo", np.random.default_rng(0))
    with pytest.raises(ConfigError, match="uint8"):
        apply_noise(depth, SENSOR, "fast_correlated", np.random.default_rng(0), material=dark.astype(int))


# --- correlated field and tier ------------------------------------------------------------------------


@pytest.mark.parametrize("length", [4.0, 12.0])
def test_correlated_field_has_unit_variance_and_the_stated_correlation_length(length):
    field = correlated_field((240, 400), length, np.random.default_rng(1))
    assert abs(field.std() - 1.0) < 0.1
    lag = int(length)
    rho = np.mean(field[:, :-lag] * field[:, lag:]) / field.var()
    assert rho == pytest.approx(np.exp(-1.0), abs=0.1)  # exp(-(r / l)^2) at r = l


def test_correlated_tier_residuals_are_correlated_and_fast_ones_are_not():
    renderer = RaycastRenderer()
    camera = D435Camera(noise_tier="ideal")
    depth = renderer.render([tilted_plane(camera, 0.5)], SENSOR.intrinsics, camera.T_world_camera).depth
    lag1 = {}
    for tier in ("fast", "fast_correlated"):
        stats = depth_statistics(apply_noise(depth, SENSOR, tier, np.random.default_rng(2)))
        lag1[tier] = stats["residual_autocorrelation"]["1"]
    assert abs(lag1["fast"]) < 0.05
    assert lag1["fast_correlated"] > 0.15


def test_unit_presets_order_the_noise_level():
    assert D435_UNITS["best_case"].subpixel_px < D435_UNITS["intel_typical"].subpixel_px
    assert D435_UNITS["intel_typical"].subpixel_px < D435_UNITS["anygrasp_sample"].subpixel_px
    assert D435_UNITS["anygrasp_sample"].subpixel_px < D435_UNITS["noisy_unit"].subpixel_px
    depth = np.full((SENSOR.intrinsics.height, SENSOR.intrinsics.width), 0.5, np.float32)
    rms = {}
    for tier in ("fast_correlated", "fast_correlated_noisy"):
        out = apply_noise(depth, SENSOR, tier, np.random.default_rng(3))[:, 100:]
        rms[tier] = float(np.std(out[out > 0]))
    assert rms["fast_correlated_noisy"] > 1.4 * rms["fast_correlated"]


@pytest.mark.parametrize("tier", ["fast_correlated", "stereo"])
def test_dark_objects_lose_more_pixels_than_matte_ones(tier):
    if tier == "stereo":
        pytest.importorskip("cv2")
    camera = D435Camera(noise_tier=tier)
    valid = {}
    for material in ("matte", "dark"):
        frame = camera.capture(table_with_boxes(material), np.random.default_rng(4))
        objects = frame.segmentation > 0
        valid[material] = float((frame.depth[objects] > 0).mean())
    assert valid["matte"] > 0.9
    assert valid["dark"] < valid["matte"] - 0.2


@pytest.mark.parametrize("tier", ["fast_correlated", "stereo"])
def test_same_seed_same_depth(tier):
    if tier == "stereo":
        pytest.importorskip("cv2")
    scene = table_with_boxes("matte")
    a = D435Camera(noise_tier=tier).capture(scene, np.random.default_rng(5)).depth
    b = D435Camera(noise_tier=tier).capture(scene, np.random.default_rng(5)).depth
    c = D435Camera(noise_tier=tier).capture(scene, np.random.default_rng(6)).depth
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(a, c)


# --- stereo -------------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def stereo_planes(stereo_camera) -> dict[float, dict]:
    return {z: depth_statistics(stereo_camera.capture([tilted_plane(stereo_camera, z)], np.random.default_rng(7)).depth)
            for z in (0.35, 0.5)}


def test_stereo_plane_rms_grows_with_z_squared(stereo_planes):
    points = [p for stats in stereo_planes.values() for p in band_rms(stats)]
    z = np.array([p[0] for p in points])
    rms = np.array([p[1] for p in points])
    assert z.max() / z.min() > 1.5
    # Fit rms = a z^k: Intel's formula has k = 2 (research/depth_sim.md §1.2). Measured here (issue 17
    # settings): k = 1.63, and 1.82 without the 1 mm output unit, a floor of 0.29 mm that weighs most on
    # the near plane (a real z16 stream has it too).
    k, _ = np.polyfit(np.log(z), np.log(rms), 1)
    assert 1.5 < k < 2.5
    # The level: within 2.5x of Intel's formula with the measured real subpixel (s = 0.09); see
    # results/sensor_fidelity.md for where it stands.
    ratio = rms / (1000 * z * z * 0.09 / FB)
    assert np.all((ratio > 0.7) & (ratio < 2.5))


def test_stereo_residuals_are_correlated(stereo_planes):
    assert stereo_planes[0.5]["residual_autocorrelation"]["1"] > 0.5


def test_stereo_left_band_is_fB_over_Z_wide(stereo_camera):
    # A fronto-parallel wall at 0.5 m: the band is f B / Z = 43 px (depth_sim.md §1.2).
    wall = trimesh.creation.box(extents=(4.0, 4.0, 0.1))
    T = np.eye(4)
    T[:3, 3] = (0.0, 0.0, 0.55)
    frame = stereo_camera.capture([MeshInstance(wall.vertices, wall.faces, stereo_camera.T_world_camera @ T, 0)],
                                  np.random.default_rng(8))
    band = depth_statistics(frame.depth)["left_band_px"]
    assert abs(band - FB / 0.5) <= 3


def test_stereo_search_reaches_the_nearest_depth_it_is_set_for():
    from grasp_bench.sensors.noise import D435NoiseParams
    from grasp_bench.sensors.stereo import StereoParams, StereoRig

    rig = StereoRig(SENSOR, D435NoiseParams())
    assert rig.num_disparities % 16 == 0 and FB / rig.num_disparities <= rig.params.search_min_depth_m
    assert FB / (rig.num_disparities - 16) > rig.params.search_min_depth_m  # the least such multiple of 16
    assert StereoRig(SENSOR, D435NoiseParams(), params=StereoParams(num_disparities=128)).num_disparities == 128
    with pytest.raises(ConfigError, match="multiple of 16"):
        StereoParams(num_disparities=100)
    with pytest.raises(ConfigError, match="search_min_depth_m"):
        StereoParams(search_min_depth_m=0.0)


def test_stereo_rejects_colour_registered_presets():
    pytest.importorskip("cv2")
    camera = D435Camera.from_preset("graspnet_1280x720", noise_tier="stereo")
    with pytest.raises(ConfigError, match="IR-frame"):
        camera.capture(table_with_boxes("matte"), np.random.default_rng(0))


# --- materials ----------------------------------------------------------------------------------------


def test_every_delicate_object_has_a_known_ir_material():
    objects = load_object_set("delicate")
    materials = load_ir_materials(objects)
    assert set(materials) == set(objects.names())
    assert set(materials.values()) <= set(IR_MATERIAL_NAMES)
    assert materials["marker"] == "dark" and materials["teaspoon"] == "shiny_metal"


def test_sets_without_a_materials_file_fall_back_to_colour(tmp_path):
    assert material_from_rgb((10, 10, 12)) == "dark"
    assert material_from_rgb((200, 30, 30)) == "matte"
    objects = load_object_set("delicate")
    (tmp_path / "ir_materials.json").write_text(json.dumps({"version": 1, "materials": {"nope": "matte"}}))

    moved = dataclasses.replace(objects, root=tmp_path)  # the same set, read from another folder
    with pytest.raises(ConfigError, match="nope"):
        load_ir_materials(moved)
    (tmp_path / "ir_materials.json").unlink()
    fallback = load_ir_materials(moved)
    assert fallback["marker"] == "dark" and fallback["eraser"] == "matte"


def test_the_simulated_world_hands_the_camera_each_objects_material():
    from grasp_bench.sim.pybullet_world import PyBulletWorld

    objects = load_object_set("delicate")
    expected = load_ir_materials(objects)
    names = ("marker", "teaspoon", "pen", "eraser")
    with PyBulletWorld() as world:
        for i, name in enumerate(names):
            T = np.eye(4)
            T[:3, 3] = (0.45 + 0.05 * i, 0.0, 0.03)
            world.add_object(i, objects.get(name), T)
        instances = world.mesh_instances()
    by_segment = {inst.segment_id: inst.ir_material for inst in instances}
    assert by_segment == {0: "matte", **{i + 1: expected[n] for i, n in enumerate(names)}}
    assert {by_segment[1], by_segment[2], by_segment[3]} == {"dark", "shiny_metal", "translucent"}


def test_instance_materials_map_segments():
    seg = np.array([[-1, 0], [1, 1]], np.int32)
    scene = table_with_boxes("dark")[:2]
    index = instance_materials(scene, seg)
    names = [[IR_MATERIAL_NAMES[i] for i in row] for row in index]
    assert names == [["matte", "matte"], ["dark", "dark"]]


# --- statistics ---------------------------------------------------------------------------------------


def test_statistics_on_a_synthetic_frame():
    rng = np.random.default_rng(9)
    depth = np.full((200, 320), 0.5, np.float32)
    depth[:, :30] = 0.0  # a left band
    depth[80:120, 150:200] = 0.45  # a box: a depth edge around it
    depth[80:120, 147:150] = 0.0  # its crescent of holes on the left, 3 px wide
    depth += np.where(depth > 0, rng.normal(0, 0.001, depth.shape), 0).astype(np.float32)
    stats = depth_statistics(depth)
    assert stats["left_band_px"] == 30
    assert stats["invalid_near_edges"] > 0.05 and stats["invalid_elsewhere"] == 0.0
    band = stats["plane_fit_rms_by_band"]["0.50-0.55"]
    assert band["median_rms_mm"] == pytest.approx(1.0, rel=0.15)
    assert abs(stats["residual_autocorrelation"]["1"]) < 0.1
    assert "plane-fit RMS" in format_statistics(stats)


def test_sensor_stats_command(tmp_path, capsys):
    from grasp_bench.cli import main

    depth = np.full((120, 200), 500, np.uint16)  # a z16 frame, mm
    depth[:, :12] = 0
    np.save(tmp_path / "depth.npy", depth)
    assert main(["sensor-stats", str(tmp_path / "depth.npy"), "--json"]) == 0
    stats = json.loads(capsys.readouterr().out)
    assert stats["left_band_px"] == 12 and stats["neighbour_equal_fraction"] == 1.0
    assert stats["residual_autocorrelation"]["1"] is None  # a perfect plane has no error to correlate
    assert main(["sensor-stats", str(tmp_path / "missing.npy")]) == 1


def test_a_used_stereo_camera_pickles_and_gives_the_same_frame(stereo_camera):
    import pickle

    scene = table_with_boxes("matte")
    before = stereo_camera.capture(scene, np.random.default_rng(10)).depth  # caches pattern and matcher
    copy = pickle.loads(pickle.dumps(stereo_camera))  # as sent to a Ray worker
    np.testing.assert_array_equal(copy.capture(scene, np.random.default_rng(10)).depth, before)
