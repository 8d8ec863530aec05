"""Training GSNet / EconomicGrasp / FineGrasp on a SimGraspNet dataset (research/grasp_models.md §3-§6).

One step per scene view: sample the cloud, voxelise, run the backbone and ``graspable`` head, pick seeds
(objectness argmax 1 and graspness > 0.1 on the *predicted* maps, as GSNet trains; while the network is
still too untrained to give ``num_seeds // 4`` such points the ground-truth object points with label
graspness > 0.1 are used instead), furthest-point sample them, sample one view per seed from the
min-max-normalised predicted view scores (GSNet/ECO ``ApproachNet`` in training), then the family's head.

Seed labels: each seed takes its nearest label point (all objects, camera frame) and counts as labelled
when that point is within 5 mm (ECO ``process_grasp_labels``). Label views are rotated into the camera by
nearest-view matching; in-plane angle indices are reused as they are (the approximation GSNet and ECO make).

Losses: GSNet: 1 CE(objectness) + 10 SmoothL1(graspness, object points) + 100 SmoothL1(view) + 15
SmoothL1(score, log-normalised mu of the chosen view) + 10 SmoothL1(width x 10 where the label score > 0).
ECO / FineGrasp: objectness 1, graspness 10, view 100, CE angle (13) 1, CE depth (5) 1, CE score class
(floor(s x 10 / 2)) 1, SmoothL1 width x 10 10.

Schedules (per-step LambdaLR on the fractional epoch): GSNet lr 1e-3 x 0.95^epoch; EconomicGrasp lr 1e-3
cosine ``(cos(pi e / E) + 1) / 2``; FineGrasp lr 0.008, weight decay 1e-5, linear warm-up over the first tenth
of the run (the paper's 1 of 10 epochs, kept as a fraction so short runs warm up and still decay) then
cosine, gradient clipping at norm 10. All use Adam.
"""

from __future__ import annotations

import contextlib
import json
import logging
import math
import shutil
import time
from dataclasses import asdict, dataclass, replace
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F
from scipy.spatial import cKDTree

from grasp_bench.errors import ConfigError
from grasp_bench.pointcloud import transform_points
from grasp_bench.policies.neural.backbone import torch_threads, voxelize
from grasp_bench.policies.neural.models import GRASPNESS_THRESHOLD
from grasp_bench.policies.neural.ops import furthest_point_sample, grasp_views, viewpoint_to_matrix
from grasp_bench.grasp import approach_to_rotation
from grasp_bench.simgraspnet.labels import NUM_ANGLES, ObjectLabels, grasp_rotations

__all__ = ["TrainConfig", "SimGraspNetDataset", "train", "training_loss"]

log = logging.getLogger(__name__)

LABEL_RADIUS_M = 0.005  # ECO valid_mask: seed within 5 mm of its label point
ECO_NUM_ANGLE_CLASSES, ECO_NUM_DEPTH_CLASSES, ECO_NUM_SCORE_CLASSES = 13, 5, 6

# Per family: (lr, weight decay, schedule, grad clip) from each paper's released training config.
PAPER_SCHEDULES = {
    "gsnet": (1e-3, 0.0, "exponential", None),
    "economicgrasp": (1e-3, 0.0, "cosine", None),
    "finegrasp": (8e-3, 1e-5, "warmup_cosine", 10.0),
}


