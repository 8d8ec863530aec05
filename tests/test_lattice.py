"""The network output lattice: expressible grasps stay put, others move to their nearest neighbour."""

import numpy as np
import pytest

from grasp_bench.errors import ConfigError
from grasp_bench.grasp import approach_to_rotation
from grasp_bench.policies.labels import LabelReplayConfig
from grasp_bench.policies.neural.ops import grasp_views
from grasp_bench.simgraspnet.lattice import snap_centres, snap_rotations


def _random_pose(seed: int) -> np.ndarray:
    q, _ = np.linalg.qr(np.random.default_rng(seed).normal(size=(3, 3)))
    T = np.eye(4)
    T[:3, :3] = q * np.sign(np.linalg.det(q))
    T[:3, 3] = (0.5, 0.1, 0.4)
    return T


def _angle_deg(A: np.ndarray, B: np.ndarray) -> np.ndarray:
    return np.degrees(np.arccos(np.clip((np.einsum("nij,nij->n", A, B) - 1) / 2, -1, 1)))


def test_a_grasp_on_the_lattice_is_unchanged():
    T = _random_pose(0)
    views = grasp_views(300).astype(np.float64)
    R_cam = approach_to_rotation(-views[[3, 150, 299]], np.array([0, 5, 11]) * np.pi / 12)
    R_world = np.einsum("ij,njk->nik", T[:3, :3], R_cam)
    np.testing.assert_allclose(snap_rotations(R_world, T), R_world, atol=1e-12)


def test_an_off_lattice_grasp_moves_to_a_near_template_and_bin():
    T = _random_pose(1)
    rng = np.random.default_rng(2)
    approach = rng.normal(size=(200, 3))
    approach /= np.linalg.norm(approach, axis=1, keepdims=True)
    R_world = approach_to_rotation(approach, rng.uniform(0, np.pi, 200))
    snapped = snap_rotations(R_world, T)
    # still rotations, and close: half the 300-view spacing (~6 deg) plus half an angle bin (7.5 deg)
    np.testing.assert_allclose(np.einsum("nji,njk->nik", snapped, snapped), np.broadcast_to(np.eye(3), (200, 3, 3)), atol=1e-9)
    flipped = snapped @ np.diag([1.0, -1.0, -1.0])  # the jaws are symmetric
    dist = np.minimum(_angle_deg(snapped, R_world), _angle_deg(flipped, R_world))
    assert dist.max() < 15.0
    assert dist.mean() > 1.0  # random grasps are almost never on the lattice already
    np.testing.assert_allclose(snap_rotations(snapped, T), snapped, atol=1e-9)  # idempotent


def test_centres_snap_to_the_nearest_cloud_point():
    cloud = np.array([[0.0, 0.0, 0.0], [0.01, 0.0, 0.0], [0.0, 0.02, 0.0]])
    out = snap_centres(np.array([[0.009, 0.001, 0.0], [0.0, 0.015, 0.0]]), cloud)
    np.testing.assert_allclose(out, cloud[[1, 2]])


def test_the_labels_policy_refuses_an_unknown_snap():
    with pytest.raises(ConfigError, match="snap"):
        LabelReplayConfig(snap="templates")
