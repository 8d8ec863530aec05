"""SimGraspNet: force-closure labels, graspness normalisation, scene data and training."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
import torch
import trimesh

from grasp_bench.errors import ConfigError
from grasp_bench.simgraspnet.labels import (
    LabelConfig, compute_object_labels, evaluate_grasps, gripper_collision, load_or_compute_labels,
)
from grasp_bench.simgraspnet.scenes import SceneDataConfig, make_dataset, normalize_instance, normalize_scene

BOX = trimesh.creation.box(extents=(0.03, 0.05, 0.05))


def test_box_across_parallel_faces_closes_at_lowest_friction():
    # Centre on the +x face, closing along the face normal: antipodal contacts on the two x faces.
    score, width = evaluate_grasps(BOX, np.array([[0.015, 0.0, 0.0]]), np.array([[1.0, 0.0, 0.0]]))
    assert score[0] == pytest.approx(0.2)
    assert width[0] == pytest.approx(0.06, abs=1e-6)  # symmetric opening about the surface point


def test_box_closing_at_30_degrees_needs_tan_30():
    c = np.array([[0.0, 0.0, 0.0]])
    score, _ = evaluate_grasps(BOX, c, np.array([[math.cos(math.pi / 6), math.sin(math.pi / 6), 0.0]]))
    assert score[0] == pytest.approx(0.6)  # tan 30 deg = 0.577 -> the next listed coefficient


@pytest.mark.parametrize("polar_deg, expected", [(80.0, 0.2), (50.0, 1.0), (30.0, -1.0)])
def test_sphere_chord_needs_friction_of_its_contact_angle(polar_deg, expected):
    # A chord parallel to x at height r cos(a): both normals are 90 - a off the chord, so mu >= tan(90 - a).
    # Near the pole (a = 30 deg) the contacts are far from antipodal: not force-closure even at mu 1.2.
    sphere = trimesh.creation.icosphere(subdivisions=5, radius=0.02)
    a = math.radians(polar_deg)
    score, _ = evaluate_grasps(sphere, np.array([[0.02 * math.sin(a), 0.0, 0.02 * math.cos(a)]]),
                               np.array([[1.0, 0.0, 0.0]]))
    assert score[0] == pytest.approx(expected)


def test_object_wider_than_the_gripper_is_not_a_grasp():
    big = trimesh.creation.box(extents=(0.2, 0.05, 0.05))
    score, width = evaluate_grasps(big, np.array([[0.1, 0.0, 0.0]]), np.array([[1.0, 0.0, 0.0]]))
    assert score[0] == 0 and width[0] == 0


def test_gripper_collision_regions():
    R = torch.eye(3, dtype=torch.float64)[None]  # approach +x, closing +y
    c = torch.zeros(1, 3, dtype=torch.float64)
    w = torch.tensor([0.04], dtype=torch.float64)
    between = torch.tensor([[0.005, 0.0, 0.0]], dtype=torch.float64)  # between the fingers
    finger = torch.tensor([[0.005, 0.025, 0.0]], dtype=torch.float64)  # inside the +y finger
    # 10 cm behind the centre: inside the plate + approach box (x in (d - 0.12, d - 0.06]) at depth 1 cm,
    # beyond it at depth 4 cm.
    palm = torch.tensor([[-0.10, 0.0, 0.0]], dtype=torch.float64)
    assert not gripper_collision(between, c, R, w).any()
    assert gripper_collision(finger, c, R, w).all()
    hit = gripper_collision(palm, c, R, w)[0]
    assert hit[0] and not hit[3]


def test_labels_are_reproducible_and_cached(tmp_path):
    cfg = LabelConfig(num_points=4)
    a = compute_object_labels(BOX, cfg)
    b = compute_object_labels(BOX, cfg)
    assert a.scores.shape == (4, 300, 12, 4)
    np.testing.assert_array_equal(a.points, b.points)
    np.testing.assert_array_equal(a.scores, b.scores)
    np.testing.assert_array_equal(a.widths, b.widths)
    assert (a.scores > 0).any()
    mesh_path = tmp_path / "box.obj"
    BOX.export(mesh_path)
    first, path = load_or_compute_labels(mesh_path, tmp_path / "cache", cfg)
    again, path2 = load_or_compute_labels(mesh_path, tmp_path / "cache", cfg)
    assert path == path2 and path.exists()
    np.testing.assert_array_equal(first.scores, again.scores)
    _, other = load_or_compute_labels(mesh_path, tmp_path / "cache", LabelConfig(num_points=5))
    assert other != path  # the parameters are part of the key


def test_instance_normalisation_lifts_small_objects_to_one():
    rng = np.random.default_rng(0)
    seg = np.repeat([0, 1, 2], [100, 400, 50])
    raw = np.concatenate([rng.uniform(0, 0.02, 100), rng.uniform(0.0, 0.5, 400), rng.uniform(0.0, 0.04, 50)])
    scene, inst = normalize_scene(raw), normalize_instance(raw, seg)
    assert inst[seg == 1].max() == pytest.approx(1.0) and inst[seg == 2].max() == pytest.approx(1.0)
    assert scene[seg == 2].max() < 0.1  # the small object falls under GSNet's 0.1 threshold
    assert scene.max() == pytest.approx(1.0)
    no_grasp = np.where(seg == 2, 0.0, raw)
    assert normalize_instance(no_grasp, seg)[seg == 2].max() == 0.0


@pytest.fixture(scope="module")
def tiny_dataset(tmp_path_factory):
    root = tmp_path_factory.mktemp("simgraspnet")
    cfg = SceneDataConfig(num_scenes=1, num_views=1, objects_per_scene=2, labels=LabelConfig(num_points=48))
    make_dataset(root, cfg)
    return root


def test_training_keeps_collision_masks_packed_and_reads_them_exactly(tiny_dataset):
    """The training set holds each object's collision mask packed (an eighth of the bools) and a seed's
    look-up unpacks exactly the cells of the mask the dataset wrote."""
    from grasp_bench.simgraspnet.train import SimGraspNetDataset, _cell_mask

    ds = SimGraspNetDataset(tiny_dataset)
    name = ds.meta["scenes"][0]
    scene = ds.scene(name)
    data = np.load(tiny_dataset / "scenes" / name / "scene.npz")
    for i, obj in enumerate(scene.objects):
        shape = obj["labels"].scores.shape
        full = np.unpackbits(data[f"collision_{i}"])[: int(np.prod(shape))].reshape(shape).astype(bool)
        p, v = np.meshgrid(np.arange(shape[0]), np.arange(shape[1]), indexing="ij")
        assert np.array_equal(_cell_mask(obj["collision_bits"], p.ravel(), v.ravel()), full.reshape(-1, *shape[2:]))
        assert obj["collision_bits"].nbytes * 8 == full.size and full.any()


def test_dataset_scenes_come_from_the_settled_scene_cache(tiny_dataset, tmp_path, monkeypatch):
    """A second make of the same scene reads its settled pile from the cache the first one wrote
    (conftest's GRASP_BENCH_CACHE) and writes identical arrays."""
    from grasp_bench.scene.cache import SceneCache

    assert any(SceneCache.from_environment().root.glob("*.npz"))  # the fixture's settle was stored

    def no_settling(*args, **kwargs):
        raise AssertionError("the pile was settled again instead of read from the cache")

    monkeypatch.setattr("grasp_bench.scene.cache.settle_scene", no_settling)
    again = tmp_path / "again"
    make_dataset(again, SceneDataConfig(num_scenes=1, num_views=1, objects_per_scene=2, labels=LabelConfig(num_points=48)))
    for rel in ("scenes/scene_0000/scene.npz", "scenes/scene_0000/views/0000.npz"):
        a, b = np.load(tiny_dataset / rel), np.load(again / rel)
        assert sorted(a.files) == sorted(b.files)
        for k in a.files:
            np.testing.assert_array_equal(a[k], b[k], err_msg=f"{rel}:{k}")


def test_scene_view_files(tiny_dataset):
    view = np.load(tiny_dataset / "scenes" / "scene_0000" / "views" / "0000.npz")
    seg, gi, gs = view["segmentation"], view["graspness_instance"], view["graspness_scene"]
    assert view["points"].shape == (len(seg), 3) and len(gi) == len(gs) == len(seg)
    scene = np.load(tiny_dataset / "scenes" / "scene_0000" / "scene.npz")
    assert scene["view_graspness_0"].shape == (48, 300) and scene["eco_angle_0"].max() <= 12
    for obj in np.unique(seg[seg > 0]):
        if gs[seg == obj].max() > 0:
            assert gi[seg == obj].max() == pytest.approx(1.0)


def test_resume_after_a_kill_drops_the_log_rows_its_state_never_reached(tiny_dataset, tmp_path):
    """A run killed mid-epoch logged steps past its last saved state; resuming trains them again, so their
    old rows go and every step appears once."""
    from grasp_bench.simgraspnet.train import TrainConfig, log_path, train

    ckpt = tmp_path / "gsnet.tar"
    cfg = TrainConfig(model="gsnet", steps=3, batch_size=1, num_points=1500, num_seeds=32, lr=1e-3)
    train(tiny_dataset, ckpt, cfg, max_steps=2)  # a one-view set: every step ends an epoch and saves
    with log_path(ckpt).open("a") as fh:  # what a kill during step 3 and 4 of a longer run leaves behind
        fh.write(json.dumps({"epoch": 2, "step": 3, "loss": 9.9}) + "\n" + json.dumps({"epoch": 3, "step": 4}) + "\n")
    train(tiny_dataset, ckpt, cfg, resume=True)
    rows = [json.loads(line) for line in log_path(ckpt).read_text().splitlines()]
    assert [r["step"] for r in rows] == [1, 2, 3] and rows[-1]["loss"] != 9.9


@pytest.fixture(scope="module")
def three_view_dataset(tmp_path_factory):
    """One scene seen from three cameras: with batch size 1 an epoch takes three steps, so a run can stop
    inside one."""
    root = tmp_path_factory.mktemp("simgraspnet3")
    make_dataset(root, SceneDataConfig(num_scenes=1, num_views=3, objects_per_scene=2,
                                       labels=LabelConfig(num_points=48)))
    return root


def _loss_rows(ckpt) -> list[dict]:
    from grasp_bench.simgraspnet.train import log_path

    rows = [json.loads(line) for line in log_path(ckpt).read_text().splitlines()]
    return [{k: v for k, v in r.items() if k != "wall_s"} for r in rows]


def test_a_run_stopped_inside_epochs_and_resumed_equals_one_that_never_stopped(three_view_dataset, tmp_path):
    """Stopped after step 2 (inside epoch 1) and after step 4 (inside epoch 2), then resumed to the end:
    the same loss rows and the same weights, bit for bit, as the uninterrupted run (the state keeps the
    epoch's view order and position, not only the step), the first time from the state file alone."""
    from grasp_bench.simgraspnet.train import TrainConfig, train

    cfg = TrainConfig(model="gsnet", steps=7, batch_size=1, num_points=1500, num_seeds=32, lr=1e-3)
    whole = tmp_path / "whole" / "gsnet.safetensors"
    train(three_view_dataset, whole, cfg)
    pieces = tmp_path / "pieces" / "gsnet.safetensors"
    first = train(three_view_dataset, pieces, cfg, max_steps=2)
    assert first["stopped_early"] and first["total_steps"] == 2
    pieces.unlink()  # the state alone resumes (it holds the weights): what a fresh machine gets from git
    train(three_view_dataset, pieces, cfg, resume=True, max_steps=2)
    train(three_view_dataset, pieces, cfg, resume=True)
    assert len(_loss_rows(whole)) == 7 and _loss_rows(pieces) == _loss_rows(whole)
    assert pieces.read_bytes() == whole.read_bytes()


def test_save_every_lets_a_crashed_run_resume_from_its_last_save(three_view_dataset, tmp_path, monkeypatch):
    """With ``save_every=2`` a run killed in step 5 (inside epoch 2) resumes from the state saved after
    step 4, inside that epoch, trains steps 5-6 and ends equal to the uninterrupted run; no partial file is
    left behind."""
    import grasp_bench.simgraspnet.train as train_module
    from grasp_bench.simgraspnet.train import TrainConfig, train

    cfg = TrainConfig(model="gsnet", steps=6, batch_size=1, num_points=1500, num_seeds=32, lr=1e-3)
    whole = tmp_path / "whole" / "gsnet.safetensors"
    train(three_view_dataset, whole, cfg)

    real, calls = train_module._batch_gradients, []

    def crash_in_step_5(*args, **kwargs):
        calls.append(1)
        if len(calls) == 5:
            raise KeyboardInterrupt("simulated kill")
        return real(*args, **kwargs)

    crashed = tmp_path / "crashed" / "gsnet.safetensors"
    monkeypatch.setattr(train_module, "_batch_gradients", crash_in_step_5)
    with pytest.raises(KeyboardInterrupt):
        train(three_view_dataset, crashed, cfg, save_every=2)
    monkeypatch.setattr(train_module, "_batch_gradients", real)
    state = torch.load(train_module._state_path(crashed), weights_only=True)
    assert state["step"] == 4 and state["epoch"] == 1 and state["batch"] == 1  # saved inside epoch 2
    train(three_view_dataset, crashed, cfg, resume=True)
    assert _loss_rows(crashed) == _loss_rows(whole)
    assert crashed.read_bytes() == whole.read_bytes()
    assert not list(crashed.parent.glob("*.partial*"))


def test_two_process_run_stopped_inside_an_epoch_resumes_to_the_uninterrupted_run(three_view_dataset, tmp_path):
    """The same exactness over 2 gloo processes (each process's own point-sampling generator is gathered into
    the state): stopped after step 1 of a 2-step epoch, resumed, equal to the run that never stopped."""
    from grasp_bench.simgraspnet.train import TrainConfig, train

    cfg = TrainConfig(model="gsnet", steps=3, batch_size=2, num_points=1500, num_seeds=32, lr=1e-3)
    whole = tmp_path / "whole" / "gsnet.safetensors"
    train(three_view_dataset, whole, cfg, processes=2)
    pieces = tmp_path / "pieces" / "gsnet.safetensors"
    train(three_view_dataset, pieces, cfg, max_steps=1, processes=2, save_every=1)
    train(three_view_dataset, pieces, cfg, resume=True, processes=2, save_every=1)
    assert len(_loss_rows(whole)) == 3 and _loss_rows(pieces) == _loss_rows(whole)
    assert pieces.read_bytes() == whole.read_bytes()


@pytest.mark.parametrize("processes", [1, 2])
def test_a_finegrasp_run_resumed_draws_the_dropout_masks_of_the_uninterrupted_run(processes, three_view_dataset,
                                                                                 tmp_path):
    """FineGrasp's attention modules use dropout, drawn from torch's global generator: the state keeps that
    generator of every process, so a FineGrasp run stopped after step 1 and resumed ends equal, bit for bit,
    to the run that never stopped (without it, steps 2-3 draw other masks and their losses differ)."""
    from grasp_bench.simgraspnet.train import TrainConfig, train

    cfg = TrainConfig(model="finegrasp", steps=3, batch_size=processes, num_points=1500, num_seeds=32, lr=1e-3,
                      graspness="instance")
    whole = tmp_path / "whole" / "finegrasp.safetensors"
    train(three_view_dataset, whole, cfg, processes=processes)
    pieces = tmp_path / "pieces" / "finegrasp.safetensors"
    train(three_view_dataset, pieces, cfg, max_steps=1, processes=processes)
    train(three_view_dataset, pieces, cfg, resume=True, processes=processes)
    assert len(_loss_rows(whole)) == 3 and _loss_rows(pieces) == _loss_rows(whole)
    assert pieces.read_bytes() == whole.read_bytes()


def test_a_state_without_the_dropout_generator_resumes_with_a_warning(three_view_dataset, tmp_path, caplog):
    """A state saved before the global generator was kept still resumes, and says that dropout masks will
    differ from an uninterrupted run's."""
    import grasp_bench.simgraspnet.train as train_module
    from grasp_bench.simgraspnet.train import TrainConfig, train

    cfg = TrainConfig(model="gsnet", steps=2, batch_size=1, num_points=1500, num_seeds=32, lr=1e-3)
    ckpt = tmp_path / "gsnet.safetensors"
    train(three_view_dataset, ckpt, cfg, max_steps=1)
    state_file = train_module._state_path(ckpt)
    state = torch.load(state_file, weights_only=True)
    del state["global_torch_rng"]
    torch.save(state, state_file)
    with caplog.at_level("WARNING", logger=train_module.__name__):
        summary = train(three_view_dataset, ckpt, cfg, resume=True)
    assert summary["total_steps"] == 2
    assert "predates the saved dropout generator" in caplog.text


def test_save_every_must_be_a_positive_step_count(tiny_dataset, tmp_path):
    from grasp_bench.simgraspnet.train import TrainConfig, train

    with pytest.raises(ConfigError, match="save_every"):
        train(tiny_dataset, tmp_path / "g.tar", TrainConfig(model="gsnet", steps=1), save_every=0)


def test_training_reduces_loss_resumes_and_reloads(tiny_dataset, tmp_path):
    from grasp_bench.policies.neural.backbone import voxelize
    from grasp_bench.policies.neural.checkpoint import load_model, save_checkpoint
    from grasp_bench.simgraspnet.train import TrainConfig, log_path, train

    ckpt = tmp_path / "gsnet.tar"
    cfg = TrainConfig(model="gsnet", epochs=10, batch_size=1, num_points=1500, num_seeds=32, lr=1e-3)
    train(tiny_dataset, ckpt, cfg, max_steps=4)
    train(tiny_dataset, ckpt, cfg, resume=True)
    rows = [json.loads(line) for line in log_path(ckpt).read_text().splitlines()]
    assert [r["step"] for r in rows] == list(range(1, 11))  # resumed where it stopped
    losses = [r["loss"] for r in rows]
    assert np.mean(losses[-3:]) < np.mean(losses[:3])

    model = load_model(ckpt, family="gsnet")
    save_checkpoint(model, tmp_path / "again.tar")
    again = load_model(tmp_path / "again.tar")
    pts = np.random.default_rng(0).uniform(-0.05, 0.05, (800, 3)).astype(np.float32) + np.float32([0, 0, 0.5])
    vox = voxelize(pts)
    with torch.inference_mode():
        fa = model.backbone(torch.ones(len(vox.indices), 3), vox)
        fb = again.backbone(torch.ones(len(vox.indices), 3), vox)
        ga, gb = model.graspable(fa.T[None]), again.graspable(fb.T[None])
    torch.testing.assert_close(ga, gb, rtol=0, atol=0)


@pytest.mark.parametrize("graspnet", [True, False])
def test_table_shortcut_leaves_scene_collision_unchanged(graspnet):
    """scene_collision skips the point test for grasps that hit the table at every depth; the masks must
    equal the full test (table or points) on a box resting on the table beside a second box, for
    GraspNet's masks and for the executor's hand and table model."""
    from grasp_bench.pointcloud import FRANKA_HAND, GRASPNET_GRIPPER
    from grasp_bench.simgraspnet import scenes
    from grasp_bench.simgraspnet.labels import collision_points

    labels = compute_object_labels(BOX, LabelConfig(num_points=6))
    T = np.eye(4)
    T[:3, 3] = (0.5, 0.0, 0.025)  # resting on z = 0
    T_other = np.eye(4)
    T_other[:3, 3] = (0.5, 0.06, 0.025)
    scene_pts = np.concatenate([collision_points(BOX, 0.004) + T[:3, 3], collision_points(BOX, 0.004) + T_other[:3, 3]])
    model = None if graspnet else scenes.ExecutionModel()
    fast = scenes.scene_collision(labels, T, scene_pts, model=model)

    # Reference: every positive grasp through the point test, OR the table test.
    n, v, a, d = labels.scores.shape
    R = scenes.grasp_rotations().reshape(-1, 3, 3)
    pos = labels.scores.reshape(n, v * a, d) > 0
    p, va = np.nonzero(pos.any(axis=2))
    c = labels.points[p].astype(np.float64) + T[:3, 3]
    w = labels.widths.reshape(n, v * a, d)[p, va].max(axis=1)
    if graspnet:
        opening, geometry, approach, palm = w + 2 * LabelConfig().clearance_m, GRASPNET_GRIPPER, 0.05, None
    else:
        opening, geometry, approach, palm = w + model.open_margin_m, model.fingers, model.approach_dist_m, FRANKA_HAND
    ref = scenes._table_collision(c, R[va], opening, approach, geometry, model) | gripper_collision(
        torch.from_numpy(scene_pts), torch.from_numpy(c), torch.from_numpy(R[va]), torch.from_numpy(opening),
        approach_dist_m=approach, geometry=geometry, palm=palm).numpy()
    if not graspnet:
        ref |= (np.abs(R[va][:, 2, 1]) > model.max_closing_slope)[:, None]
    expected = np.zeros((n, v * a, d), dtype=bool)
    expected[p, va] = ref
    assert 0 < expected.sum() < expected.size
    np.testing.assert_array_equal(fast, expected.reshape(labels.scores.shape))


def test_execution_model_masks_tilted_closing_lines_and_grasps_far_from_the_centre_of_mass():
    from grasp_bench.simgraspnet import scenes

    def frame(approach, closing):
        x, y = np.asarray(approach, float), np.asarray(closing, float)
        return np.stack([x, y, np.cross(x, y)], axis=1)

    level = frame([0.0, 0.0, -1.0], [0.0, 1.0, 0.0])
    tilted = frame([0.0, -0.3122, -0.95], [0.0, 0.95, -0.3122])  # closing line 18 deg off the table
    R = np.stack([level, tilted, level, level])
    centres = np.array([[0.5, 0.0, 0.03], [0.5, 0.0, 0.03], [0.52, 0.0, 0.03], [0.5, 0.01, 0.03]])
    far = np.array([[0.0, 0.0, -1.0]])  # no scene points near the grasps
    strict = scenes.ExecutionModel(max_com_distance_m=0.015, max_closing_slope=0.1)
    com = np.array([0.5, 0.0, 0.03])
    coll = scenes.grasp_collision(centres, R, np.full(4, 0.02), far, strict, com_world=com)
    # level and through the centre of mass / tilted 18 deg / 20 mm from it along x / 10 mm along the line
    assert coll.any(axis=1).tolist() == [False, True, True, False]
    # Both limits are off by default (they cost the label-replay ceiling more than they saved); at 1 cm
    # depth nothing else masks these grasps (at 4 cm the tilted one reaches the table).
    assert not scenes.grasp_collision(centres, R, np.full(4, 0.02), far, com_world=com)[:, 0].any()


def test_grasped_object_finds_the_thin_plates_of_the_delicate_set():
    """Of the delicate objects only the 2 mm key is a thin plate; its normal is its mesh's thin z axis,
    rotated into the world; the half-length is the farthest surface point from the centre of mass."""
    import trimesh

    from grasp_bench.scene.object_set import load_object_set
    from grasp_bench.simgraspnet import scenes

    objects = load_object_set("delicate")
    plates = []
    for name in objects.names():
        mesh = trimesh.load(str(objects.get(name).visual_mesh), force="mesh", process=False)
        if scenes.grasped_object(mesh, np.eye(4)).plate_normal_world is not None:
            plates.append(name)
    assert plates == ["key"]
    key = trimesh.load(str(objects.get("key").visual_mesh), force="mesh", process=False)
    T = np.eye(4)
    T[:3, :3] = [[1, 0, 0], [0, 0, -1], [0, 1, 0]]  # object z -> world y
    T[:3, 3] = [0.5, 0.0, 0.1]
    obj = scenes.grasped_object(key, T)
    assert abs(abs(obj.plate_normal_world[1]) - 1.0) < 1e-6
    assert 0.03 < obj.half_length_m < 0.04  # 56 mm long, its centre of mass off the middle
    np.testing.assert_allclose(obj.com_world, T[:3, :3] @ key.center_mass + T[:3, 3])


def test_execution_model_holds_thin_plates_only_along_their_normal_and_long_objects_near_the_middle():
    from grasp_bench.simgraspnet import scenes

    def frame(approach, closing):
        x, y = np.asarray(approach, float), np.asarray(closing, float)
        return np.stack([x, y, np.cross(x, y)], axis=1)

    def tilted(deg):  # the approach tilted about the closing axis (world y): the pads' lower edges tilt
        a = np.radians(deg)
        return frame([np.sin(a), 0.0, -np.cos(a)], [0.0, 1.0, 0.0])

    far = np.array([[0.0, 0.0, -1.0]])
    centres = np.tile([0.5, 0.0, 0.03], (3, 1))
    R = np.stack([tilted(0), tilted(5), tilted(8)])
    plate = scenes.GraspedObject(com_world=np.array([0.5, 0.0, 0.03]), half_length_m=0.03,
                                 plate_normal_world=np.array([0.0, 0.0, 1.0]))
    coll = scenes.grasp_collision(centres, R, np.full(3, 0.02), far, obj=plate)[:, 0]
    assert coll.tolist() == [False, False, True]  # within / beyond the default 6 degrees of straight down
    # A key resting 17 deg tilted on a neighbour is still held from straight down, not along its normal.
    a = np.radians(17.0)
    resting = scenes.GraspedObject(plate.com_world, 0.03, np.array([np.sin(a), 0.0, np.cos(a)]))
    coll = scenes.grasp_collision(centres[:2], np.stack([tilted(0), tilted(17)]), np.full(2, 0.02), far, obj=resting)
    assert coll[:, 0].tolist() == [False, True]
    assert not scenes.grasp_collision(centres, R, np.full(3, 0.02), far,
                                      obj=scenes.GraspedObject(plate.com_world, 0.03))[:, 0].any()
    # A pen-like object (half-length 80 mm): closing lines 40 mm from its centre of mass hold, 55 mm do not
    # (the default limit is 0.6 x 80 = 48 mm).
    pen = scenes.GraspedObject(com_world=np.array([0.5, 0.0, 0.03]), half_length_m=0.08)
    at = np.array([[0.54, 0.0, 0.03], [0.555, 0.0, 0.03]])
    level = np.stack([tilted(0)] * 2)
    assert scenes.grasp_collision(at, level, np.full(2, 0.02), far, obj=pen)[:, 0].tolist() == [False, True]
    off = scenes.ExecutionModel(max_lever_fraction=math.inf)
    assert not scenes.grasp_collision(at, level, np.full(2, 0.02), far, off, obj=pen)[:, 0].any()


def test_execution_model_keeps_grasps_the_executor_lifts_clear_of_the_table():
    """A top-down grasp closing across a lying 14 mm cylinder at its equator (7 mm up): 1 cm deep
    fingertips end 3 mm below the table. GraspNet's rule masks every depth; the executor shifts the hand
    up (4 mm at 1 cm, 14 mm at 2 cm), so the execution model keeps 1-2 cm and masks 3-4 cm (a shift
    beyond its 2 cm limit)."""
    from grasp_bench.simgraspnet import scenes

    R = np.array([[[0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [-1.0, 0.0, 0.0]]])  # x = approach down, y = closing
    c = np.array([[0.5, 0.0, 0.007]])
    opening = np.array([0.034])
    graspnet = scenes._table_collision(c, R, opening, 0.05, model=None)
    ours = scenes._table_collision(c, R, opening, 0.0548, scenes.LABEL_FINGERS, scenes.ExecutionModel())
    assert graspnet[0].tolist() == [True, True, True, True]
    assert ours[0].tolist() == [False, False, True, True]


def test_parallel_and_resumed_datasets_equal_the_serial_one(tmp_path):
    cfg = SceneDataConfig(num_scenes=2, num_views=1, objects_per_scene=1, labels=LabelConfig(num_points=8))
    serial = make_dataset(tmp_path / "serial", cfg)
    parallel = make_dataset(tmp_path / "parallel", cfg, jobs=2)
    files = sorted(p.relative_to(serial) for p in (serial / "scenes").rglob("*.npz"))
    assert len(files) == 4  # scene.npz + one view, per scene
    for rel in files:
        with np.load(serial / rel) as a, np.load(parallel / rel) as b:
            assert sorted(a.files) == sorted(b.files)
            for k in a.files:
                np.testing.assert_array_equal(a[k], b[k], err_msg=f"{rel}:{k}")
    # Resume: a complete scene is kept as it is, an incomplete one (no scene.json) is made again.
    kept = parallel / "scenes" / "scene_0000" / "scene.npz"
    stamp = kept.stat().st_mtime_ns
    (parallel / "scenes" / "scene_0001" / "scene.json").unlink()
    make_dataset(parallel, cfg)
    assert kept.stat().st_mtime_ns == stamp
    assert (parallel / "scenes" / "scene_0001" / "scene.json").is_file()
    with pytest.raises(ConfigError, match="jobs"):
        make_dataset(tmp_path / "bad", cfg, jobs=0)


def test_warmup_is_a_tenth_of_the_run_then_cosine():
    from grasp_bench.simgraspnet.train import lr_factor

    for epochs in (1, 10):
        warm = epochs / 10
        assert lr_factor("warmup_cosine", warm / 2, epochs) == pytest.approx(0.5)
        assert lr_factor("warmup_cosine", warm, epochs) == pytest.approx(1.0)
        assert lr_factor("warmup_cosine", epochs, epochs) == pytest.approx(0.0, abs=1e-12)
    assert lr_factor("cosine", 5, 10) == pytest.approx(0.5)
    assert lr_factor("exponential", 2.5, 10) == pytest.approx(0.95 ** 2)


def test_time_budget_stops_and_saves(tiny_dataset, tmp_path):
    from grasp_bench.simgraspnet.train import TrainConfig, train

    ckpt = tmp_path / "eco.safetensors"
    cfg = TrainConfig(model="economicgrasp", epochs=5, batch_size=1, num_points=1500, num_seeds=32)
    summary = train(tiny_dataset, ckpt, cfg, max_minutes=0.0)
    assert summary["steps"] == 1 and summary["stopped_early"] and ckpt.exists()


def test_step_budget_spans_the_schedule(tiny_dataset, tmp_path):
    from grasp_bench.simgraspnet.train import TrainConfig, log_path, train

    ckpt = tmp_path / "fg.tar"
    cfg = TrainConfig(model="finegrasp", steps=5, batch_size=1, num_points=1500, num_seeds=32)
    summary = train(tiny_dataset, ckpt, cfg)
    rows = [json.loads(line) for line in log_path(ckpt).read_text().splitlines()]
    assert summary["total_steps"] == 5 and not summary["stopped_early"]
    lrs = [r["lr"] for r in rows]  # the lr each step used: warm-up over the first half step, then cosine to 0
    assert lrs[1] == pytest.approx(8e-3 * (math.cos(math.pi * (1 - 0.5) / 4.5) + 1) / 2)
    assert lrs[0] == pytest.approx(8e-6)  # warm-up starts at 1e-3 of the base rate
    assert all(a > b for a, b in zip(lrs[1:], lrs[2:]))  # then the cosine falls every step


def test_offline_score_of_a_model_that_calls_everything_a_graspable_object(tiny_dataset, tmp_path, capsys):
    """Hand-checkable: objectness logits (0, 1) and graspness 1 on every point give recall 1 and
    accuracy = precision = the share of object points; every labelled seed point is found."""
    from grasp_bench.cli import main
    from grasp_bench.policies.neural.checkpoint import save_checkpoint
    from grasp_bench.policies.neural.models import build_model
    from grasp_bench.errors import ConfigError
    from grasp_bench.simgraspnet.score import collapse_failures, score_checkpoint

    torch.manual_seed(0)
    model = build_model("gsnet")
    with torch.no_grad():
        model.graspable.conv_graspable.weight.zero_()
        model.graspable.conv_graspable.bias.copy_(torch.tensor([0.0, 1.0, 1.0]))
        model.rotation.conv2.weight.zero_()  # every view scores the same: the argmax is view 0 for all seeds
        model.rotation.conv2.bias.zero_()
    s = score_checkpoint(model, tiny_dataset, num_points=2000, max_views=1)
    assert s.seed_views_distinct == 1.0 and s.top50_views == 1.0 and s.top50_views_nms == 1.0  # collapsed: caught
    assert {line.split(' ')[0] for line in collapse_failures(s)} >= {"top50_views_nms", "seed_views_distinct"}
    # The same collapsed head at the labelled seeds of its top 50 still gives one view; the label-best views of
    # those seeds are what a perfect view head would span there (at least one).
    assert s.top50_views_labelled == 1.0 and s.top50_views_label_best >= 1.0
    assert 0 < s.label_view_seeds <= 1 and 0 <= s.top50_good <= 1 and 0 <= s.top50_collision <= 1
    shares = [s.top50_good_all, s.top50_collision_all, s.top50_unlabelled, s.top50_wrong_view, s.top50_empty_cell]
    assert all(0 <= v <= 1 for v in shares) and abs(sum(shares) - 1) < 1e-9  # every one of the 50 is placed
    assert 0 < s.seeds_table < 1 and 0 <= s.top50_table <= 1  # every point is "object": seeds reach the table
    lattice = score_checkpoint(model, tiny_dataset, num_points=2000, max_views=1, lattice_masks=True)
    assert lattice.objectness_recall == s.objectness_recall and 0 <= lattice.top50_good <= 1
    # Ranked by graspness, which is 1 at every point, every grasp scores the same: no spread, caught.
    flat = score_checkpoint(model, tiny_dataset, num_points=2000, max_views=1, ranking="graspness")
    assert flat.score_std == 0.0 and s.score_std > 0 and flat.objectness_recall == s.objectness_recall
    assert any(line.startswith("score_std") for line in collapse_failures(flat))
    with pytest.raises(ConfigError, match="ranking must be one of score, graspness"):
        score_checkpoint(model, tiny_dataset, num_points=2000, max_views=1, ranking="width")
    assert s.views == 1 and s.points == 2000 and 0 < s.object_fraction < 1
    assert s.objectness_recall == 1.0 and s.seed_recall == 1.0
    assert s.objects >= 1 and s.object_coverage == 1.0  # every graspable object has seeds
    assert s.objectness_accuracy == pytest.approx(s.object_fraction)
    assert s.objectness_precision == pytest.approx(s.object_fraction)
    path = save_checkpoint(model, tmp_path / "all.safetensors")
    assert main(["checkpoint", "score", str(path), "--data", str(tiny_dataset), "--num-points", "2000"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["family"] == "gsnet" and out["objectness_recall"] == 1.0 and out["ranking"] == "score"
    named = {line.split(" ")[0] for line in out["collapse_failures"]}
    assert named >= {"top50_views_nms", "seed_views_distinct"}  # the CLI names the collapsed head's misses
    # what the shipping gate reads: the scored file and the data, by content
    from grasp_bench.protocol.provenance import file_sha256
    from grasp_bench.simgraspnet.shipping import dataset_identity

    assert out["checkpoint_sha256"] == file_sha256(path)
    assert out["data_identity"] == dataset_identity(tiny_dataset) and len(out["data_identity"]["config_sha256"]) == 64
    assert main(["checkpoint", "score", str(path), "--data", str(tiny_dataset), "--num-points", "2000",
                 "--views", "1", "--ranking", "graspness"]) == 0
    assert json.loads(capsys.readouterr().out)["score_std"] == 0.0


def test_economic_heads_are_never_taught_the_no_grasp_classes(tiny_dataset, monkeypatch):
    """Angle class 12 and depth class 4 mean "no grasp" and are never targets (ECO). Training on them (an
    earlier bug) pushed their probability towards 1, and every grasp decoded to a 5 cm depth the executor
    could not reach. Checked on the gradient of one view's loss, which a few optimiser steps on a tiny set
    only show through noise that differs from CPU to CPU: cross-entropy's gradient at a logit is
    (p_k - [k is the target]) / n, so a class never targeted gets no negative entry, and the real classes do."""
    from grasp_bench.policies.neural.models import build_model
    from grasp_bench.policies.neural.backbone import torch_threads
    from grasp_bench.simgraspnet.train import SimGraspNetDataset, TrainConfig, _spconv_cpu_backward, training_loss

    cfg = TrainConfig(model="economicgrasp", batch_size=1, num_points=1500, num_seeds=1024, view_sampling="label",
                      device="cpu")  # 48 label points an object: 1024 seeds and label views put a few on grasps
    torch.manual_seed(cfg.seed)
    model = build_model("economicgrasp").train()
    heads: dict = {}
    grasp_features = model._grasp_features

    def keeping_the_heads(*args):
        head = grasp_features(*args)
        for name in ("angle", "depth"):
            head[name].retain_grad()
        heads.update(head)
        return head

    monkeypatch.setattr(model, "_grasp_features", keeping_the_heads)
    sample = SimGraspNetDataset(tiny_dataset).sample(0, 1500, "scene", np.random.default_rng(0))
    with _spconv_cpu_backward(), torch_threads(1):  # as training runs it (spconv's CPU backward)
        total, parts = training_loss(model, sample, cfg, torch.Generator().manual_seed(0))
        total.backward()
    assert parts["angle"] > 0 and parts["depth"] > 0  # some seeds were taught an angle and a depth
    for name, none_class in (("angle", 12), ("depth", 4)):
        grad = heads[name].grad  # classes x seeds
        assert grad.shape[0] == none_class + 1
        assert (grad[:none_class] < 0).any(), name  # the targets' logits are pushed up
        assert (grad[none_class] >= 0).all() and (grad[none_class] > 0).any(), name  # "none" only ever down


def test_view_matching_expresses_label_angles_in_the_template_frame():
    """A label grasp (object view v, angle bin a) re-indexed by view_matching must be the same physical
    grasp as the template grasp (view t, bin (a + shift) mod 12) the network is trained to output:
    closing axes within one view step plus half an angle bin, for any object pose."""
    from scipy.spatial.transform import Rotation

    from grasp_bench.grasp import approach_to_rotation
    from grasp_bench.simgraspnet.labels import grasp_rotations
    from grasp_bench.policies.neural.ops import grasp_views
    from grasp_bench.simgraspnet.train import view_matching

    R_label = grasp_rotations()
    views = grasp_views(300).astype(np.float64)
    errors, unshifted = [], []
    for R_co in Rotation.random(20, random_state=0).as_matrix():
        perm, shift = view_matching(R_co)
        for t in range(0, 300, 7):
            for a in range(12):
                truth = (R_co @ R_label[perm[t], a])[:, 1]
                for k, out in (((a + shift[t]) % 12, errors), (a, unshifted)):
                    net = approach_to_rotation(-views[t], k * np.pi / 12)[0][:, 1]
                    out.append(np.degrees(np.arccos(min(1.0, abs(float(truth @ net))))))
    assert max(errors) < 20.0  # view spacing (~7 deg apart at 300 views) + half a 15 deg bin, projected
    assert np.median(errors) < 6.0
    assert np.median(unshifted) > 30.0  # the old targets: about uniform over 0-90 deg


def test_two_process_training_steps_resumes_and_refuses_another_process_count(tiny_dataset, tmp_path):
    """Data-parallel training over 2 gloo processes: one log row per optimiser step, a resumable state
    that records the process count, and a clear error when resumed with another count."""
    from grasp_bench.policies.neural.checkpoint import load_model
    from grasp_bench.simgraspnet.train import TrainConfig, log_path, train

    ckpt = tmp_path / "gsnet2.tar"
    cfg = TrainConfig(model="gsnet", steps=3, batch_size=2, num_points=1500, num_seeds=32, lr=1e-3)
    first = train(tiny_dataset, ckpt, cfg, max_steps=2, processes=2)
    assert first["processes"] == 2 and first["steps"] == 2
    second = train(tiny_dataset, ckpt, cfg, resume=True, processes=2)
    rows = [json.loads(line) for line in log_path(ckpt).read_text().splitlines()]
    assert [r["step"] for r in rows] == [1, 2, 3] and second["total_steps"] == 3
    assert all(np.isfinite(r["loss"]) for r in rows)
    assert load_model(ckpt).family == "gsnet"
    with pytest.raises(ConfigError, match="--processes 2"):
        train(tiny_dataset, ckpt, cfg, resume=True)


def test_keep_epochs_keeps_each_epochs_checkpoint_across_a_resume(tiny_dataset, tmp_path):
    """``keep_epochs`` copies the checkpoint of every completed epoch to ``NAME.stepN.SUFFIX`` (one view:
    an epoch per step), also in the run that resumes, and the last copy is the final checkpoint."""
    from grasp_bench.policies.neural.checkpoint import load_model
    from grasp_bench.simgraspnet.train import TrainConfig, epoch_checkpoint_path, train

    ckpt = tmp_path / "gsnet.tar"
    cfg = TrainConfig(model="gsnet", steps=3, batch_size=1, num_points=1500, num_seeds=32)
    train(tiny_dataset, ckpt, cfg, max_steps=2, keep_epochs=True)
    assert epoch_checkpoint_path(ckpt, 2) == tmp_path / "gsnet.step2.tar"
    assert sorted(p.name for p in tmp_path.glob("gsnet.step*")) == ["gsnet.step1.tar", "gsnet.step2.tar"]
    train(tiny_dataset, ckpt, cfg, resume=True, keep_epochs=True)
    assert epoch_checkpoint_path(ckpt, 3).read_bytes() == ckpt.read_bytes()
    assert load_model(epoch_checkpoint_path(ckpt, 1)).family == "gsnet"


def test_label_view_sampling_and_balanced_score_train(tiny_dataset, tmp_path):
    """The two training options of the sparse-label experiment run and log finite losses; an unknown
    view-sampling mode is a clear error."""
    from grasp_bench.simgraspnet.train import TrainConfig, log_path, train

    with pytest.raises(ConfigError, match="view-sampling"):
        TrainConfig(view_sampling="sometimes")
    ckpt = tmp_path / "gsnet_label_views.tar"
    cfg = TrainConfig(model="gsnet", steps=2, batch_size=1, num_points=1500, num_seeds=32,
                      view_sampling="label", balanced_score=True)
    summary = train(tiny_dataset, ckpt, cfg)
    rows = [json.loads(line) for line in log_path(ckpt).read_text().splitlines()]
    assert summary["total_steps"] == 2 and all(np.isfinite(r["score"]) for r in rows)


def test_mixed_view_sampling_and_table_negatives_train(tiny_dataset, tmp_path):
    """``mixed`` view sampling and table negatives (the score-head supervision of the ranking experiment)
    train EconomicGrasp with finite losses, and the same seed gives the same losses twice."""
    from grasp_bench.simgraspnet.train import TrainConfig, log_path, train

    cfg = TrainConfig(model="economicgrasp", steps=2, batch_size=1, num_points=1500, num_seeds=32,
                      view_sampling="mixed", table_negatives=True, view_loss="softmax")
    logs = []
    for name in ("a", "b"):
        ckpt = tmp_path / name / "eco.safetensors"
        assert train(tiny_dataset, ckpt, cfg)["total_steps"] == 2
        logs.append([json.loads(line) for line in log_path(ckpt).read_text().splitlines()])
    assert all(np.isfinite(r["score"]) and np.isfinite(r["angle"]) for r in logs[0])
    assert [r["score"] for r in logs[0]] == [r["score"] for r in logs[1]]


def test_table_negatives_add_table_seeds_to_the_score_loss(tiny_dataset):
    """With table negatives, seeds on the table (an untrained network puts some there) enter the score
    loss as "no grasp"; the other losses of the same draw are unchanged."""
    from grasp_bench.policies.neural.models import build_model
    from grasp_bench.simgraspnet.train import SimGraspNetDataset, TrainConfig, training_loss

    dataset = SimGraspNetDataset(tiny_dataset)
    parts = []
    for negatives in (False, True):
        cfg = TrainConfig(model="finegrasp", num_points=1500, num_seeds=64, table_negatives=negatives)
        torch.manual_seed(0)
        model = build_model("finegrasp").train()
        sample = dataset.sample(0, 1500, "scene", np.random.default_rng(0))
        _, p = training_loss(model, sample, cfg, torch.Generator().manual_seed(0))
        parts.append(p)
    assert parts[0]["score"] != parts[1]["score"]
    assert parts[0]["angle"] == parts[1]["angle"] and parts[0]["view"] == parts[1]["view"]


def test_lattice_targets_decode_to_grasps_that_pass_their_own_mask(tiny_dataset):
    """Labels written in GSNet's output format (the seed, its template view, the best lattice-good cell),
    decoded by ``GSNet.decode`` and placed in the world as the policy places them, are free of collision
    under the dataset's execution model: the targets describe exactly the grasps the network will run."""
    from grasp_bench.grasp import GraspSet
    from grasp_bench.policies.neural.models import GSNet, SeedPrediction
    from grasp_bench.simgraspnet.labels import DEPTHS_M
    from grasp_bench.simgraspnet.scenes import grasp_collision
    from grasp_bench.simgraspnet.train import SimGraspNetDataset, _seed_labels, lattice_collision

    ds = SimGraspNetDataset(tiny_dataset)
    rng = np.random.default_rng(0)
    s = ds.sample(0, 3000, "scene", rng)
    on_objects = np.flatnonzero(s["objectness"] > 0)
    seeds = s["points"][rng.choice(on_objects, min(256, len(on_objects)), replace=False)].astype(np.float64)
    first = _seed_labels(s, seeds, np.zeros(len(seeds), int))
    view = np.where(first["view"].max(axis=1) > 0, first["view"].argmax(axis=1), 0)
    lat = lattice_collision(s, seeds, view, _seed_labels(s, seeds, view))
    good = lat["valid"][:, None, None] & (lat["mu"] > 0) & ~lat["collision"] & (lat["width"] <= 0.1)
    keep = good.any(axis=(1, 2))
    assert keep.sum() >= 5, "the tiny scene should have lattice-good targets"
    score = np.where(good, 1.1 - lat["mu"], 0.0)[keep]
    model = GSNet()
    pred = SeedPrediction(seed_xyz=torch.from_numpy(seeds[keep]).float(),
                          view_xyz=model.template_views[torch.from_numpy(view[keep])],
                          head={"score": torch.from_numpy(score).float().permute(1, 2, 0),
                                "width": torch.from_numpy(lat["width"][keep] * 10 / 1.2).float().permute(1, 2, 0)},
                          num_graspable=int(keep.sum()))
    world = GraspSet(model.decode(pred)).transformed(s["T_world_camera"])
    geo = s["scene"].geometry(s["dataset_config"])
    owner = lat["owner"][keep]
    depth_bin = np.abs(np.asarray(DEPTHS_M)[None, :] - world.depths[:, None]).argmin(axis=1)
    for i in np.unique(owner):
        sel = np.flatnonzero(owner == i)
        # the mask was tested at the angle's widest depth (lattice_collision): test at that width, not
        # decode's float32 round trip of it
        cell = score[sel].reshape(len(sel), -1).argmax(axis=1)
        widths = lat["width"][keep][sel][np.arange(len(sel)), cell // 4].max(axis=1)
        coll = grasp_collision(world.translations[sel], world.rotations[sel], widths, geo["surface"], geo["model"],
                               obj=geo["objects"][i])
        assert not coll[np.arange(len(sel)), depth_bin[sel]].any()


def test_softmax_view_loss_teaches_the_argmax_on_one_view(tiny_dataset, tmp_path):
    """``view_loss="softmax"``: a few steps on the one view lower the view head's cross-entropy (the
    regression's collapse to one constant view is what it exists to avoid); a bad name is refused."""
    from grasp_bench.simgraspnet.train import TrainConfig, log_path, train

    with pytest.raises(ConfigError, match="view-loss"):
        TrainConfig(view_loss="hinge")
    ckpt = tmp_path / "gsnet.safetensors"
    cfg = TrainConfig(model="gsnet", batch_size=1, num_points=1500, num_seeds=32, lr=1e-3, view_sampling="label",
                      view_loss="softmax", lattice_masks=True, steps=8)
    train(tiny_dataset, ckpt, cfg, max_steps=8)
    view = [json.loads(line)["view"] for line in log_path(ckpt).read_text().splitlines()]
    taught = [v for v in view if v > 0]
    assert len(taught) >= 4 and taught[-1] < taught[0]


def test_dataset_piles_settle_on_sapien_too(tiny_dataset, tmp_path):
    """``dataset make --backend sapien``: the same scene settled by PhysX, labelled and rendered; an unknown
    backend is refused before any work."""
    import shutil

    pytest.importorskip("sapien")
    with pytest.raises(ConfigError, match="unknown backend"):
        SceneDataConfig(backend="mujoco")
    shutil.copytree(tiny_dataset / "labels", tmp_path / "labels")  # the label cache: no relabelling
    cfg = SceneDataConfig(num_scenes=1, num_views=1, objects_per_scene=2, labels=LabelConfig(num_points=48),
                          backend="sapien")
    make_dataset(tmp_path, cfg)
    meta = json.loads((tmp_path / "dataset.json").read_text())
    assert meta["config"]["backend"] == "sapien"
    ours = np.load(tmp_path / "scenes" / "scene_0000" / "scene.npz")["poses_world"]
    theirs = np.load(tiny_dataset / "scenes" / "scene_0000" / "scene.npz")["poses_world"]
    assert ours.shape == theirs.shape and np.all(ours[:, 2, 3] < 0.1)  # both objects rest on the table
    assert (tmp_path / "scenes" / "scene_0000" / "views" / "0000.npz").exists()
