"""Neural policies (GSNet, EconomicGrasp, FineGrasp) on CPU: weight conversion, architecture, checkpoints,
determinism and a forward pass on a simulated delicate scene (random weights)."""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
import pytest
import torch

spconv = pytest.importorskip("spconv.pytorch", reason="the neural policies need spconv 2.x (pip install spconv)")

from grasp_bench.errors import CheckpointError, ConfigError, PolicyError  # noqa: E402
from grasp_bench.policies.neural.backbone import (  # noqa: E402
    me_kernel_to_spconv,
    single_thread,
    spconv_kernel_to_me,
    torch_threads,
    voxelize,
)
from grasp_bench.policies.neural.checkpoint import (  # noqa: E402
    checkpoint_info,
    export_half,
    format_report,
    load_model,
    official_state_dict,
    save_checkpoint,
)
from grasp_bench.policies.neural.models import build_model  # noqa: E402
from grasp_bench.policies.neural.ops import cylinder_query, furthest_point_sample, grasp_views  # noqa: E402
from grasp_bench.policies.neural.policy import (  # noqa: E402
    EconomicGraspPolicy,
    FineGraspConfig,
    FineGraspPolicy,
    GSNetConfig,
    GSNetPolicy,
)

POLICIES = {"gsnet": GSNetPolicy, "economicgrasp": EconomicGraspPolicy, "finegrasp": FineGraspPolicy}


# ---------------------------------------------------------------------------------------------------
# MinkowskiEngine -> spconv conversion, against a reference written from ME's kernel rules
# (research/grasp_models.md §10.1: out[u] = sum_k W[k]^T in[u + off_k], k = i0 + K i1 + K^2 i2, odd K
# offsets i - K//2, K = 2 offsets i in {0, 1} at the input stride; the transpose scatters back).
# ---------------------------------------------------------------------------------------------------
def _offsets(K: int) -> np.ndarray:
    """ME hyper-cube offsets in kernel-index order: the first axis varies fastest."""
    centre = K // 2 if K % 2 else 0
    return np.array([(i0 - centre, i1 - centre, i2 - centre) for i2 in range(K) for i1 in range(K) for i0 in range(K)])


def _random_voxels(rng, n=300, extent=12):
    idx = np.unique(rng.integers(0, extent, size=(n, 3)), axis=0)
    return idx[rng.permutation(len(idx))]


def _sparse_tensor(idx, feats, shape=(32, 32, 32)):
    ind = torch.from_numpy(np.concatenate([np.zeros((len(idx), 1)), idx], axis=1).astype(np.int32))
    return spconv.SparseConvTensor(torch.from_numpy(feats).float(), ind, list(shape), 1)


def _rows_of(indices: torch.Tensor) -> dict:
    return {tuple(r[1:].tolist()): i for i, r in enumerate(indices)}


WRONG_PERMUTATIONS = [(4, 0, 1, 2, 3), (4, 1, 0, 2, 3), (4, 2, 0, 1, 3)]  # axes mirrored or swapped


def _me_from_spconv_wrong(kernel, K, perm):
    k3, cin, cout = kernel.shape
    return kernel.reshape(K, K, K, cin, cout).permute(*perm).contiguous()


