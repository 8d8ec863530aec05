"""The label-replay policy (``labels``): the dataset's own labels, judged in the closed loop."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import grasp_bench  # noqa: F401  (registers the envs)
from grasp_bench.errors import ConfigError, PolicyError
from grasp_bench.observation import CameraIntrinsics, Observation
from grasp_bench.policies.registry import make_policy

AA_BATTERY_SEED = 4  # ClutterClear-Pile-v0 with one object: seed 4 drops an AA battery (a lying cylinder)


@pytest.fixture(scope="module")
def label_dir(tmp_path_factory):
    return tmp_path_factory.mktemp("labels")


def _attempt(label_dir, seed: int, execute: bool = True, **options):
    env = gym.make("ClutterClear-Pile-v0", pile_size=1, noise="ideal", privileged=True)
    try:
        obs, info = env.reset(seed=seed)
        policy = make_policy("labels", {"label_dir": str(label_dir), "num_points": 48, **options})
        grasps = policy.plan(Observation.from_gym(obs, info["privileged"]))
        if not execute:
            return grasps, None
        _, _, _, _, info = env.step(grasps)
        return grasps, info["attempt"]
    finally:
        env.close()


def test_label_grasp_lifts_a_lying_battery(label_dir):
    """A cylinder 14.5 mm across lying on the table: its force-closure grasps all close near its equator,
    7 mm up, where 1-4 cm deep fingertips reach into the table; the executor lifts them clear."""
    grasps, attempt = _attempt(label_dir, AA_BATTERY_SEED)
    assert len(grasps) > 0
    assert np.all(grasps.scores > 0) and np.all(np.diff(grasps.scores) <= 0)
    assert attempt["outcome"] == "success", attempt


def test_graspnet_table_rule_masks_nearly_every_grasp_of_the_battery(label_dir):
    """The diagnosis of the collapsed networks: GraspNet's table rule (any gripper corner below the table
    collides) leaves a lying battery almost no label grasp; the executor's shift rule keeps many."""
    every = {"top_k": 100000}
    ours, _ = _attempt(label_dir, AA_BATTERY_SEED, execute=False, **every)
    graspnet, _ = _attempt(label_dir, AA_BATTERY_SEED, execute=False, graspnet_masks=True, **every)
    assert len(ours) >= 100
    assert len(graspnet) <= 0.02 * len(ours)


def test_labels_needs_privileged_state():
    k = CameraIntrinsics(width=8, height=6, fx=10.0, fy=10.0, cx=4.0, cy=3.0)
    obs = Observation(depth=np.zeros((6, 8), np.float32), rgb=np.zeros((6, 8, 3), np.uint8), intrinsics=k,
                      T_world_camera=np.eye(4))
    with pytest.raises(PolicyError, match="object_poses"):
        make_policy("labels").plan(obs)


def test_prepare_caches_each_objects_labels_before_the_first_plan(tmp_path):
    """``prepare`` (called by the runner outside the plan time limit) computes and writes the labels of
    every mesh it gets, so the plans that follow only read them."""
    from grasp_bench.scene.object_set import load_object_set

    battery = str(load_object_set("delicate").get("aa_battery").visual_mesh)
    policy = make_policy("labels", {"label_dir": str(tmp_path), "num_points": 48})
    policy.prepare((battery,))
    written = sorted(p.name for p in tmp_path.glob("*.npz"))
    assert len(written) == 1 and written[0].startswith("aa_battery_")
    again = make_policy("labels", {"label_dir": str(tmp_path), "num_points": 48})
    again.prepare((battery,))  # a hit: nothing new is written
    assert sorted(p.name for p in tmp_path.glob("*.npz")) == written
    np.testing.assert_array_equal(again._object_labels(battery)[1], policy._object_labels(battery)[1])


def test_centring_on_the_mesh_moves_grasps_along_their_closing_axes_only(label_dir):
    """The privileged ``centre_on_mesh`` diagnostic: the same grasps, each slid along its own closing axis
    onto the battery between its jaws, with the width fitted to what lies there (never wider)."""
    plain, _ = _attempt(label_dir, AA_BATTERY_SEED, execute=False)
    centred, _ = _attempt(label_dir, AA_BATTERY_SEED, execute=False, centre_on_mesh=True)
    assert len(centred) == len(plain) > 0
    np.testing.assert_array_equal(centred.rotations, plain.rotations)
    shift = centred.translations - plain.translations
    closing = plain.rotations[:, :, 1]
    np.testing.assert_allclose(np.cross(shift, closing), 0.0, atol=1e-9)
    assert np.all(centred.widths <= plain.widths + 1e-12)
    # GraspNet's labels reach from one contact across the battery (14.5 mm) and as far again (~29 mm); the
    # fitted width is the chord between the pads: the diameter, or a little more where the line is oblique
    across = plain.widths > 0.025
    assert across.any()
    assert np.all(centred.widths[across] > 0.0140) and np.all(centred.widths[across] < 0.7 * plain.widths[across])