@dataclass(frozen=True)
class TrainConfig:
    """Training settings; ``None`` fields take the family's paper value (PAPER_SCHEDULES)."""

    model: str = "gsnet"
    """gsnet, economicgrasp or finegrasp."""
    epochs: int = 10
    """Passes over the dataset's views."""
    steps: int | None = None
    """Total optimiser steps; None: ``epochs`` passes. When set it replaces ``epochs``, and the learning-rate
    schedule spans exactly these steps (a budget that ends mid-epoch still completes its schedule)."""
    batch_size: int = 4
    """Views whose losses are summed per optimiser step."""
    lr: float | None = None
    """Adam learning rate."""
    weight_decay: float | None = None
    """Adam weight decay."""
    schedule: str | None = None
    """exponential (0.95^epoch), cosine, or warmup_cosine (linear warm-up over the first tenth, then cosine)."""
    grad_clip: float | None = None
    """Gradient norm clip; None: the family's value (FineGrasp 10, else off)."""
    graspness: str = "scene"
    """Graspness target: scene (GSNet min-max) or instance (FineGrasp instance-level)."""
    num_points: int = 20000
    """Points sampled per view (GSNet 15k, ECO/FineGrasp 20k; a few thousand on CPU)."""
    num_seeds: int = 1024
    """Seeds per view (M_POINT 1024; fewer on CPU)."""
    seed: int = 0
    """Seed of point sampling, view sampling and the initial weights."""
    device: str = "cpu"
    """torch device."""
    view_sampling: str = "predicted"
    """Which view a seed's grasp heads train on: ``predicted`` (GSNet/ECO: drawn from the network's own
    min-max-normalised view scores) or ``label`` (a seed with any labelled view draws it from its label
    view graspness) or ``mixed`` (each labelled seed draws from its label views with probability
    :data:`MIXED_LABEL_SHARE`, else keeps the network's own draw). Our execution-model masks leave about
    0.2 % of label grasps, so predicted views are nearly always empty and the grasp heads see almost only
    "no grasp" targets. With ``label`` the reverse holds: the score head of a labelled seed only ever sees
    views that hold a grasp, so nothing teaches it to score the wrong view that inference's argmax picks
    low; ``mixed`` shows it both. Measured on FineGrasp (400 piles, 2000 steps): ``mixed`` raised that
    average ranking on held-out piles but put fewer label grasps among the 50 best, and the closed loop
    followed the top (docs/neural_collapse.md); ``label`` stays the recipe."""
    view_loss: str = "regression"
    """How the view head is taught: ``regression`` (the papers: smooth L1 of all 300 view scores towards the
    min-max-normalised label view graspness, weight 100) or ``softmax`` (cross-entropy of the softmax over
    the 300 views against the label view graspness normalised to sum 1, on seeds that have a labelled view;
    weight 1). Inference takes the argmax either way. With labels as sparse as ours (a fifth to a half of
    the seeds have any labelled view), the regression is minimised by the views' mean target and its
    argmax is one constant view for every seed (``seed_views_distinct`` 1 in every GSNet overfit run);
    cross-entropy trains the argmax itself."""
    lattice_masks: bool = False
    """Mask each seed's grasp targets as the network will express them: its camera template view and
    15-degree bin, centred on the seed, tested against the scene with the dataset's ExecutionModel
    (:func:`lattice_collision`). Off: the masks of the object-frame label grasps they are re-indexed from,
    which the 300-view x 12-bin lattice moves by 6-9 degrees (simgraspnet/lattice.py); in clutter with a
    millimetre of clearance that turns many masked-good targets into collisions."""
    balanced_score: bool = False
    """GSNet: average the score loss over label-grasp cells and empty cells separately, then weight the
    two equally (the paper's loss is one mean over all cells, dominated by empty ones here)."""
    table_negatives: bool = False
    """EconomicGrasp / FineGrasp: also teach the score head "no grasp" (class 0) on seeds that lie on the
    table (segmentation 0). Their score loss otherwise covers only seeds with a label point within 5 mm,
    so a seed the graspness head wrongly puts on the table is never told it holds nothing (GSNet's loss
    already covers every seed)."""

    def __post_init__(self) -> None:
        if self.model not in PAPER_SCHEDULES:
            raise ConfigError(f"--model must be one of {', '.join(PAPER_SCHEDULES)}, got {self.model!r}")
        if self.graspness not in ("scene", "instance"):
            raise ConfigError(f"--graspness must be scene or instance, got {self.graspness!r}")
        if self.schedule is not None and self.schedule not in ("exponential", "cosine", "warmup_cosine"):
            raise ConfigError(f"unknown schedule {self.schedule!r}; exponential, cosine or warmup_cosine")
        for name in ("epochs", "batch_size", "num_points", "num_seeds"):
            if int(getattr(self, name)) < 1:
                raise ConfigError(f"TrainConfig.{name} must be >= 1")
        if self.view_loss not in ("regression", "softmax"):
            raise ConfigError(f"--view-loss must be regression or softmax, got {self.view_loss!r}")
        if self.view_sampling not in ("predicted", "label", "mixed"):
            raise ConfigError(f"--view-sampling must be predicted, label or mixed, got {self.view_sampling!r}")
        if self.steps is not None and int(self.steps) < 1:
            raise ConfigError(f"TrainConfig.steps must be >= 1 (or None for --epochs), got {self.steps!r}")

    def resolved(self) -> TrainConfig:
        lr, wd, schedule, clip = PAPER_SCHEDULES[self.model]
        return replace(self, lr=self.lr if self.lr is not None else lr,
                       weight_decay=self.weight_decay if self.weight_decay is not None else wd,
                       schedule=self.schedule or schedule, grad_clip=self.grad_clip if self.grad_clip is not None else clip)


WARMUP_FRACTION = 0.1  # FineGrasp: 1 warm-up epoch of 10
MIXED_LABEL_SHARE = 0.5  # --view-sampling mixed: share of labelled seeds whose grasp heads train on a label view


def lr_factor(schedule: str, epoch: float, epochs: int) -> float:
    """Learning-rate multiplier at fractional ``epoch``."""
    if schedule == "exponential":
        return 0.95 ** math.floor(epoch)
    if schedule == "cosine":
        return (math.cos(math.pi * epoch / epochs) + 1.0) / 2.0
    warm = WARMUP_FRACTION * epochs
    if epoch < warm:
        return max(epoch / warm, 1e-3)
    return (math.cos(math.pi * (epoch - warm) / max(epochs - warm, 1e-9)) + 1.0) / 2.0