@pytest.mark.parametrize("K", [3, 5])
def test_me_to_spconv_submanifold(K):
    rng = np.random.default_rng(K)
    idx = _random_voxels(rng)
    cin, cout = 4, 5
    x = rng.normal(size=(len(idx), cin))
    W = rng.normal(size=(K**3, cin, cout))  # ME kernel
    lookup = {tuple(v): i for i, v in enumerate(idx)}
    ref = np.zeros((len(idx), cout))
    for u, coord in enumerate(idx):
        for k, off in enumerate(_offsets(K)):
            j = lookup.get(tuple(coord + off))
            if j is not None:
                ref[u] += x[j] @ W[k]
    conv = spconv.SubMConv3d(cin, cout, K, padding=K // 2, bias=False)

    def run(weight):
        with torch.no_grad(), single_thread():
            conv.weight.copy_(weight)
            return conv(_sparse_tensor(idx, x)).features.double().numpy()

    Wt = torch.from_numpy(W).float()
    out = run(me_kernel_to_spconv(Wt, K))
    scale = np.abs(ref).max()
    assert np.abs(out - ref).max() < 1e-4 * scale
    assert torch.equal(spconv_kernel_to_me(me_kernel_to_spconv(Wt, K)), Wt)
    for perm in WRONG_PERMUTATIONS:  # the test can tell a wrong axis order
        assert np.abs(run(_me_from_spconv_wrong(Wt, K, perm)) - ref).max() > 0.05 * scale


def test_me_to_spconv_strided_and_transposed():
    rng = np.random.default_rng(7)
    idx = _random_voxels(rng, n=400, extent=16)
    cin, cmid, cout = 3, 4, 6
    x = rng.normal(size=(len(idx), cin))
    W = rng.normal(size=(8, cin, cmid))  # ME k2 s2 conv
    Wtr = rng.normal(size=(8, cmid, cout))  # ME k2 s2 transposed conv
    offs = _offsets(2)
    # Strided: outputs at floor(u / 2), out[o] = sum_k W[k]^T in[2 o + off_k].
    coarse = np.unique(idx // 2, axis=0)
    lookup = {tuple(v): i for i, v in enumerate(idx)}
    ref_down = np.zeros((len(coarse), cmid))
    for o, c in enumerate(coarse):
        for k, off in enumerate(offs):
            j = lookup.get(tuple(2 * c + off))
            if j is not None:
                ref_down[o] += x[j] @ W[k]
    # Transposed onto the fine voxels: fine v = 2 o + off_k takes W_tr[k]^T y[o].
    y = rng.normal(size=(len(coarse), cmid))
    cidx = {tuple(v): i for i, v in enumerate(coarse)}
    kidx = {tuple(off): k for k, off in enumerate(offs)}
    ref_up = np.stack([y[cidx[tuple(v // 2)]] @ Wtr[kidx[tuple(v - 2 * (v // 2))]] for v in idx])

    down = spconv.SparseConv3d(cin, cmid, 2, stride=2, padding=0, bias=False, indice_key="d")
    up = spconv.SparseInverseConv3d(cmid, cout, 2, bias=False, indice_key="d")

    def run(w_down, w_up):
        with torch.no_grad(), single_thread():
            down.weight.copy_(w_down)
            up.weight.copy_(w_up)
            xt = _sparse_tensor(idx, x)
            h = down(xt)
            rows = _rows_of(h.indices)
            got_down = h.features.double().numpy()[[rows[tuple(c)] for c in coarse]]
            order = [cidx[tuple(r[1:].tolist())] for r in h.indices]
            h = h.replace_feature(torch.from_numpy(y[order]).float())
            out = up(h)
            assert torch.equal(out.indices, xt.indices)  # back on the skip's voxels, in its order
            return got_down, out.features.double().numpy()

    got_down, got_up = run(me_kernel_to_spconv(torch.from_numpy(W).float(), 2), me_kernel_to_spconv(torch.from_numpy(Wtr).float(), 2))
    assert np.abs(got_down - ref_down).max() < 1e-4 * np.abs(ref_down).max()
    assert np.abs(got_up - ref_up).max() < 1e-4 * np.abs(ref_up).max()
    bad_down, bad_up = run(_me_from_spconv_wrong(torch.from_numpy(W).float(), 2, (4, 0, 1, 2, 3)),
                           _me_from_spconv_wrong(torch.from_numpy(Wtr).float(), 2, (4, 0, 1, 2, 3)))
    assert np.abs(bad_down - ref_down).max() > 0.05 * np.abs(ref_down).max()
    assert np.abs(bad_up - ref_up).max() > 0.05 * np.abs(ref_up).max()


def test_voxelize_floors_and_aligns_to_stride_16():
    pts = np.array([[-0.0101, 0.0049, 0.40], [-0.0099, 0.0051, 0.40], [-0.0101, 0.0049, 0.4001]])
    v = voxelize(pts, 0.005)
    q = np.floor(pts / 0.005).astype(int)
    shift = q[v.first_point[v.inverse]] - v.indices[v.inverse]
    assert np.all(shift % 16 == 0) and np.all(v.indices >= 0)
    assert len(v.indices) == len(np.unique(q, axis=0))
    assert all(s % 16 == 0 and s > int(v.indices[:, i].max()) for i, s in enumerate(v.spatial_shape))


def test_single_thread_restores_thread_count():
    before = torch.get_num_threads()
    with torch_threads(2):
        with single_thread():
            assert torch.get_num_threads() == 1
        assert torch.get_num_threads() == 2
    assert torch.get_num_threads() == before


# ---------------------------------------------------------------------------------------------------
# Point ops: official semantics
# ---------------------------------------------------------------------------------------------------
def test_furthest_point_sample_matches_reference_and_pads_with_index_0():
    rng = np.random.default_rng(0)
    pts = rng.normal(size=(200, 3)).astype(np.float32)
    ref, dist = [0], np.full(200, 1e10)
    for _ in range(49):
        dist = np.minimum(dist, ((pts - pts[ref[-1]]) ** 2).sum(1))
        ref.append(int(np.argmax(dist)))
    assert furthest_point_sample(torch.from_numpy(pts), 50).tolist() == ref
    few = furthest_point_sample(torch.from_numpy(pts[:5]), 8).tolist()
    assert sorted(set(few)) == [0, 1, 2, 3, 4] and few[5:] == [0, 0, 0]


def test_furthest_point_sample_of_more_seeds_starts_with_the_fewer_seeds():
    # Training takes 256 seeds and inference 1024; the grasp heads group over the seeds, and
    # benchmarks/cylinder_neighbours.py reads the overlap of the two off this prefix property.
    pts = torch.from_numpy(np.random.default_rng(2).normal(size=(3000, 3)).astype(np.float32))
    few, many = furthest_point_sample(pts, 256), furthest_point_sample(pts, 1024)
    assert many[:256].tolist() == few.tolist()
    assert len(set(many.tolist())) == 1024


def test_cylinder_query_takes_the_first_members_in_index_order():
    rng = np.random.default_rng(1)
    pts = (rng.uniform(-0.03, 0.03, size=(300, 3))).astype(np.float32)
    views = grasp_views(300)
    R = torch.from_numpy(
        np.stack([np.linalg.qr(rng.normal(size=(3, 3)))[0] for _ in range(20)]).astype(np.float32)
    )
    R[:, :, 2] *= torch.sign(torch.linalg.det(R))[:, None]
    centers = torch.from_numpy(pts[:20])
    idx, _ = cylinder_query(centers, R, torch.from_numpy(pts), 0.02, -0.02, 0.04, 16)
    for m in range(20):
        local = (pts - pts[m]) @ R[m].numpy()
        inside = (local[:, 1] ** 2 + local[:, 2] ** 2 < 0.02**2) & (local[:, 0] > -0.02) & (local[:, 0] < 0.04)
        members = np.flatnonzero(inside)[:16].tolist()
        expect = members + [members[0]] * (16 - len(members))
        assert idx[m].tolist() == expect
    assert np.allclose(np.linalg.norm(views, axis=1), 1.0, atol=1e-6)


# ---------------------------------------------------------------------------------------------------
# Architectures and checkpoints
# ---------------------------------------------------------------------------------------------------
def _seeded_model(family: str, seed: int = 0):
    """Random weights, with the graspable head biased so every point is an object point with graspness
    above 0.1 (random weights would otherwise leave the seed set empty and the test vacuous)."""
    torch.manual_seed(seed)
    model = build_model(family)
    with torch.no_grad():
        model.graspable.conv_graspable.weight.mul_(1e-3)
        model.graspable.conv_graspable.bias.copy_(torch.tensor([0.0, 1.0, 1.0]))
    return model


@pytest.fixture(scope="module")
def models():
    return {family: _seeded_model(family) for family in POLICIES}


EXPECTED = {
    # family: (parameters, state_dict keys, sample official shapes); research/grasp_models.md §2, §8, §9.
    "gsnet": (15_353_775, 216, {
        "backbone.conv0p1s1.kernel": (125, 3, 32),
        "backbone.conv1p1s2.kernel": (8, 32, 32),
        "backbone.block2.0.downsample.0.kernel": (32, 64),
        "backbone.block5.0.conv1.kernel": (27, 320, 192),
        "backbone.block8.0.downsample.0.kernel": (224, 192),
        "backbone.convtr4p16s2.kernel": (8, 256, 192),
        "backbone.bntr7.bn.running_var": (192,),
        "backbone.final.kernel": (192, 512),
        "backbone.final.bias": (1, 512),
        "graspable.conv_graspable.weight": (3, 512, 1),
        "rotation.conv2.weight": (300, 512, 1),
        "crop.mlps.layer0.conv.weight": (256, 515, 1, 1),
        "crop.mlps.layer1.bn.bn.num_batches_tracked": (),
        "swad.conv_swad.weight": (96, 256, 1),
    }),
    "economicgrasp": (15_750_238, None, {
        "view.conv1.weight": (512, 512, 1),
        "cy_group.mlps.layer0.conv.weight": (256, 515, 1, 1),
        "cy_group.local_interaction_module.msa.linears.3.weight": (259, 259),
        "cy_group.local_interaction_module.norm1.bias": (259,),
        "cy_group.mlps2.layer0.conv.weight": (256, 259, 1, 1),
        "grasp_head.global_interaction_module.msa.linears.0.weight": (64, 64),
        "grasp_head.conv_angle.weight": (13, 64, 1),
        "grasp_head.conv_depth.weight": (5, 64, 1),
        "grasp_head.conv_score.weight": (6, 64, 1),
    }),
    "finegrasp": (19_133_441, None, {
        "cy_groups.3.mlps2.layer1.conv.weight": (256, 256, 1, 1),
        "fuse_multi_scale.transformer.layers.1.self_attn.in_proj_weight": (768, 256),
        "fuse_multi_scale.transformer.layers.0.linear1.weight": (1024, 256),
        "fuse_multi_scale.attn.weight": (1, 256),
        "grasp_head.conv_width.weight": (1, 64, 1),
    }),
}


@pytest.mark.parametrize("family", list(POLICIES))
def test_parameter_counts_and_official_keys(models, family):
    params, num_keys, shapes = EXPECTED[family]
    model = models[family]
    assert sum(p.numel() for p in model.parameters()) == params
    assert sum(p.numel() for p in model.backbone.parameters()) == 14_646_816
    sd = official_state_dict(model)
    if num_keys is not None:
        assert len(sd) == num_keys
    for key, shape in shapes.items():
        assert tuple(sd[key].shape) == shape, key
    assert not any(k.startswith("backbone.") and k.endswith(".weight") and sd[k].ndim == 5 for k in sd)


@pytest.mark.parametrize("family,suffix", [("gsnet", ".tar"), ("finegrasp", ".safetensors")])
def test_save_load_gives_identical_outputs(models, scene, tmp_path, family, suffix):
    path = save_checkpoint(models[family], tmp_path / f"model{suffix}", epoch=1)
    report = checkpoint_info(path)
    assert report.loads and report.family == family and report.parameter_count == EXPECTED[family][0]
    assert "loads:      yes" in format_report(report)
    policy_cls = POLICIES[family]
    a = policy_cls(model=models[family])
    b = policy_cls(checkpoint=path)
    a.reset(3)
    b.reset(3)
    assert np.array_equal(a.plan(scene).array, b.plan(scene).array)


def test_half_precision_export_loads_and_keeps_metadata(models, tmp_path):
    from safetensors import safe_open

    src = save_checkpoint(models["economicgrasp"], tmp_path / "eco.safetensors", epoch=3, graspness="scene")
    info = export_half(src, tmp_path / "eco.fp16.safetensors")
    assert info["family"] == "economicgrasp" and 0.45 < info["bytes"] / info["source_bytes"] < 0.55
    assert 0 < info["max_abs_change"] < 1e-2 and info["metadata"] == {"epoch": "3", "graspness": '"scene"'}
    with safe_open(info["path"], "pt") as f:
        dtypes = {f.get_tensor(k).dtype for k in f.keys()}
    assert dtypes == {torch.float16, torch.int64}  # num_batches_tracked stays an integer
    back = load_model(info["path"])
    assert next(back.parameters()).dtype == torch.float32
    with pytest.raises(CheckpointError, match="safetensors"):
        export_half(src, tmp_path / "eco.fp16.tar")


def test_equal_weights_and_metadata_give_equal_files(models, tmp_path):
    """Determinism down to the file: the sha256 that run.json records must not depend on the save. safetensors
    orders its header from a Rust HashMap, which changed the bytes (and the sha) of every save of a
    bit-identical retrain before the header was sorted."""
    import hashlib

    meta = dict(epoch=3, step=2000, graspness="instance", num_points=15000, batch_size=2, data="/d", family="eco")
    digests, halves = set(), set()
    for i in range(4):
        path = save_checkpoint(models["economicgrasp"], tmp_path / f"eco{i}.safetensors", **meta)
        digests.add(hashlib.sha256(path.read_bytes()).hexdigest())
        halves.add(export_half(path, tmp_path / f"eco{i}.fp16.safetensors")["sha256"])
    assert len(digests) == 1 and len(halves) == 1
    report = checkpoint_info(path)
    assert report.loads and report.family == "economicgrasp"


def test_eco_checkpoint_with_release_era_names_loads(models, tmp_path):
    sd = official_state_dict(models["economicgrasp"])
    renamed = {("rotation." + k[5:] if k.startswith("view.") else k): v for k, v in sd.items()}
    torch.save({"epoch": 9, "model_state_dict": renamed}, tmp_path / "eco.tar")
    model = load_model(tmp_path / "eco.tar", "economicgrasp")
    assert torch.equal(model.view.conv1.weight, models["economicgrasp"].view.conv1.weight)


def test_wrong_files_raise_checkpoint_errors(models, tmp_path):
    junk = tmp_path / "junk.tar"
    junk.write_bytes(b"not a checkpoint at all" * 10)
    with pytest.raises(CheckpointError, match="neither a torch checkpoint"):
        load_model(junk)
    assert not checkpoint_info(junk).loads
    with pytest.raises(CheckpointError, match="does not exist"):
        load_model(tmp_path / "absent.tar")
    # Pickled code is refused (weights_only=True), not run.
    torch.save({"model_state_dict": {"a": torch.zeros(1)}, "args": argparse.Namespace(x=1)}, tmp_path / "code.tar")
    with pytest.raises(CheckpointError, match="refuses to unpickle"):
        load_model(tmp_path / "code.tar")
    # A GSNet file where EconomicGrasp is wanted: the missing and unexpected keys are named.
    gsnet = save_checkpoint(models["gsnet"], tmp_path / "gsnet.tar")
    with pytest.raises(CheckpointError) as err:
        EconomicGraspPolicy(checkpoint=gsnet)
    message = str(err.value)
    assert "looks like a gsnet checkpoint" in message
    assert "missing keys: cy_group." in message and "unexpected keys: crop." in message
    # A shape mismatch is named with both shapes.
    sd = official_state_dict(models["gsnet"])
    sd["rotation.conv2.weight"] = torch.zeros(200, 512, 1)
    torch.save({"model_state_dict": sd}, tmp_path / "bad_shape.tar")
    with pytest.raises(CheckpointError, match=r"rotation.conv2.weight \[200, 512, 1\] \(expected \[300, 512, 1\]\)"):
        load_model(tmp_path / "bad_shape.tar")
    report = checkpoint_info(tmp_path / "bad_shape.tar")
    assert not report.loads and report.shape_mismatches == (("rotation.conv2.weight", (200, 512, 1), (300, 512, 1)),)
    assert "shape mismatches (1)" in format_report(report)
    del sd["swad.conv1.bias"]
    torch.save({"model_state_dict": sd}, tmp_path / "missing.tar")
    assert checkpoint_info(tmp_path / "missing.tar").missing_keys == ("swad.conv1.bias",)


@pytest.mark.parametrize("name", list(POLICIES))
def test_policies_refuse_without_checkpoint(name, monkeypatch):
    from grasp_bench.policies.registry import make_policy

    repo = Path(__file__).resolve().parents[1]
    monkeypatch.chdir(repo)  # a user in the checkout, as the README's commands are run
    with pytest.raises(PolicyError, match="grasp-bench checkpoint info") as err:
        make_policy(name)
    for path in sorted(repo.glob(f"checkpoints/{POLICIES[name].family}-*/*.safetensors")):
        assert str(path.relative_to(repo)) in str(err.value)  # the refusal points at what the checkout ships


def test_normal_prior_needs_a_matching_backbone(models):
    with pytest.raises(ConfigError, match="use_normal"):
        FineGraspPolicy(FineGraspConfig(use_normal=True), model=models["finegrasp"])


# ---------------------------------------------------------------------------------------------------
# Inference on a simulated delicate scene
# ---------------------------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def scene():
    from grasp_bench.envs.clutter_clear import scene_observation

    return scene_observation(scene=0, seed=0)


@pytest.mark.parametrize("family", list(POLICIES))
def test_forward_on_delicate_scene_gives_valid_grasps(models, scene, family):
    policy = POLICIES[family](model=models[family])
    policy.reset(0)
    grasps = policy.plan(scene)
    assert len(grasps) == 1024
    grasps.validate()
    assert np.all(np.diff(grasps.scores) <= 0)
    assert np.all(np.isin(np.round(grasps.depths, 6), [0.01, 0.02, 0.03, 0.04, 0.05]))
    # Grasp centres are sampled cloud points: in front of the camera, above the table.
    world = grasps.transformed(scene.T_world_camera).translations
    assert np.all(grasps.translations[:, 2] > 0.1) and np.all(world[:, 2] > -0.021)


def test_same_seed_same_grasps_and_seed_matters(models, scene):
    policy = GSNetPolicy(model=models["gsnet"])
    policy.reset(5)
    first = policy.plan(scene).array
    policy.reset(5)
    assert np.array_equal(first, policy.plan(scene).array)
    policy.reset(6)
    assert not np.array_equal(first, policy.plan(scene).array)


def test_collision_filter_and_max_grasps(models, scene):
    plain = GSNetPolicy(GSNetConfig(seed=0), model=models["gsnet"]).plan(scene)
    filtered = GSNetPolicy(GSNetConfig(seed=0, collision_thresh=0.01, max_grasps=50), model=models["gsnet"]).plan(scene)
    assert len(filtered) <= 50
    rows = {tuple(r) for r in np.round(plain.array, 9)}
    assert all(tuple(r) in rows for r in np.round(filtered.array, 9))


def test_execution_masks_drop_exactly_the_grasps_the_label_masks_reject(models, scene):
    """``execution_masks`` keeps a subset of the unfiltered grasps, and every grasp it drops is one the
    labels' own masks (grasp_collision with the default ExecutionModel) reject at that grasp's depth."""
    from grasp_bench.grasp import GraspSet
    from grasp_bench.pointcloud import transform_points
    from grasp_bench.simgraspnet.labels import DEPTHS_M
    from grasp_bench.simgraspnet.scenes import ExecutionModel, grasp_collision

    plain_policy = GSNetPolicy(GSNetConfig(seed=0), model=models["gsnet"])
    plain = plain_policy.plan(scene)
    masked = GSNetPolicy(GSNetConfig(seed=0, execution_masks=True), model=models["gsnet"]).plan(scene)
    assert len(masked) < len(plain)  # an untrained head's grasps mostly collide
    rows = {tuple(r) for r in np.round(plain.array, 9)}
    kept = {tuple(r) for r in np.round(masked.array, 9)}
    assert kept <= rows
    plain_policy.reset(0)
    _, crop = plain_policy.sample_points(scene)
    T = np.asarray(scene.T_world_camera)
    pts = transform_points(T, crop)
    pts = pts[pts[:, 2] > scene.workspace.z_min_m]
    world = plain.transformed(T)
    coll = grasp_collision(world.translations, world.rotations, world.widths, pts, ExecutionModel())
    at_depth = coll[np.arange(len(world)), np.abs(np.asarray(DEPTHS_M)[None] - world.depths[:, None]).argmin(axis=1)]
    dropped = np.array([tuple(r) not in kept for r in np.round(plain.array, 9)])
    assert np.array_equal(dropped, at_depth)
    # Two hand-made grasps: straight down onto a free patch of table is kept, the same grasp 3 cm into
    # the table (beyond the executor's 2 cm shift) is dropped.
    free = pts[:, :2].min(axis=0) - 0.08  # outside the objects' footprint
    # columns: approach -z, closing +x, height -y (a right-handed frame)
    R = np.stack([np.array([[0.0, 1.0, 0.0], [0.0, 0.0, -1.0], [-1.0, 0.0, 0.0]])] * 2)
    centres = np.array([[free[0], free[1], 0.01], [free[0], free[1], -0.03]])
    T_cw = np.linalg.inv(T)
    hand = GraspSet.from_components(
        scores=np.ones(2), widths=np.full(2, 0.03), depths=np.full(2, 0.01),
        rotations=T_cw[:3, :3] @ R, translations=transform_points(T_cw, centres), heights=0.02)
    assert GSNetPolicy._execution_collision(hand, crop, scene).tolist() == [False, True]


def test_straight_down_turns_the_near_vertical_decoded_grasps_only(models, scene):
    """``straight_down_deg``: the same grasps in the same order, those within the limit of world -z turned
    exactly onto it (point, width, depth and score kept), the rest unchanged."""
    T = np.asarray(scene.T_world_camera)
    plain = GSNetPolicy(GSNetConfig(seed=0), model=models["gsnet"]).plan(scene)
    tilt = np.degrees(np.arccos(np.clip(-plain.transformed(T).rotations[:, 2, 0], -1, 1)))
    limit = float(np.clip(np.median(tilt), 1.0, 89.0))  # an untrained head's views: turn about half of them
    turned = GSNetPolicy(GSNetConfig(seed=0, straight_down_deg=limit), model=models["gsnet"]).plan(scene)
    assert len(turned) == len(plain) > 0
    np.testing.assert_allclose(turned.array[:, :4], plain.array[:, :4])
    np.testing.assert_allclose(turned.translations, plain.translations, atol=1e-12)
    down_plain = -plain.transformed(T).rotations[:, 2, 0]
    down_turned = -turned.transformed(T).rotations[:, 2, 0]
    near = down_plain >= np.cos(np.radians(limit))
    assert 0 < near.sum() < len(plain)
    np.testing.assert_allclose(down_turned[near], 1.0, atol=1e-9)
    np.testing.assert_allclose(turned.rotations[~near], plain.rotations[~near], atol=1e-12)


def test_mask_fallback_ranks_rejected_grasps_after_every_kept_one(models, scene, monkeypatch):
    """``mask_fallback`` returns every unfiltered grasp: those the masks keep, in their own order and with
    their own scores, ranked above all those the masks reject; alone it is a clear error. (The masks are
    replaced by every other grasp rejected: this fixture's untrained head has all its grasps rejected.)"""
    from grasp_bench.errors import ConfigError

    plain = GSNetPolicy(GSNetConfig(seed=0), model=models["gsnet"]).plan(scene)
    monkeypatch.setattr(GSNetPolicy, "_execution_collision",
                        staticmethod(lambda grasps, crop, obs: np.arange(len(grasps)) % 2 == 1))
    kept = GSNetPolicy(GSNetConfig(seed=0, execution_masks=True), model=models["gsnet"]).plan(scene)
    both = GSNetPolicy(GSNetConfig(seed=0, execution_masks=True, mask_fallback=True),
                       model=models["gsnet"]).plan(scene)
    assert len(both) == len(plain) > len(kept) > 0
    ranked = both.sorted()
    np.testing.assert_array_equal(ranked.array[: len(kept)], kept.array)  # the kept ones, first, unchanged
    assert ranked.scores[len(kept) - 1] > ranked.scores[len(kept)]
    rest = {tuple(r) for r in np.round(ranked.array[len(kept):, 1:], 9)}  # then the rejected ones, scores aside
    assert rest | {tuple(r) for r in np.round(kept.array[:, 1:], 9)} == {tuple(r) for r in np.round(plain.array[:, 1:], 9)}
    with pytest.raises(ConfigError, match="mask_fallback"):
        GSNetConfig(mask_fallback=True)


def test_graspness_ranking_reorders_the_same_grasps_by_the_graspness_head_at_their_seeds(models, scene):
    """``ranking="graspness"`` returns the decoded grasps unchanged but scored by the graspness head's
    value at each grasp's seed (read here from the head's own output, by a hook), every one above the
    threshold the seeds were drawn with; an unknown ranking is a clear error naming the choices."""
    from scipy.spatial import cKDTree

    from grasp_bench.errors import ConfigError
    from grasp_bench.policies.neural.models import GRASPNESS_THRESHOLD

    model = models["finegrasp"]
    plain = FineGraspPolicy(FineGraspConfig(seed=0), model=model).plan(scene)
    heads = []
    hook = model.graspable.register_forward_hook(lambda module, args, out: heads.append(out[0].detach()))
    policy = FineGraspPolicy(FineGraspConfig(seed=0, ranking="graspness"), model=model)
    try:
        ranked = policy.plan(scene)
    finally:
        hook.remove()
    policy.reset(0)
    points, _ = policy.sample_points(scene)
    assert len(ranked) == len(plain) and np.all(np.diff(ranked.scores) <= 0)
    key = lambda arr: sorted(tuple(r) for r in np.round(arr[:, 1:], 9))  # everything but the score
    assert key(ranked.array) == key(plain.array)
    seed_index = cKDTree(points).query(ranked.translations)[1]
    np.testing.assert_allclose(ranked.scores, heads[0][2].double().numpy()[seed_index], rtol=1e-6)
    assert ranked.scores.min() > GRASPNESS_THRESHOLD
    with pytest.raises(ConfigError, match="ranking is one of score, graspness"):
        FineGraspConfig(ranking="objectness")


def test_backbone_keeps_me_grid_alignment_and_is_deterministic_with_threads(models):
    """Shifting a cloud by 16 voxels (the total stride) leaves every feature unchanged, as on ME's
    floor-aligned grid; the backbone gives the same answer when the caller runs 2 threads."""
    rng = np.random.default_rng(2)
    q = np.unique(rng.integers(-40, 40, size=(1500, 3)) * np.array([1, 1, 0]) + rng.integers(60, 64, size=(1500, 3)) * np.array([0, 0, 1]), axis=0)
    pts = (q + 0.5) * 0.005
    backbone = models["gsnet"].backbone

    def features(points):
        v = voxelize(points)
        with torch.inference_mode():
            return backbone(torch.ones(len(v.indices), 3), v)[torch.from_numpy(v.inverse)].numpy()

    base = features(pts)
    aligned = np.abs(features(pts + 16 * 0.005) - base).max()
    shifted = np.abs(features(pts + 0.005) - base).max()  # a one-voxel shift regroups the coarse levels
    assert aligned < 1e-6 and shifted > 100 * max(aligned, 1e-6)
    with torch_threads(2):
        assert np.array_equal(features(pts), base)