def test_physics_tie_break_orders_equal_scores_by_the_oracle_terms(label_dir):
    """``tie_break=physics``: within one label score the grasps come in falling order of the oracle's
    verticality and centrality terms (0.25 x downward approach + 0.15 x (1 - lever / half-length)), which
    the targets' own order (graspness) does not follow."""
    import trimesh

    from grasp_bench.policies.oracle import W_CENTRAL, W_VERTICAL
    from grasp_bench.simgraspnet.scenes import grasped_object

    env = gym.make("ClutterClear-Pile-v0", pile_size=1, noise="ideal", privileged=True)
    try:
        obs, info = env.reset(seed=AA_BATTERY_SEED)
    finally:
        env.close()
    (index, pose), = info["privileged"]["object_poses"].items()
    obj = grasped_object(trimesh.load(info["privileged"]["object_meshes"][index], force="mesh", process=False),
                         np.asarray(pose))

    def terms(grasps):
        world = grasps.transformed(np.asarray(obs["T_world_camera"]))
        R, t = world.rotations, world.translations
        lever = np.linalg.norm(np.cross(obj.com_world - t, R[:, :, 1]), axis=1)
        return (W_VERTICAL * np.clip(-R[:, 2, 0], 0, 1)
                + W_CENTRAL * np.clip(1 - lever / obj.half_length_m, 0, 1)), grasps.scores

    for tie_break, ordered in (("physics", True), ("graspness", False)):
        grasps, _ = _attempt(label_dir, AA_BATTERY_SEED, execute=False, tie_break=tie_break)
        q, scores = terms(grasps)
        top = scores == scores[0]
        assert top.sum() >= 10
        assert bool(np.all(np.diff(q[top]) <= 1e-6)) == ordered, tie_break
    with pytest.raises(ConfigError, match="tie_break"):
        make_policy("labels", {"tie_break": "random"})


def test_straight_down_turns_only_near_vertical_approaches():
    """``straight_down``: approaches within the limit come out exactly along world -z, the grasp point and
    the others untouched, and every rotation stays a rotation."""
    from scipy.spatial.transform import Rotation

    from grasp_bench.grasp import GraspSet
    from grasp_bench.policies.straight_down import straight_down

    top_down = np.column_stack([[0, 0, -1.0], [0, 1.0, 0], [1.0, 0, 0]])  # approach -z, closing +y
    tilts = [Rotation.from_euler("y", d, degrees=True).as_matrix() @ top_down for d in (0.0, 4.5, 12.0)]
    g = GraspSet.from_components([0.9] * 3, [0.02] * 3, [0.01] * 3, np.stack(tilts), np.zeros((3, 3)) + 0.1)
    out = straight_down(g, 6.0)
    np.testing.assert_allclose(out.rotations[1][:, 0], [0, 0, -1], atol=1e-12)
    np.testing.assert_array_equal(out.rotations[0], g.rotations[0])
    np.testing.assert_array_equal(out.rotations[2], g.rotations[2])
    np.testing.assert_array_equal(out.translations, g.translations)
    for R in out.rotations:
        np.testing.assert_allclose(R.T @ R, np.eye(3), atol=1e-12)
        assert np.linalg.det(R) > 0


def test_a_grasp_moved_after_masking_is_kept_only_where_the_mask_passes_it(label_dir):
    """``_where_clear`` (behind ``centre_on_mesh`` and ``straight_down_deg``): a moved grasp that the scene
    mask rejects (here: pushed 3 cm into the table, past the executor's 2 cm shift) goes back to where it
    was; one the mask passes (lifted 0.2 mm back along its approach) stays moved."""
    from grasp_bench.grasp import GraspSet
    from grasp_bench.pointcloud import transform_points
    from grasp_bench.simgraspnet.scenes import ExecutionModel

    env = gym.make("ClutterClear-Pile-v0", pile_size=1, noise="ideal", privileged=True)
    try:
        obs, info = env.reset(seed=AA_BATTERY_SEED)
    finally:
        env.close()
    policy = make_policy("labels", {"label_dir": str(label_dir), "num_points": 48})
    grasps = policy.plan(Observation.from_gym(obs, info["privileged"]))
    world = grasps.transformed(np.asarray(obs["T_world_camera"]))[:10]
    poses, paths = policy._ground_truth(info["privileged"])
    scene_pts = np.concatenate([transform_points(poses[i], policy._surface_points(paths[i])) for i in sorted(poses)])
    moved = world.array.copy()
    moved[::2, 15] -= 0.03  # every other grasp's point 3 cm lower (TRANSLATION z)
    moved[1::2, 13:16] -= 0.0002 * world.rotations[1::2, :, 0]  # the rest 0.2 mm back along the approach
    out = policy._where_clear(world, GraspSet(moved), poses, paths, scene_pts, ExecutionModel())
    np.testing.assert_array_equal(out.array[::2], world.array[::2])  # sunk: reverted
    np.testing.assert_array_equal(out.array[1::2], moved[1::2])  # lifted: kept where it was moved
