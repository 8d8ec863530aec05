"""Analytic policies (antipodal, random, oracle), the policy registry and GraspNet interop.

Frames are rendered from simple meshes (a 2 cm box, a 1.5 cm x 8 cm cylinder lying on a table box) by
``grasp_bench.sensors.raycast.render`` when that module is there, otherwise by a small Open3D pinhole
ray caster below.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import trimesh

from grasp_bench.errors import ConfigError, PolicyError
from grasp_bench.grasp import GRASP_ARRAY_LEN, GraspSet, approach_to_rotation
from grasp_bench.observation import CameraIntrinsics, Observation
from grasp_bench.pointcloud import FRANKA_HAND
from grasp_bench.policies.antipodal import AntipodalConfig, AntipodalPolicy
from grasp_bench.policies.base import Policy
from grasp_bench.policies.oracle import OracleConfig, OraclePolicy
from grasp_bench.policies.random_policy import RandomConfig, RandomPolicy
from grasp_bench.policies.registry import available_policies, make_policy
from grasp_bench.workspace import Workspace
from helpers import write_plugin_distribution

# Half of GraspNet's RealSense 1280x720 colour intrinsics: same field of view, a quarter of the rays.
K = CameraIntrinsics(width=640, height=360, fx=463.6, fy=463.7, cx=325.7, cy=174.8)
BOX_SIDE = 0.02
CYL_RADIUS, CYL_LENGTH = 0.0075, 0.08
BUILTINS = ("antipodal", "oracle", "random")


# -- scene rendering ----------------------------------------------------------------------------------
def look_at(eye, target=(0.5, 0.0, 0.0)) -> np.ndarray:
    """OpenCV-convention T_world_camera (z forward, y down, world +z towards the image top)."""
    eye, target = np.asarray(eye, float), np.asarray(target, float)
    z = (target - eye) / np.linalg.norm(target - eye)
    x = np.cross(z, [0.0, 0.0, 1.0])
    x /= np.linalg.norm(x)
    T = np.eye(4)
    T[:3, 0], T[:3, 1], T[:3, 2], T[:3, 3] = x, np.cross(z, x), z, eye
    return T


# The benchmark's tripod: 0.5 m from the workspace centre, 60 degrees below horizontal.
T_TRIPOD = look_at((0.5 + 0.5 * np.cos(np.pi / 3), 0.0, 0.5 * np.sin(np.pi / 3)))


def pose(x, y, z, yaw=0.0, roll=0.0) -> np.ndarray:
    T = trimesh.transformations.euler_matrix(roll, 0.0, yaw, "sxyz")
    T[:3, 3] = (x, y, z)
    return T


def _render_depth(meshes, T_world_camera, intrinsics=K) -> np.ndarray:
    try:
        from grasp_bench.sensors.raycast import MeshInstance, render
    except ImportError:
        render = None
    if render is not None:
        inst = [MeshInstance(m.vertices, m.faces, T, i) for i, (m, T) in enumerate(meshes)]
        return render(inst, intrinsics, T_world_camera).depth
    import open3d as o3d  # fallback pinhole caster: rays in the camera frame with z = 1

    scene = o3d.t.geometry.RaycastingScene()
    T_cw = np.linalg.inv(T_world_camera)
    for m, T in meshes:
        v = trimesh.transform_points(m.vertices, T_cw @ T).astype(np.float32)
        scene.add_triangles(o3d.core.Tensor(v), o3d.core.Tensor(np.asarray(m.faces, np.uint32)))
    u, v = np.meshgrid(np.arange(intrinsics.width), np.arange(intrinsics.height))
    rays = np.zeros((intrinsics.height, intrinsics.width, 6), np.float32)
    rays[..., 3] = (u - intrinsics.cx) / intrinsics.fx
    rays[..., 4] = (v - intrinsics.cy) / intrinsics.fy
    rays[..., 5] = 1.0
    t = scene.cast_rays(o3d.core.Tensor(rays))["t_hit"].numpy()
    return np.where(np.isfinite(t), t, 0.0).astype(np.float32)


def box_mesh():
    return trimesh.creation.box((BOX_SIDE,) * 3)


def cylinder_mesh():
    return trimesh.creation.cylinder(radius=CYL_RADIUS, height=CYL_LENGTH, sections=32)


def make_observation(objects, T_world_camera=T_TRIPOD, privileged=None, noise_seed=None) -> Observation:
    table = trimesh.creation.box((1.0, 1.0, 0.05))
    depth = _render_depth([(table, pose(0.5, 0.0, -0.025))] + list(objects), T_world_camera)
    if noise_seed is not None:  # 1 mm-ish axial noise, as a D435 shows at 0.5 m
        rng = np.random.default_rng(noise_seed)
        depth = np.where(depth > 0, depth + rng.normal(0.0, 0.0007, depth.shape), 0.0).astype(np.float32)
    return Observation(
        depth=depth,
        rgb=np.zeros(depth.shape + (3,), np.uint8),
        intrinsics=K,
        T_world_camera=T_world_camera,
        privileged=privileged or {},
    )


T_BOX = pose(0.5, 0.0, BOX_SIDE / 2, yaw=0.3)
T_CYL_APART = pose(0.48, 0.08, CYL_RADIUS, yaw=0.2, roll=np.pi / 2)  # lying, axis in the table plane


@pytest.fixture(scope="module")
def two_objects() -> Observation:
    return make_observation([(box_mesh(), T_BOX), (cylinder_mesh(), T_CYL_APART)])


@pytest.fixture(scope="module")
def tight_pair(tmp_path_factory):
    """A box with a lying cylinder parallel to its +y face, 7.5 mm gap: thinner than a Franka finger."""
    d = tmp_path_factory.mktemp("meshes")
    box_mesh().export(d / "box.obj")
    cylinder_mesh().export(d / "cylinder.obj")
    T_box = pose(0.5, 0.0, BOX_SIDE / 2)
    T_cyl = pose(0.5, BOX_SIDE / 2 + 0.0075 + CYL_RADIUS, CYL_RADIUS, yaw=np.pi / 2, roll=np.pi / 2)
    privileged = {"object_poses": {3: T_box, 5: T_cyl}, "object_meshes": {3: str(d / "box.obj"), 5: d / "cylinder.obj"}}
    obs = make_observation([(box_mesh(), T_box), (cylinder_mesh(), T_cyl)], privileged=privileged)
    return obs, T_box, T_cyl


def in_box(p_world, T_box, grow=0.0):
    p = trimesh.transform_points(p_world.reshape(-1, 3), np.linalg.inv(T_box))
    return np.all(np.abs(p) <= BOX_SIDE / 2 + grow, axis=1).reshape(p_world.shape[:-1])


def in_cylinder(p_world, T_cyl, grow=0.0):
    p = trimesh.transform_points(p_world.reshape(-1, 3), np.linalg.inv(T_cyl))
    ok = (np.hypot(p[:, 0], p[:, 1]) <= CYL_RADIUS + grow) & (np.abs(p[:, 2]) <= CYL_LENGTH / 2 + grow)
    return ok.reshape(p_world.shape[:-1])


def world(grasps: GraspSet, obs: Observation) -> GraspSet:
    return grasps.transformed(obs.T_world_camera)


def fingertip_centres(g: GraspSet) -> np.ndarray:
    return g.translations + g.depths[:, None] * g.rotations[:, :, 0]


def gripper_volume_points(g: GraspSet, geometry=FRANKA_HAND) -> np.ndarray:
    """A grid of points inside each grasp's fingers and palm (M x P x 3, the grasps' frame)."""
    fw, L = geometry.finger_width_m, geometry.finger_length_m
    out = []
    for k in range(len(g)):
        d, w, h = g.depths[k], g.widths[k], g.heights[k]
        xs = np.linspace(d - L, d, 8)
        fy = np.concatenate([np.linspace(w / 2, w / 2 + fw, 4), -np.linspace(w / 2, w / 2 + fw, 4)])
        zs = np.linspace(-h / 2, h / 2, 4)
        fingers = np.stack(np.meshgrid(xs, fy, zs, indexing="ij"), -1).reshape(-1, 3)
        px = np.linspace(d - L - geometry.palm_depth_m, d - L, 6)
        py = np.linspace(-geometry.palm_half_width_m, geometry.palm_half_width_m, 21)
        pz = np.linspace(-geometry.palm_half_height_m, geometry.palm_half_height_m, 7)
        palm = np.stack(np.meshgrid(px, py, pz, indexing="ij"), -1).reshape(-1, 3)
        local = np.concatenate([fingers, palm])
        out.append(local @ g.rotations[k].T + g.translations[k])
    return np.stack(out)


# -- antipodal -----------------------------------------------------------------------------------------
def test_antipodal_grasps_are_valid_and_on_the_objects(two_objects):
    g = AntipodalPolicy(AntipodalConfig(seed=0)).plan(two_objects)
    assert 10 <= len(g) <= AntipodalConfig().top_k
    g.validate()
    assert np.all(g.widths <= 0.08 + 1e-12) and np.all(np.diff(g.scores) <= 0)
    w = world(g, two_objects)
    tips = fingertip_centres(w)
    near = in_box(tips, T_BOX, grow=0.01) | in_cylinder(tips, T_CYL_APART, grow=0.01)
    assert near.all(), f"{(~near).sum()} grasps end away from both objects"
    assert np.all(tips[:, 2] > 0.0)  # fingertip centres above the table
    assert (-w.rotations[:, 2, 0]).mean() > 0.7  # approaches mostly from above


def test_antipodal_closes_across_parallel_faces_of_the_box(two_objects):
    g = world(AntipodalPolicy(AntipodalConfig(seed=0)).plan(two_objects), two_objects)
    on_box = in_box(fingertip_centres(g), T_BOX, grow=0.01)
    assert on_box.sum() >= 3
    box = g[np.flatnonzero(on_box)]
    face_normals = T_BOX[:3, :2].T  # the box's x and y axes in the world
    closing = box.rotations[:, :, 1]
    alignment = np.abs(closing @ face_normals.T).max(axis=1)
    best = box[0]
    assert alignment[0] > np.cos(np.deg2rad(10)), "the best box grasp should squeeze two opposite faces"
    assert np.mean(alignment > np.cos(np.deg2rad(15))) > 0.8
    assert BOX_SIDE <= best.widths[0] <= BOX_SIDE + 0.016
    # The closing line passes through the box: the midpoint between the pads lies inside it.
    mid = fingertip_centres(best) - 0.5 * FRANKA_HAND.pad_length_m * best.rotations[:, :, 0]
    assert in_box(mid, T_BOX, grow=0.002).all()


def test_antipodal_grasps_the_lying_cylinder_across_its_axis(two_objects):
    g = world(AntipodalPolicy(AntipodalConfig(seed=0)).plan(two_objects), two_objects)
    on_cyl = in_cylinder(fingertip_centres(g), T_CYL_APART, grow=0.01)
    assert on_cyl.sum() >= 3
    axis = T_CYL_APART[:3, 2]
    closing = g.rotations[np.flatnonzero(on_cyl), :, 1]
    assert np.all(np.abs(closing @ axis) < np.sin(np.deg2rad(20)))
    assert np.all(g.widths[on_cyl] >= 2 * CYL_RADIUS)


def test_antipodal_is_deterministic_per_seed(two_objects):
    a = AntipodalPolicy(AntipodalConfig(seed=3, num_samples=150)).plan(two_objects)
    b = AntipodalPolicy(AntipodalConfig(seed=3, num_samples=150)).plan(two_objects)
    np.testing.assert_array_equal(a.array, b.array)
    p = AntipodalPolicy(AntipodalConfig(num_samples=150))
    p.reset(3)
    np.testing.assert_array_equal(p.plan(two_objects).array, a.array)
    p.reset(4)
    c = p.plan(two_objects)
    assert c.array.shape != a.array.shape or not np.array_equal(c.array, a.array)


def test_antipodal_copes_with_noisy_depth():
    obs = make_observation([(box_mesh(), T_BOX), (cylinder_mesh(), T_CYL_APART)], noise_seed=0)
    g = AntipodalPolicy(AntipodalConfig(seed=0)).plan(obs)
    assert len(g) >= 5
    g.validate()
    tips = fingertip_centres(world(g, obs))
    assert (in_box(tips, T_BOX, 0.012) | in_cylinder(tips, T_CYL_APART, 0.012)).all()


def test_empty_or_bare_frames_give_empty_grasp_sets():
    empty = Observation(np.zeros((K.height, K.width), np.float32), np.zeros((K.height, K.width, 3), np.uint8), K, T_TRIPOD)
    bare_table = make_observation([])
    for policy in (AntipodalPolicy(), RandomPolicy()):
        g = policy.plan(empty)
        assert isinstance(g, GraspSet) and len(g) == 0
    assert len(AntipodalPolicy().plan(bare_table)) == 0


@pytest.mark.parametrize("policy_class", [AntipodalPolicy, RandomPolicy])
def test_policies_crop_with_the_observations_workspace(two_objects, policy_class):
    elsewhere = dataclasses.replace(two_objects, workspace=Workspace(center_xy=(1.5, 1.5)))
    assert len(policy_class().plan(elsewhere)) == 0  # nothing of the frame lies in that workspace
    around_cylinder = Workspace(center_xy=T_CYL_APART[:2, 3], half_extent_m=0.03)
    g = policy_class().plan(dataclasses.replace(two_objects, workspace=around_cylinder))
    assert len(g) > 0
    xy = world(g, two_objects).translations[:, :2]
    assert np.all(np.abs(xy - T_CYL_APART[:2, 3]) < 0.03 + 0.02)  # on the cylinder, not the box


# -- random --------------------------------------------------------------------------------------------
def test_random_returns_the_requested_count_and_is_seeded(two_objects):
    p = RandomPolicy(RandomConfig(num_grasps=37, seed=1))
    g = p.plan(two_objects)
    assert len(g) == 37
    g.validate()
    w = world(g, two_objects)
    assert np.all(w.rotations[:, 2, 0] <= 0)  # approaching from above
    assert np.all(w.translations[:, 2] > 0.002)  # centres on the cloud above the table
    p.reset(1)
    np.testing.assert_array_equal(p.plan(two_objects).array, g.array)
    p.reset(2)
    assert not np.array_equal(p.plan(two_objects).array, g.array)


# -- oracle --------------------------------------------------------------------------------------------
@pytest.mark.parametrize("seed", range(6))
def test_oracle_grasps_are_collision_free_and_close_across_the_object(tight_pair, seed):
    obs, T_box, T_cyl = tight_pair
    g = OraclePolicy(OracleConfig(seed=seed)).plan(obs)
    assert len(g) >= 10
    g.validate()
    assert set(np.unique(g.object_ids)) <= {3.0, 5.0}
    w = world(g, obs)
    vol = gripper_volume_points(w)
    # No point of the fingers or palm inside either object (0.5 mm slack for the 2 mm surface samples).
    assert not in_box(vol, T_box, grow=-0.0005).any()
    assert not in_cylinder(vol, T_cyl, grow=-0.0005).any()
    assert vol[..., 2].min() >= -1e-9  # nothing below the table
    # The closing line crosses the object the grasp is labelled with.
    tips = fingertip_centres(w)
    along = np.linspace(0.0, FRANKA_HAND.pad_length_m, 6)
    pads = tips[:, None, :] - along[None, :, None] * w.rotations[:, None, :, 0]
    inside = np.where(w.object_ids[:, None] == 3, in_box(pads, T_box, 0.001), in_cylinder(pads, T_cyl, 0.001))
    assert inside.any(axis=1).all()
    # Box grasps cannot put a 15 mm finger into the 7.5 mm gap: they close along the box's x axis.
    box = w[np.flatnonzero(w.object_ids == 3)]
    assert len(box) > 0
    assert np.all(np.abs(box.rotations[:, :, 1] @ T_box[:3, 0]) > np.cos(np.deg2rad(25)))
    # Top-down is preferred: the best grasp approaches within 30 degrees of vertical.
    assert -w.rotations[0, 2, 0] > np.cos(np.deg2rad(30))


def test_oracle_needs_privileged_state(two_objects):
    with pytest.raises(PolicyError, match="object_poses"):
        OraclePolicy().plan(two_objects)
    obs = Observation(two_objects.depth, two_objects.rgb, K, T_TRIPOD, {"object_poses": {0: np.eye(4)}})
    with pytest.raises(PolicyError, match="object_meshes"):
        OraclePolicy().plan(obs)
    assert OraclePolicy.requires_privileged and not AntipodalPolicy.requires_privileged


def test_oracle_is_deterministic_per_seed(tight_pair):
    obs = tight_pair[0]
    p = OraclePolicy()
    p.reset(5)
    first = p.plan(obs)
    p.reset(5)
    np.testing.assert_array_equal(p.plan(obs).array, first.array)
    p.reset(6)
    assert not np.array_equal(p.plan(obs).array, first.array)


# -- registry ------------------------------------------------------------------------------------------
def test_available_policies_lists_the_builtins():
    found = available_policies()
    for name in BUILTINS:
        assert name in found and ":" in found[name]


@pytest.mark.parametrize("name", BUILTINS)
def test_every_builtin_satisfies_the_protocol(name, tight_pair):
    policy = make_policy(name)
    assert isinstance(policy, Policy) and policy.name == name
    policy.reset(0)
    g = policy.plan(tight_pair[0])
    assert isinstance(g, GraspSet) and len(g) > 0
    g.validate()


def test_make_policy_converts_and_checks_options():
    p = make_policy("antipodal", {"num_samples": "123", "friction_coef": "0.3", "seed": "none", "max-tilt-deg": "10"})
    assert p.config.num_samples == 123 and p.config.friction_coef == 0.3 and p.config.seed is None
    assert p.config.max_tilt_deg == 10.0
    assert make_policy("random", {"seed": "7", "num_grasps": 5}).config.seed == 7
    with pytest.raises(ConfigError, match="valid options: .*num_samples"):
        make_policy("antipodal", {"num_sample": "10"})
    with pytest.raises(ConfigError, match="num_samples.*an int"):
        make_policy("antipodal", {"num_samples": "many"})
    with pytest.raises(ConfigError, match="max_width"):
        make_policy("antipodal", {"max_width": "0.5"})
    with pytest.raises(ConfigError, match="checkpoint"):
        make_policy("oracle", checkpoint="weights.pt")


def test_unknown_policy_names_the_available_ones():
    with pytest.raises(PolicyError, match="available: .*antipodal.*entry point"):
        make_policy("no-such-policy")


def test_plugin_from_an_installed_distribution(tmp_path, monkeypatch):
    write_plugin_distribution(tmp_path, "gb_demo_plugin", "demo", "DemoPolicy", """
        from pathlib import Path
        from grasp_bench.grasp import GraspSet

        class DemoPolicy:
            name = "demo"
            requires_privileged = False

            def __init__(self, num_grasps: int = 1, gain: float = 1.0, checkpoint: Path | None = None):
                self.num_grasps, self.gain, self.checkpoint = num_grasps, gain, checkpoint

            def reset(self, seed):
                pass

            def plan(self, observation):
                return GraspSet.empty()
    """)
    assert "demo" not in available_policies()
    monkeypatch.syspath_prepend(str(tmp_path))
    assert available_policies()["demo"] == "gb_demo_plugin:DemoPolicy"
    p = make_policy("demo", {"num_grasps": "4", "gain": "2.5"}, checkpoint=tmp_path / "w.safetensors")
    assert (p.num_grasps, p.gain, p.checkpoint) == (4, 2.5, tmp_path / "w.safetensors")
    with pytest.raises(ConfigError, match="valid options: gain, num_grasps"):
        make_policy("demo", {"speed": "1"})


# -- graspnetAPI interop ----------------------------------------------------------------------------------
def _graspnet_fields(arr: np.ndarray) -> dict:
    """GraspGroup's accessors as graspnetAPI's grasp.py defines them on grasp_group_array (N x 17)."""
    return {
        "scores": arr[:, 0], "widths": arr[:, 1], "heights": arr[:, 2], "depths": arr[:, 3],
        "rotation_matrices": arr[:, 4:13].reshape((-1, 3, 3)), "translations": arr[:, 13:16],
        "object_ids": arr[:, 16].astype(np.int32),
    }


def _graspnet_sort_by_score(arr: np.ndarray) -> np.ndarray:
    """GraspGroup.sort_by_score(reverse=False): argsort of the scores, reversed (highest first)."""
    return arr[np.argsort(arr[:, 0])[::-1]]


def test_graspset_round_trips_through_the_graspnet_array(two_objects):
    g = AntipodalPolicy(AntipodalConfig(seed=0, top_k=20)).plan(two_objects)
    rng = np.random.default_rng(0)
    g = GraspSet(np.column_stack([rng.permutation(len(g)) + rng.random(len(g)) * 0.5, g.array[:, 1:]]))
    arr = g.to_graspnet_array()
    assert arr.shape == (len(g), GRASP_ARRAY_LEN) and arr.dtype == np.float64
    f = _graspnet_fields(arr)
    np.testing.assert_array_equal(f["rotation_matrices"], g.rotations)
    np.testing.assert_array_equal(f["translations"], g.translations)
    np.testing.assert_array_equal(f["widths"], g.widths)
    np.testing.assert_array_equal(f["depths"], g.depths)
    np.testing.assert_array_equal(f["object_ids"], g.object_ids.astype(np.int32))
    # Row-major: element (i, j) of R is column 4 + 3 i + j.
    assert arr[0, 4 + 3 * 1 + 2] == g.rotations[0, 1, 2]
    np.testing.assert_array_equal(_graspnet_sort_by_score(arr), g.sorted().to_graspnet_array())
    back = GraspSet.from_graspnet_array(arr)
    np.testing.assert_array_equal(back.array, g.array)
    back.validate()


def test_graspnet_rows_build_the_documented_gripper_frame():
    # A row written as graspnet-baseline decodes it: R = batch_viewpoint_params_to_matrix(approach, angle).
    approach = np.array([[0.0, 0.0, 1.0], [1.0, 1.0, 1.0]])
    R = approach_to_rotation(approach, np.array([0.0, np.pi / 6]))
    arr = np.zeros((2, GRASP_ARRAY_LEN))
    arr[:, 0], arr[:, 1], arr[:, 2], arr[:, 3] = [0.9, 0.8], 0.05, 0.02, 0.02
    arr[:, 4:13] = R.reshape(2, 9)
    arr[:, 13:16] = [[0.0, 0.0, 0.5], [0.1, 0.0, 0.4]]
    arr[:, 16] = -1
    g = GraspSet.from_graspnet_array(arr)
    g.validate()
    np.testing.assert_allclose(g.rotations[:, :, 0], approach / np.linalg.norm(approach, axis=1, keepdims=True))
    np.testing.assert_allclose(np.cross(g.rotations[:, :, 0], g.rotations[:, :, 1]), g.rotations[:, :, 2], atol=1e-12)


def test_graspset_nms_keeps_the_best_of_each_spot_and_orientation():
    """GraspNet's NMS (3 cm, 30 deg): a worse grasp near a kept one in both place and orientation goes;
    one far enough in either survives; the result is ranked and frame-invariant."""
    from scipy.spatial.transform import Rotation

    from grasp_bench.grasp import approach_to_rotation

    R0 = approach_to_rotation(np.array([[0.0, 0.0, 1.0]]))[0]
    turn = lambda deg: Rotation.from_euler("x", deg, degrees=True).as_matrix() @ R0  # noqa: E731
    rotations = np.stack([R0, turn(10), turn(45), R0, R0])
    translations = np.array([[0, 0, 0.5], [0.01, 0, 0.5], [0, 0.01, 0.5], [0.06, 0, 0.5], [0.02, 0, 0.5]])
    g = GraspSet.from_components(scores=np.array([0.9, 0.8, 0.7, 0.6, 0.95]), widths=np.full(5, 0.04),
                                 depths=np.full(5, 0.02), rotations=rotations, translations=translations,
                                 object_ids=np.arange(5))
    kept = g.nms()
    # 4 (best) suppresses 0 (2 cm, same R) and 1 (1 cm from 0 but 2.2 cm from 4, 10 deg); 2 is 45 deg off;
    # 3 is 4 cm from 4.
    assert kept.object_ids.tolist() == [4, 2, 3]
    T = np.eye(4)
    T[:3, :3] = Rotation.from_euler("zyx", [30, -20, 10], degrees=True).as_matrix()
    T[:3, 3] = [0.1, -0.2, 0.3]
    assert g.transformed(T).nms().object_ids.tolist() == [4, 2, 3]
    assert len(GraspSet.empty().nms()) == 0
