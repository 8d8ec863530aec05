"""Depth -> cloud, workspace crop, voxels and normals, and the gripper collision regions."""

from __future__ import annotations

import numpy as np
import pytest

from grasp_bench.errors import ConfigError
from grasp_bench.grasp import GraspSet, approach_to_rotation
from grasp_bench.observation import CameraIntrinsics, Observation
from grasp_bench.pointcloud import (
    FRANKA_HAND,
    GRASPNET_GRIPPER,
    GripperCollisionChecker,
    crop_workspace,
    depth_to_points,
    estimate_normals,
    lowest_gripper_z,
    table_collision_mask,
    transform_points,
    voxel_down_sample,
    workspace_mask,
    workspace_points,
)
from grasp_bench.workspace import Workspace

K = CameraIntrinsics(width=64, height=48, fx=50.0, fy=52.0, cx=31.5, cy=23.0)


def _look_down(eye=(0.5, 0.0, 0.5)) -> np.ndarray:
    """T_world_camera of a camera above the table looking straight down (image x = world -y)."""
    T = np.eye(4)
    T[:3, :3] = np.array([[0.0, -1.0, 0.0], [-1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])
    T[:3, 3] = eye
    return T


def test_depth_to_points_pinhole_and_invalid():
    depth = np.full((K.height, K.width), 0.5, np.float32)
    depth[3, 7] = 0.0
    depth[4, 8] = np.nan
    pts = depth_to_points(depth, K)
    assert pts.shape == (48, 64, 3) and pts.dtype == np.float32
    assert np.all(np.isnan(pts[3, 7])) and np.all(np.isnan(pts[4, 8]))
    u, v = 40, 10
    np.testing.assert_allclose(pts[v, u], [(u - K.cx) * 0.5 / K.fx, (v - K.cy) * 0.5 / K.fy, 0.5], rtol=1e-6)
    # Re-projection lands on the pixel.
    p = pts[v, u]
    assert np.isclose(K.fx * p[0] / p[2] + K.cx, u) and np.isclose(K.fy * p[1] / p[2] + K.cy, v)
    with pytest.raises(ConfigError, match="intrinsics"):
        depth_to_points(np.zeros((10, 10), np.float32), K)


def test_workspace_crop_keeps_points_above_the_table_square():
    T = _look_down()
    world = np.array(
        [[0.5, 0.0, 0.01], [0.64, 0.14, 0.1], [0.5, 0.0, 0.001], [0.66, 0.0, 0.01], [0.5, 0.0, 0.2], [np.nan] * 3]
    )
    cam = transform_points(np.linalg.inv(T), world)
    assert workspace_mask(cam, T).tolist() == [True, True, False, False, False, False]
    np.testing.assert_allclose(crop_workspace(cam, T), cam[:2])
    box = Workspace(center_xy=(0.66, 0.0), half_extent_m=0.02, z_min_m=0.0, z_max_m=0.05)
    assert workspace_mask(cam, T, box).tolist() == [False, False, False, True, False, False]
    with pytest.raises(ConfigError):
        Workspace(half_extent_m=-1.0)


def test_workspace_points_equals_full_backprojection_then_crop():
    rng = np.random.default_rng(0)
    intr = CameraIntrinsics(width=320, height=240, fx=300.0, fy=300.0, cx=160.0, cy=120.0)
    T = _look_down(eye=(0.45, 0.02, 0.6))
    depth = rng.uniform(0.4, 0.62, (240, 320)).astype(np.float32)
    depth[rng.random(depth.shape) < 0.1] = 0.0
    obs = Observation(depth=depth, rgb=np.zeros((240, 320, 3), np.uint8), intrinsics=intr, T_world_camera=T)
    box = Workspace(z_min_m=-0.01)
    fast = workspace_points(obs, box)
    assert np.array_equal(workspace_points(obs), workspace_points(obs, obs.workspace))  # its own, by default
    full = transform_points(T, depth_to_points(depth, intr).reshape(-1, 3).astype(np.float64))
    ref = full[box.contains(full)]
    assert len(fast) == len(ref) > 1000
    np.testing.assert_allclose(fast, ref, atol=1e-6)


def test_voxel_down_sample_and_normals_face_the_camera():
    g = np.stack(np.meshgrid(np.linspace(0, 0.1, 101), np.linspace(0, 0.1, 101), indexing="ij"), -1).reshape(-1, 2)
    plane = np.concatenate([g, np.full((len(g), 1), 0.3)], axis=1)  # z = 0.3 plane, camera at the origin
    down = voxel_down_sample(plane, 0.01)
    assert 100 <= len(down) <= 121
    np.testing.assert_allclose(down, voxel_down_sample(plane[::-1], 0.01), atol=1e-12)  # order-independent
    n = estimate_normals(down, radius=0.025)
    np.testing.assert_allclose(n, np.tile([0.0, 0.0, -1.0], (len(n), 1)), atol=1e-6)
    n_far = estimate_normals(down, radius=0.025, camera_location=(0.05, 0.05, 1.0))
    assert np.all(n_far[:, 2] > 0.999)
    assert voxel_down_sample(np.zeros((0, 3)), 0.01).shape == (0, 3)
    with pytest.raises(ConfigError):
        voxel_down_sample(plane, 0.0)


# -- collision regions ------------------------------------------------------------------------------
def _reference_counts(points, grasps, geometry, approach_dist):
    """graspnetAPI ModelFreeCollisionDetector's masks, written out densely (M x N) from the description in
    research/grasp_models.md §7, plus the palm box."""
    fw, L = geometry.finger_width_m, geometry.finger_length_m
    approach_dist = max(approach_dist, fw)
    T, R = grasps.translations, grasps.rotations
    h, d, w = grasps.heights[:, None], grasps.depths[:, None], grasps.widths[:, None]
    loc = np.matmul(points[None] - T[:, None], R)
    x, y, z = loc[..., 0], loc[..., 1], loc[..., 2]
    m1 = (z > -h / 2) & (z < h / 2)
    m2 = (x > d - L) & (x < d)
    m3, m4 = y > -(w / 2 + fw), y < -w / 2
    m5, m6 = y < (w / 2 + fw), y > w / 2
    m7 = (x <= d - L) & (x > d - L - fw)
    m8 = (x <= d - L - fw) & (x > d - L - fw - approach_dist)
    out = {
        "fingers": (m1 & m2 & m3 & m4).sum(1) + (m1 & m2 & m5 & m6).sum(1),
        "bottom": (m1 & m3 & m5 & m7).sum(1),
        "shift": (m1 & m3 & m5 & m8).sum(1),
        "inner": (m1 & m2 & ~m4 & ~m6).sum(1),
    }
    if geometry.has_palm:
        out["palm"] = (
            (x <= d - L) & (x > d - L - geometry.palm_depth_m) & (np.abs(y) < geometry.palm_half_width_m)
            & (np.abs(z) < geometry.palm_half_height_m)
        ).sum(1)
    return out


def _random_grasps(rng, n, centre, spread):
    approach = rng.normal(size=(n, 3))
    return GraspSet.from_components(
        scores=rng.random(n),
        widths=rng.uniform(0.0, 0.08, n),
        depths=rng.uniform(0.0, 0.04, n),
        rotations=approach_to_rotation(approach, rng.uniform(0, np.pi, n)),
        translations=centre + rng.uniform(-spread, spread, (n, 3)),
        heights=rng.uniform(0.01, 0.03, n),
    )


@pytest.mark.parametrize("geometry", [GRASPNET_GRIPPER, FRANKA_HAND], ids=["graspnet", "franka"])
def test_region_counts_match_dense_reference(geometry):
    rng = np.random.default_rng(1)
    points = rng.uniform(-0.12, 0.12, (3000, 3))
    grasps = _random_grasps(rng, 150, np.zeros(3), 0.05)
    checker = GripperCollisionChecker(points, voxel_size=None, geometry=geometry, spacing_m=0.005)
    got = checker.region_counts(grasps, approach_dist=0.03)
    ref = _reference_counts(points, grasps, geometry, 0.03)
    for name, counts in ref.items():
        np.testing.assert_array_equal(got[name], counts, err_msg=name)
    assert sum(int(c.sum()) for c in ref.values()) > 1000  # the regions were exercised


def test_detect_follows_upstream_iou_rule():
    # One top-down grasp (camera-like frame: approach +z), width 4 cm, depth 2 cm, height 2 cm.
    g = GraspSet.from_components(
        scores=[1.0], widths=[0.04], depths=[0.02], rotations=approach_to_rotation(np.array([[0.0, 0.0, 1.0]])),
        translations=[[0.0, 0.0, 0.0]], heights=0.02,
    )
    R = g.rotations[0]

    def at(local):
        return np.atleast_2d(local) @ R.T

    inner = at([0.01, 0.0, 0.0])  # between the fingers
    finger = at([0.01, 0.025, 0.0])  # inside the right finger
    bottom = at([0.02 - 0.06 - 0.005, 0.0, 0.0])
    shift = at([0.02 - 0.06 - 0.01 - 0.02, 0.0, 0.0])
    outside = at([0.01, 0.04, 0.0])
    for pts, collide in [(inner, False), (outside, False), (finger, True), (bottom, True), (shift, True)]:
        checker = GripperCollisionChecker(pts, voxel_size=None, spacing_m=0.005)
        assert checker.detect(g, approach_dist=0.05, collision_thresh=0.0).tolist() == [collide]
    many = np.repeat(finger, 3, axis=0)
    checker = GripperCollisionChecker(many, voxel_size=None, spacing_m=0.005)
    ratio = checker.collision_ratio(g, approach_dist=0.05)
    assert 0 < ratio[0] < 0.1
    assert checker.detect(g, collision_thresh=ratio[0] * 1.01).tolist() == [False]
    assert checker.detect(g, collision_thresh=ratio[0] * 0.99).tolist() == [True]
    assert GripperCollisionChecker(inner, voxel_size=None).empty(g).tolist() == [False]
    assert GripperCollisionChecker(outside, voxel_size=None).empty(g).tolist() == [True]
    assert GripperCollisionChecker(np.zeros((0, 3)), voxel_size=None).detect(g).tolist() == [False]


def test_table_collision_of_fingertips():
    T = _look_down()
    R_world = approach_to_rotation(np.array([[0.0, 0.0, -1.0]]))  # straight down
    R_cam = np.linalg.inv(T)[:3, :3] @ R_world[0]
    tips = np.array([0.01, -0.01])  # fingertip heights above the table
    depth = 0.02
    t_world = np.stack([[0.5, 0.0, z + depth] for z in tips])
    t_cam = transform_points(np.linalg.inv(T), t_world)
    g = GraspSet.from_components(scores=[1, 1], widths=0.03, depths=depth, rotations=np.stack([R_cam] * 2), translations=t_cam)
    np.testing.assert_allclose(lowest_gripper_z(g, T, GRASPNET_GRIPPER), tips, atol=1e-9)
    assert table_collision_mask(g, T, GRASPNET_GRIPPER).tolist() == [False, True]
    assert table_collision_mask(g, T, GRASPNET_GRIPPER, tolerance_m=0.02).tolist() == [False, False]


def test_the_franka_hand_data_matches_the_urdf_pad_boxes():
    # robots/fr3/franka_hand.json is the one copy of the hand's numbers in code; the URDF the physics
    # loads must have the same pad box (height x thickness x length, link frame x y z).
    import xml.etree.ElementTree as ET

    from grasp_bench.paths import robots_dir
    from grasp_bench.pointcloud import FRANKA_HAND

    root = ET.parse(robots_dir() / "fr3" / "fr3_franka_hand.urdf").getroot()
    boxes = {tuple(float(v) for v in box.get("size").split()) for box in root.iter("box")}
    assert (FRANKA_HAND.pad_height_m, FRANKA_HAND.finger_width_m, FRANKA_HAND.pad_length_m) in boxes