# ---------------------------------------------------------------------------------------------------
# Data
# ---------------------------------------------------------------------------------------------------
def _cell_bits(packed: np.ndarray, shape: tuple) -> np.ndarray:
    """A scene's packed collision mask (``np.packbits`` of the points x views x angles x depths bools) as
    points x views x bytes: each (point, view) row owns whole bytes (12 x 4 = 48 bits), so it stays packed in
    memory (an eighth of the bools: 206 scenes held 7.4 MB per object unpacked, 11 GB per training
    process) and :func:`_cell_mask` unpacks only the rows a seed looks up."""
    points, views, *cell = shape
    bits = int(np.prod(cell))
    if bits % 8:
        raise ValueError(f"label cells of {bits} bits do not fill whole bytes")
    return np.asarray(packed, dtype=np.uint8)[: points * views * bits // 8].reshape(points, views, bits // 8)


def _cell_mask(cell_bits: np.ndarray, p: np.ndarray, v: np.ndarray) -> np.ndarray:
    """The angles x depths collision bools of label point ``p`` at view ``v`` (arrays of equal length)."""
    rows = np.unpackbits(cell_bits[p, v], axis=-1).astype(bool)
    return rows.reshape(len(p), NUM_ANGLES, -1)


class _Scene:
    """Everything of one scene the seed labels need, in object frames."""

    def __init__(self, folder: Path, label_dir: Path, label_cache: dict) -> None:
        meta = json.loads((folder / "scene.json").read_text())
        self.meta = meta
        data = np.load(folder / "scene.npz")
        self.poses = data["poses_world"]
        self._geometry = None
        self.objects = []
        for i, fname in enumerate(meta["label_files"]):
            if fname not in label_cache:
                label_cache[fname] = ObjectLabels.load(label_dir / fname)
            lab = label_cache[fname]
            self.objects.append({
                "labels": lab, "collision_bits": _cell_bits(data[f"collision_{i}"], lab.scores.shape),
                "view_graspness": data[f"view_graspness_{i}"].astype(np.float32),
                **{k: data[f"{k}_{i}"] for k in ("eco_angle", "eco_depth", "eco_score", "eco_width")},
            })


    def geometry(self, dataset_config: dict) -> dict:
        """The scene's surface (world, m), each object's GraspedObject and the dataset's ExecutionModel, as
        ``make_scene`` built its masks from them; computed on first use (meshes are loaded then)."""
        if self._geometry is None:
            import trimesh

            from grasp_bench.scene.object_set import load_object_set
            from grasp_bench.simgraspnet.labels import collision_points
            from grasp_bench.simgraspnet.scenes import execution_model_from_dict, grasped_object

            spec = self.meta["spec"]
            object_set = load_object_set(spec["object_set"])
            meshes = [trimesh.load(str(object_set.get(n).visual_mesh), force="mesh", process=False)
                      for n in self.meta["object_names"]]
            voxel = float(dataset_config.get("collision_voxel_m", 0.004))
            surface = np.concatenate([transform_points(T, collision_points(m, voxel, spec["seed"]))
                                      for m, T in zip(meshes, self.poses)])
            self._geometry = {"surface": surface, "objects": [grasped_object(m, T) for m, T in zip(meshes, self.poses)],
                              "model": execution_model_from_dict(dataset_config.get("execution"))}
        return self._geometry


class SimGraspNetDataset:
    """The views of a SimGraspNet folder (``dataset make``), loaded lazily; scenes and labels cached."""

    def __init__(self, root: Path | str) -> None:
        self.root = Path(root)
        meta_path = self.root / "dataset.json"
        if not meta_path.exists():
            raise ConfigError(f"{self.root} is not a SimGraspNet dataset (no dataset.json); make one with "
                              "`grasp-bench dataset make --out DIR`")
        self.meta = json.loads(meta_path.read_text())
        self.items = []
        for name in self.meta["scenes"]:
            for view in sorted((self.root / "scenes" / name / "views").glob("*.npz")):
                self.items.append((name, view))
        if not self.items:
            raise ConfigError(f"{self.root} holds no views")
        self._scenes: dict = {}
        self._labels: dict = {}

    def __len__(self) -> int:
        return len(self.items)

    def scene(self, name: str) -> _Scene:
        if name not in self._scenes:
            self._scenes[name] = _Scene(self.root / "scenes" / name, self.root / "labels", self._labels)
        return self._scenes[name]

    def sample(self, index: int, num_points: int, graspness: str, rng: np.random.Generator) -> dict:
        name, path = self.items[index]
        with np.load(path) as v:
            pts, seg = v["points"], v["segmentation"].astype(np.int64)
            g = v["graspness_instance" if graspness == "instance" else "graspness_scene"]
            T_wc = v["T_world_camera"]
        n = len(pts)
        idx = rng.choice(n, num_points, replace=False) if n >= num_points else np.concatenate(
            [np.arange(n), rng.choice(n, num_points - n, replace=True)])
        return {"points": pts[idx], "objectness": (seg[idx] > 0).astype(np.int64), "graspness": g[idx].astype(np.float32),
                "segmentation": seg[idx], "rows": idx, "scene": self.scene(name), "T_world_camera": T_wc,
                "dataset_config": self.meta.get("config", {})}


_VIEWS = grasp_views(300).astype(np.float64)
_LABEL_FRAMES = grasp_rotations()[:, 0]  # 300 x 3 x 3: each object-frame label view at in-plane angle 0
_TEMPLATE_FRAMES = approach_to_rotation(-_VIEWS, 0.0)  # 300 x 3 x 3: the network's template views, angle 0


def view_matching(R_camera_object: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """For each camera template view t: the nearest object-frame label view ``perm[t]`` and the in-plane
    angle offset ``shift[t]`` (in 15-degree bins) between the two views' angle-0 frames.

    Both frames follow ``batch_viewpoint_params_to_matrix``, whose angle-0 closing axis is horizontal in
    the frame the view is written in: the object's for labels, the camera's for the network. Label angle
    bin ``a`` of object view ``perm[t]`` is therefore camera bin ``(a + shift[t]) mod 12`` of template
    ``t``; reusing ``a`` unchanged (GSNet's and ECO's approximation) gives every seed an angle target that
    depends on the object's pose, which no network can learn."""
    perm = np.argmax((_VIEWS @ R_camera_object) @ _VIEWS.T, axis=1)
    closing = (R_camera_object @ _LABEL_FRAMES[perm])[:, :, 1]  # 300 x 3, camera frame
    theta = np.arctan2(np.einsum("ij,ij->i", closing, _TEMPLATE_FRAMES[:, :, 2]),
                       np.einsum("ij,ij->i", closing, _TEMPLATE_FRAMES[:, :, 1]))
    shift = np.round(theta / (np.pi / NUM_ANGLES)).astype(np.int64) % NUM_ANGLES  # the jaws are symmetric: mod pi
    return perm, shift


def _seed_labels(sample: dict, seed_xyz: np.ndarray, view_idx: np.ndarray) -> dict:
    """Labels of each seed (nearest label point) for its chosen view, in the camera frame: label views
    and in-plane angles re-expressed in the network's template frames (:func:`view_matching`)."""
    scene: _Scene = sample["scene"]
    T_cw = np.linalg.inv(sample["T_world_camera"])
    cam_pts, owner, local = [], [], []
    matches = []
    for i, (obj, T_wo) in enumerate(zip(scene.objects, scene.poses)):
        T_co = T_cw @ T_wo
        cam_pts.append(transform_points(T_co, obj["labels"].points.astype(np.float64)))
        owner.append(np.full(len(obj["labels"].points), i))
        local.append(np.arange(len(obj["labels"].points)))
        matches.append(view_matching(T_co[:3, :3]))
    cam_pts, owner, local = np.concatenate(cam_pts), np.concatenate(owner), np.concatenate(local)
    dist, nn = cKDTree(cam_pts).query(seed_xyz, k=1)
    m = len(seed_xyz)
    out = {"valid": dist < LABEL_RADIUS_M, "view": np.zeros((m, 300), np.float32),
           "mu": np.zeros((m, 12, 4), np.float32), "width": np.zeros((m, 12, 4), np.float32),
           "collision": np.ones((m, 12, 4), bool), "eco_angle": np.full(m, 12), "eco_depth": np.full(m, 4),
           "eco_score": np.zeros(m, np.float32), "eco_width": np.full(m, 0.1, np.float32),
           "owner": np.full(m, -1)}
    for i, obj in enumerate(scene.objects):
        sel = np.nonzero(owner[nn] == i)[0]
        if len(sel) == 0:
            continue
        p = local[nn[sel]]
        out["owner"][sel] = i
        perm, shift = matches[i]
        out["view"][sel] = obj["view_graspness"][p][:, perm]
        t = view_idx[sel]
        v = perm[t]
        # camera bin k holds label bin (k - shift) mod 12
        a = (np.arange(NUM_ANGLES)[None, :] - shift[t][:, None]) % NUM_ANGLES
        rows = np.arange(len(sel))[:, None]
        out["mu"][sel] = obj["labels"].scores[p, v][rows, a]
        out["width"][sel] = obj["labels"].widths[p, v][rows, a]
        out["collision"][sel] = _cell_mask(obj["collision_bits"], p, v)[rows, a]
        for k in ("eco_angle", "eco_depth", "eco_score", "eco_width"):
            out[k][sel] = obj[k][p, v]
        has = out["eco_angle"][sel] < NUM_ANGLES
        out["eco_angle"][sel[has]] = (out["eco_angle"][sel[has]] + shift[t[has]]) % NUM_ANGLES
    return out


def lattice_collision(sample: dict, seed_xyz: np.ndarray, view_idx: np.ndarray, labels: dict) -> dict:
    """``labels`` (from :func:`_seed_labels`) with their collision masks and ECO targets recomputed for
    the grasps the network expresses: seed ``seed_xyz`` (camera, m), template view ``view_idx``, angle bin
    k, each label depth; the width of the label cell. Only cells with a label grasp are tested."""
    from grasp_bench.simgraspnet.scenes import economic_labels, grasp_collision

    geo = sample["scene"].geometry(sample["dataset_config"])
    out = dict(labels)
    # As in the dataset's masks, a cell without a label grasp is not a collision; a seed without a label
    # point keeps _seed_labels' all-masked default.
    coll = np.broadcast_to(~labels["valid"][:, None, None], labels["collision"].shape).copy()
    seeds, angles = np.nonzero(labels["valid"][:, None] & (labels["mu"] > 0).any(axis=2))
    if len(seeds):
        T_wc = np.asarray(sample["T_world_camera"], dtype=np.float64)
        R_world = np.einsum("ij,njk->nik", T_wc[:3, :3],
                            approach_to_rotation(-_VIEWS[view_idx[seeds]], angles * np.pi / NUM_ANGLES))
        centres = transform_points(T_wc, seed_xyz[seeds])
        widths = labels["width"][seeds, angles].max(axis=1)
        owner = labels["owner"][seeds]
        for i in np.unique(owner[owner >= 0]):
            sel = owner == i
            coll[seeds[sel], angles[sel]] = grasp_collision(centres[sel], R_world[sel], widths[sel], geo["surface"],
                                                            geo["model"], obj=geo["objects"][i])
    out["collision"] = coll
    eco = economic_labels(labels["mu"][:, None], labels["width"][:, None], coll[:, None])
    for k in ("eco_angle", "eco_depth", "eco_score", "eco_width"):
        out[k] = np.where(labels["valid"], eco[k][:, 0], labels[k] if k != "eco_score" else 0.0).astype(labels[k].dtype)
    return out


# ---------------------------------------------------------------------------------------------------
# Forward and losses
# ---------------------------------------------------------------------------------------------------
@contextlib.contextmanager
def _spconv_cpu_backward():
    """spconv 2.3.8's ``indice_conv_backward`` (spconv/pytorch/ops.py) asks for the current CUDA stream
    even for CPU tensors, which raises on a CPU-only torch. The stream handle is unused by the CPU
    kernels, so while training on a machine without CUDA it is replaced by 0 (the default stream)."""
    import spconv.pytorch.ops as sp_ops

    if torch.cuda.is_available():
        yield
        return
    original = sp_ops.get_current_stream
    sp_ops.get_current_stream = lambda: 0
    try:
        yield
    finally:
        sp_ops.get_current_stream = original


def _backbone(model, features: torch.Tensor, voxels) -> torch.Tensor:
    return model.backbone(features, voxels)


def training_loss(model, sample: dict, config: TrainConfig, generator: torch.Generator) -> tuple[torch.Tensor, dict]:
    """Total loss and its parts (floats) for one view; the model must be in train mode."""
    dev = torch.device(config.device)
    points_np = sample["points"]
    voxels = voxelize(points_np, 0.005)
    points = torch.from_numpy(points_np).to(dev)
    feats = _backbone(model, torch.ones(len(voxels.indices), 3, device=dev), voxels)
    feats = feats[torch.from_numpy(voxels.inverse).to(dev)].T.unsqueeze(0)  # 1 x 512 x N
    g = model.graspable(feats)[0]
    obj_label = torch.from_numpy(sample["objectness"]).to(dev)
    gr_label = torch.from_numpy(sample["graspness"]).to(dev)
    losses = {"objectness": F.cross_entropy(g[:2].T, obj_label)}
    objm = obj_label > 0
    losses["graspness"] = F.smooth_l1_loss(g[2][objm], gr_label[objm]) if objm.any() else g[2].sum() * 0

    with torch.no_grad():
        mask = (torch.argmax(g[:2], dim=0) == 1) & (g[2] > GRASPNESS_THRESHOLD)
        if int(mask.sum()) < max(1, config.num_seeds // 4):
            mask = objm & (gr_label > GRASPNESS_THRESHOLD)
        if not mask.any():
            mask = objm if objm.any() else torch.ones_like(objm)
    cand = torch.nonzero(mask, as_tuple=True)[0]
    pick = cand[furthest_point_sample(points[cand].cpu(), config.num_seeds).to(dev)]
    seed_xyz = points[pick]
    seed_feat = feats[0][:, pick]
    res, view_score = getattr(model, model.view_attr)(seed_feat.unsqueeze(0))
    vs = view_score[0].T.detach()  # M x 300
    vs = (vs - vs.min(dim=1, keepdim=True).values) / (vs.max(dim=1, keepdim=True).values - vs.min(dim=1, keepdim=True).values + 1e-8)
    # The generator lives on the CPU (its state is saved for --resume), so the draw happens there.
    view_idx = torch.multinomial((vs + 1e-8).cpu(), 1, generator=generator).squeeze(1).to(dev)
    seed_np = seed_xyz.detach().cpu().double().numpy()
    labels = _seed_labels(sample, seed_np, view_idx.cpu().numpy())
    if config.view_sampling in ("label", "mixed"):
        lv = torch.from_numpy(labels["view"])
        has = (lv.max(dim=1).values > 0) & torch.from_numpy(labels["valid"])
        if config.view_sampling == "mixed":
            has &= torch.rand(len(has), generator=generator) < MIXED_LABEL_SHARE
        if has.any():
            drawn = torch.multinomial(lv[has], 1, generator=generator).squeeze(1)
            view_idx = view_idx.cpu().clone()
            view_idx[has] = drawn
            view_idx = view_idx.to(dev)
            labels = _seed_labels(sample, seed_np, view_idx.cpu().numpy())
    if config.lattice_masks:
        labels = lattice_collision(sample, seed_np, view_idx.cpu().numpy(), labels)
    label_view = torch.from_numpy(labels["view"]).to(dev)
    if config.view_loss == "softmax":
        taught = (label_view.max(dim=1).values > 0) & torch.from_numpy(labels["valid"]).to(dev)
        if taught.any():
            target = label_view[taught] / label_view[taught].sum(dim=1, keepdim=True)
            losses["view"] = -(target * F.log_softmax(view_score[0].T[taught], dim=1)).sum(dim=1).mean()
        else:
            losses["view"] = view_score.sum() * 0
    else:
        losses["view"] = F.smooth_l1_loss(view_score[0].T, label_view)
    view_weight = 100 if config.view_loss == "regression" else 1
    template = model.template_views.to(dev)
    vp_rot = viewpoint_to_matrix(-template[view_idx], torch.zeros(len(view_idx), device=dev))
    head = model._grasp_features(seed_xyz, seed_feat + res[0], vp_rot)
    valid = torch.from_numpy(labels["valid"]).to(dev)
    if model.family == "gsnet":
        mu = torch.from_numpy(labels["mu"]).to(dev)
        width = torch.from_numpy(labels["width"]).to(dev)
        pos = (mu > 0) & (width <= 0.1) & ~torch.from_numpy(labels["collision"]).to(dev) & valid[:, None, None]
        score = torch.zeros_like(mu)
        if pos.any():  # GSNet match_grasp_view_and_label: log(u_max / u) / log(u_max / u_min)
            u_max, u_min = mu[pos].max(), mu[pos].min()
            score[pos] = torch.log(u_max / mu[pos]) / (torch.log(u_max / u_min) + 1e-6)
        pred_s = head["score"].permute(2, 0, 1)  # M x A x D
        pred_w = head["width"].permute(2, 0, 1)
        if config.balanced_score and pos.any() and (~pos).any():
            losses["score"] = 0.5 * (F.smooth_l1_loss(pred_s[pos], score[pos]) + F.smooth_l1_loss(pred_s[~pos], score[~pos]))
        else:
            losses["score"] = F.smooth_l1_loss(pred_s, score)
        wm = score > 0
        losses["width"] = F.smooth_l1_loss(pred_w[wm], width[wm] * 10) if wm.any() else pred_w.sum() * 0
        weights = {"objectness": 1, "graspness": 10, "view": view_weight, "score": 15, "width": 10}
    else:
        angle = torch.from_numpy(labels["eco_angle"].astype(np.int64)).to(dev)
        depth = torch.from_numpy(labels["eco_depth"].astype(np.int64)).to(dev)
        s = torch.from_numpy(labels["eco_score"].astype(np.float32)).to(dev)
        w = torch.from_numpy(labels["eco_width"].astype(np.float32)).to(dev)
        s_cls = torch.clamp(torch.floor(s * 10 / 2), 0, ECO_NUM_SCORE_CLASSES - 1).long()
        zero = head["angle"].sum() * 0
        # The "no grasp" classes (angle 12, depth 4) are never targets (ECO: only views with a stored grasp
        # supervise angle and depth); training on them teaches the head to predict "none" everywhere, which
        # decodes to a 5 cm deep grasp. A seed whose view has no grasp still supervises the score (class 0).
        has = valid & (angle < NUM_ANGLES)
        scored = valid | (obj_label[pick] == 0) if config.table_negatives else valid  # table seeds: class 0
        if scored.any():
            losses["angle"] = F.cross_entropy(head["angle"].T[has], angle[has]) if has.any() else zero
            losses["depth"] = F.cross_entropy(head["depth"].T[has], depth[has]) if has.any() else zero
            losses["score"] = F.cross_entropy(head["score"].T[scored], s_cls[scored])
            wm = valid & (s > 0)
            losses["width"] = F.smooth_l1_loss(head["width"][0][wm], w[wm] * 10) if wm.any() else zero
        else:
            losses.update(angle=zero, depth=zero, score=zero, width=zero)
        weights = {"objectness": 1, "graspness": 10, "view": view_weight, "angle": 1, "depth": 1, "score": 1, "width": 10}
    total = sum(weights[k] * v for k, v in losses.items())
    parts = {k: float(v.detach()) for k, v in losses.items()}
    parts["labelled_seeds"] = float(valid.float().mean())
    return total, parts


# ---------------------------------------------------------------------------------------------------
# Loop
# ---------------------------------------------------------------------------------------------------
def _state_path(ckpt: Path) -> Path:
    return ckpt.with_name(ckpt.name + ".train_state.pt")


def log_path(ckpt: Path) -> Path:
    """Where the loss rows of a run go (JSONL beside the checkpoint)."""
    return ckpt.with_name(ckpt.name + ".losses.jsonl")


def epoch_checkpoint_path(ckpt: Path, step: int) -> Path:
    """Where ``keep_epochs`` keeps the checkpoint of the epoch that ended at optimiser step ``step``:
    ``finegrasp.safetensors`` -> ``finegrasp.step412.safetensors`` (the suffix still names the format)."""
    ckpt = Path(ckpt)
    return ckpt.with_name(f"{ckpt.stem}.step{step}{ckpt.suffix}")


def train(data: Path | str, out: Path | str, config: TrainConfig, resume: bool = False, progress: bool = False,
          max_steps: int | None = None, max_minutes: float | None = None, processes: int = 1,
          keep_epochs: bool = False, save_every: int | None = None) -> dict:
    """Train and write ``out`` (official key layout, via ``save_checkpoint``) after every epoch, and every
    ``save_every`` optimiser steps within one, the training state beside it (``out.train_state.pt``: weights,
    optimiser, schedule, random generators, the epoch's view order and position) and one JSON row per step
    to ``out.losses.jsonl``; ``keep_epochs`` also keeps a copy of each completed epoch's checkpoint
    (``epoch_checkpoint_path``). ``resume`` continues from the state at the very batch it reached, so a run
    stopped or killed and resumed takes the same steps, bit for bit, as one that never stopped (the steps a
    kill cut off after the last save are trained again). ``max_steps`` (optimiser steps) and ``max_minutes``
    (wall clock of this call) stop early and save; the schedule stays the one ``config`` sets. Returns a
    summary dict.

    ``processes`` > 1 trains one model data-parallel over that many CPU processes (torch.distributed,
    gloo): each computes the losses of its share of every batch single-threaded (spconv on CPU is only
    correct with one thread), the gradients are summed across processes, and every process takes the same
    optimiser step, so the weights stay identical. The batch and the schedule do not change with it."""
    if not (isinstance(processes, int) and processes >= 1):
        raise ConfigError(f"processes must be an int >= 1, got {processes!r}")
    if save_every is not None and not (isinstance(save_every, int) and save_every >= 1):
        raise ConfigError(f"save_every must be an int >= 1 (optimiser steps) or None, got {save_every!r}")
    if processes == 1:
        return _train_rank(0, 1, None, data, out, config, resume, progress, max_steps, max_minutes, keep_epochs,
                           save_every)
    import tempfile

    import torch.multiprocessing as mp

    with tempfile.TemporaryDirectory() as tmp:
        # The processes meet through a file store in a fresh folder, not a TCP port picked here and bound
        # later by rank 0: under load another process could take that port in between, and rank 1 then
        # aborted in the gloo start-up (an intermittent CI failure).
        rendezvous = f"file://{Path(tmp) / 'rendezvous'}"
        summary_file = Path(tmp) / "summary.json"
        mp.spawn(_train_worker, nprocs=processes, join=True,
                 args=(processes, rendezvous, str(summary_file), data, out, config, resume, progress, max_steps,
                       max_minutes, keep_epochs, save_every))
        return json.loads(summary_file.read_text())


def _train_worker(rank: int, world: int, rendezvous: str, summary_file: str, *args) -> None:
    import torch.distributed as dist

    dist.init_process_group("gloo", init_method=rendezvous, rank=rank, world_size=world)
    try:
        summary = _train_rank(rank, world, dist, *args)
        if rank == 0:
            Path(summary_file).write_text(json.dumps(summary))
    finally:
        dist.destroy_process_group()


def _train_rank(rank: int, world: int, dist, data, out, config: TrainConfig, resume: bool, progress: bool,
                max_steps: int | None, max_minutes: float | None, keep_epochs: bool = False,
                save_every: int | None = None) -> dict:
    """The training loop of one process (``dist`` is torch.distributed when ``world`` > 1, else None)."""
    from tqdm import tqdm

    from grasp_bench.policies.neural.checkpoint import load_model
    from grasp_bench.policies.neural.models import build_model

    cfg = config.resolved()
    out = Path(out)
    dataset = SimGraspNetDataset(data)
    torch.manual_seed(cfg.seed)  # the same initial weights in every process
    start_epoch, step = 0, 0
    if resume:
        state_file = _state_path(out)
        if not state_file.exists():
            raise ConfigError(f"--resume needs {state_file} (written beside --out every save); train without "
                              f"--resume first")
        state = torch.load(state_file, weights_only=True)
        if int(state.get("processes", 1)) != world:
            raise ConfigError(f"{state_file} was written by a run on {state.get('processes', 1)} process(es); "
                              f"resume it with --processes {state.get('processes', 1)}")
        if "model" in state:  # the weights of the state's own step (a kill between two writes cannot mix steps)
            model = build_model(cfg.model)
            model.load_state_dict(state["model"], strict=True)
        else:  # a state from before the weights were kept in it: they are the checkpoint's
            if not out.exists():
                raise ConfigError(f"{state_file} predates the weights kept in the state: --resume needs {out} too")
            model = load_model(out, family=cfg.model)
    else:
        model, state = build_model(cfg.model), None
    model.to(cfg.device).train()
    opt = torch.optim.Adam(model.parameters(), lr=cfg.lr, weight_decay=cfg.weight_decay)
    steps_per_epoch = math.ceil(len(dataset) / cfg.batch_size)
    total_steps = cfg.steps if cfg.steps is not None else cfg.epochs * steps_per_epoch
    horizon = total_steps / steps_per_epoch  # epochs (fractional) the schedule spans
    sched = torch.optim.lr_scheduler.LambdaLR(
        opt, lambda s: lr_factor(cfg.schedule, s / steps_per_epoch, horizon))
    # One process: one generator for the view order and the point sampling (as before multi-process
    # training existed). Several: the order generator is shared (same seed), each process samples its own.
    rng = np.random.default_rng(cfg.seed)
    sample_rng = rng if world == 1 else np.random.default_rng([cfg.seed, rank + 1])
    gen = torch.Generator().manual_seed(cfg.seed + rank)
    if state is not None:
        opt.load_state_dict(state["optimizer"])
        sched.load_state_dict(state["scheduler"])
        start_epoch, step = int(state["epoch"]), int(state["step"])
        rng.bit_generator.state = state["numpy_rng"]
        gen.set_state(state["torch_rng"][rank] if world > 1 else state["torch_rng"])
        if world > 1:
            sample_rng.bit_generator.state = state["sample_rngs"][rank]
        # torch's global generator drives dropout (FineGrasp's and EconomicGrasp's attention modules); without
        # its state a resumed run of either draws other dropout masks than the run that never stopped.
        if state.get("global_torch_rng") is not None:
            torch.set_rng_state(state["global_torch_rng"][rank] if world > 1 else state["global_torch_rng"])
        else:
            log.warning("%s predates the saved dropout generator: a model with dropout (FineGrasp, EconomicGrasp) resumes "
                        "with other dropout masks than an uninterrupted run would draw", state_file)
    # Where an unfinished epoch stands: its view order and the next batch. None: the next epoch draws its own.
    position = None
    if state is not None and state.get("order") is not None:
        position = (state["order"].numpy(), int(state["batch"]))
    log_file = log_path(out)
    if rank == 0:
        log_file.parent.mkdir(parents=True, exist_ok=True)
        if resume and log_file.exists():
            _truncate_log(log_file, step)
    mode = "a" if resume else "w"
    t0, n_steps, last, stopped = time.perf_counter(), 0, {}, False
    threads = torch.get_num_threads()
    params = [p for p in model.parameters() if p.requires_grad]
    with open(log_file, mode) if rank == 0 else contextlib.nullcontext() as fh:
        num_epochs = math.ceil(horizon)
        for epoch in range(start_epoch, num_epochs):
            if step >= total_steps:
                break
            if position is not None:
                (order, first), position = position, None
            else:
                order, first = rng.permutation(len(dataset)), 0
            n_batches = min(steps_per_epoch, first + total_steps - step)
            bar = tqdm(range(first, n_batches), desc=f"epoch {epoch + 1}/{num_epochs}", initial=first,
                       total=n_batches, disable=not progress or rank > 0)
            stopped = False
            b = first - 1
            for b in bar:
                opt.zero_grad(set_to_none=True)
                batch = order[b * cfg.batch_size:(b + 1) * cfg.batch_size]
                parts_sum = _batch_gradients(model, dataset, batch[rank::world], len(batch), cfg, sample_rng, gen)
                if world > 1:
                    _sum_across_processes(dist, params, parts_sum)
                agg = dict(parts_sum)
                total_v = agg.pop("loss")
                if cfg.grad_clip:
                    torch.nn.utils.clip_grad_norm_(model.parameters(), cfg.grad_clip)
                lr = opt.param_groups[0]["lr"]
                opt.step()
                sched.step()
                step += 1
                n_steps += 1
                # wall_s: seconds since this process started (or resumed) the run, for step-time figures
                last = {"epoch": epoch, "step": step, "lr": lr, "loss": total_v, **agg,
                        "wall_s": round(time.perf_counter() - t0, 3)}
                if rank == 0:
                    fh.write(json.dumps(last) + "\n")
                    fh.flush()
                bar.set_postfix(loss=f"{total_v:.3f}")
                stop = (max_steps is not None and n_steps >= max_steps) or (
                    max_minutes is not None and time.perf_counter() - t0 >= 60.0 * max_minutes)
                if world > 1:  # every process must stop at the same step: rank 0's clock decides
                    flag = torch.tensor([1.0 if stop else 0.0])
                    dist.broadcast(flag, src=0)
                    stop = bool(flag.item())
                if stop:
                    stopped = True
                    break
                if save_every is not None and step % save_every == 0 and b < n_batches - 1:
                    _save_training_state(model, opt, sched, rng, sample_rng, gen, world, dist, rank, out, cfg,
                                         dataset, epoch=epoch, step=step, order=order, next_batch=b + 1)
            # An epoch cut short (max_steps, max_minutes) keeps its view order and position in the state, so
            # --resume goes on with its next batch; the run still ends after cfg.steps steps.
            finished = b == n_batches - 1
            _save_training_state(model, opt, sched, rng, sample_rng, gen, world, dist, rank, out, cfg, dataset,
                                 epoch=epoch + 1 if finished else epoch, step=step,
                                 order=None if finished else order, next_batch=None if finished else b + 1)
            if rank == 0 and keep_epochs and finished:
                shutil.copyfile(out, epoch_checkpoint_path(out, step))
            if stopped:
                break
    torch.set_num_threads(threads)
    elapsed = time.perf_counter() - t0
    return {"steps": n_steps, "total_steps": step, "stopped_early": stopped, "seconds": elapsed,
            "processes": world, "iterations_per_s": n_steps * cfg.batch_size / elapsed if elapsed else 0.0,
            "last": last, "checkpoint": str(out), "log": str(log_file)}


def _save_training_state(model, opt, sched, rng, sample_rng, gen, world: int, dist, rank: int, out: Path,
                         cfg: TrainConfig, dataset, *, epoch: int, step: int, order, next_batch) -> None:
    """Write the checkpoint ``out`` and the state a resume needs (every process gathers its generators to
    rank 0, which writes). ``epoch`` is the one to run next; ``order`` and ``next_batch`` (None at an epoch's
    end) say where in it. Each file is written whole to a temporary name and then renamed over the old one, so
    a kill mid-write leaves the previous file, never a torn one."""
    from grasp_bench.policies.neural.checkpoint import save_checkpoint

    torch_states, sample_states, global_states = gen.get_state(), None, torch.get_rng_state()
    if world > 1:
        gathered: list = [None] * world
        dist.all_gather_object(gathered, (gen.get_state(), sample_rng.bit_generator.state, torch.get_rng_state()))
        torch_states = [g[0] for g in gathered]
        sample_states = [g[1] for g in gathered]
        global_states = [g[2] for g in gathered]
    if rank != 0:
        return
    state = {"model": model.state_dict(), "optimizer": opt.state_dict(), "scheduler": sched.state_dict(),
             "epoch": epoch, "step": step, "numpy_rng": rng.bit_generator.state, "torch_rng": torch_states,
             "sample_rngs": sample_states, "global_torch_rng": global_states, "processes": world,
             "config": asdict(cfg),
             "order": None if order is None else torch.from_numpy(np.asarray(order, dtype=np.int64)),
             "batch": next_batch}
    state_file = _state_path(out)
    partial = state_file.with_name(state_file.name + ".partial")
    torch.save(state, partial)
    partial.replace(state_file)
    partial = out.with_name(out.stem + ".partial" + out.suffix)  # the suffix picks save_checkpoint's format
    save_checkpoint(model, partial, epoch=epoch, family=cfg.model, step=step, graspness=cfg.graspness,
                    num_points=cfg.num_points, batch_size=cfg.batch_size, data=str(dataset.root))
    partial.replace(out)


def _truncate_log(log_file: Path, step: int) -> None:
    """Drop the log rows past ``step``, the step of the state a run resumes from: a run killed mid-epoch
    (out of memory, a power cut) logged steps its saved state never reached, and they are trained again."""
    lines = [line for line in log_file.read_text().splitlines() if line.strip()]
    kept = [line for line in lines if json.loads(line)["step"] <= step]
    if len(kept) < len(lines):
        tmp = log_file.with_name(log_file.name + ".tmp")
        tmp.write_text("".join(line + "\n" for line in kept))
        tmp.replace(log_file)
        log.info("%s: dropped %d rows past the resumed step %d", log_file, len(lines) - len(kept), step)


def _batch_gradients(model, dataset, items, batch_len: int, cfg: TrainConfig, rng, gen) -> dict:
    """Backpropagate the losses of ``items`` (a share of a batch of ``batch_len`` views), each divided by
    ``batch_len`` so that the shares of all processes sum to the batch mean; returns the summed parts."""
    agg: dict = {"loss": 0.0}
    for i in items:
        sample = dataset.sample(int(i), cfg.num_points, cfg.graspness, rng)
        with _spconv_cpu_backward(), torch_threads(1) if cfg.device == "cpu" else contextlib.nullcontext():
            loss, parts = training_loss(model, sample, cfg, gen)
            (loss / batch_len).backward()
        agg["loss"] += float(loss.detach()) / batch_len
        for k, v in parts.items():
            agg[k] = agg.get(k, 0.0) + v / batch_len
    return agg


def _sum_across_processes(dist, params, parts: dict) -> None:
    """Sum gradients and logged loss parts over all processes, in place."""
    flat = torch.cat([(p.grad if p.grad is not None else torch.zeros_like(p)).reshape(-1) for p in params])
    dist.all_reduce(flat)
    offset = 0
    for p in params:
        n = p.numel()
        p.grad = flat[offset:offset + n].view_as(p).clone()
        offset += n
    # A process whose share of the batch was empty logged no parts: agree on the union of the names.
    names: list = [None] * dist.get_world_size()
    dist.all_gather_object(names, sorted(parts))
    keys = sorted(set().union(*names))
    vals = torch.tensor([parts.get(k, 0.0) for k in keys], dtype=torch.float64)
    dist.all_reduce(vals)
    parts.update({k: float(v) for k, v in zip(keys, vals)})
