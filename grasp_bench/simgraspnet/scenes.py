"""SimGraspNet scenes: clutter piles rendered from many views, with GraspNet-style labels per scene and view.

Layout of a dataset folder (``grasp-bench dataset make``)::

    dataset.json                      the config, the object set and the scene list
    labels/{object}_{key}.npz         dense per-object labels (labels.py), shared by all scenes
    scenes/scene_0000/scene.npz       per scene: object names/poses, collision masks, view graspness,
                                      point graspness and the economic labels of every object
    scenes/scene_0000/views/0000.npz  per view: camera-frame cloud, segmentation, both graspness labels

Per scene (GSNet ``generate_graspness.py``, ECO ``generate_economic.py``, research/grasp_models.md §4, §5b):

* ``collision_{i}``: the label grasps of object i against the whole settled scene (every object's
  surface sample, graspnetAPI's model-free regions) and the table (z = 0, tested exactly on the gripper's
  box corners). Evaluated where the object's label score is positive; False elsewhere.
* ``point_graspness_{i}``: count(0 < mu <= 0.8 and no collision) / (300 x 12 x 4) per label point.
* ``view_graspness_{i}``: count(0 < mu <= 0.6 and no collision) / 48 per point and view, min-max over views.
* economic labels (best grasp per point and view, max over depth then angle, score 1.1 - mu):
  ``eco_angle_{i}`` (0-11; 12 = none), ``eco_depth_{i}`` (0-3; 4 = none), ``eco_score_{i}``,
  ``eco_width_{i}`` (0.1 where none) and ``eco_point_mask_{i}`` (a grasp with 0 < mu <= 0.4 exists).

Per view: ``points`` (camera frame, the workspace crop incl. the table around the pile), ``segmentation``
(0 table, 1 + scene index for objects), ``graspness_scene`` (GSNet: each point takes its nearest label
point's graspness, min-max over the scene) and ``graspness_instance`` (FineGrasp eq. 1-2, our
reconstruction: min-max within each object's points first, then over the scene), ``T_world_camera``.
"""

from __future__ import annotations

import json
import logging
import math
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np
import torch
import trimesh
from scipy.spatial import cKDTree

from grasp_bench.errors import ConfigError
from grasp_bench.pointcloud import GRASPNET_GRIPPER, WorkspaceBox, depth_to_points, transform_points
from grasp_bench.simgraspnet.labels import (
    DEPTHS_M, NUM_ANGLES, LabelConfig, ObjectLabels, collision_points, grasp_rotations,
    gripper_collision, load_or_compute_labels,
)

__all__ = [
    "SceneDataConfig", "camera_poses", "economic_labels", "graspness_labels", "make_dataset", "normalize_instance",
    "normalize_scene", "scene_collision", "view_graspness",
]

log = logging.getLogger(__name__)

GRASPNESS_MAX_MU = 0.8  # GSNet generate_graspness.py
VIEW_GRASPNESS_MAX_MU = 0.6  # GSNet / ECO view graspness
ECO_POINT_MAX_MU = 0.4  # ECO generate_economic.py point filter


@dataclass(frozen=True)
class SceneDataConfig:
    """How a SimGraspNet dataset is generated (defaults in one place; units in each line)."""

    num_scenes: int = 1
    """Scenes to generate (seeds first_seed, first_seed + 1, ...)."""
    num_views: int = 256
    """Camera poses per scene on the quarter sphere (GraspNet-1B: 256)."""
    first_seed: int = 0
    """Seed of scene 0 (pile composition, drop poses and sensor noise)."""
    object_set: str = "delicate"
    """Object set name or folder."""
    objects_per_scene: int = 5
    """Objects dropped per pile."""
    noise_tier: str = "fast"
    """Depth noise tier of the D435 model (``ideal`` or ``fast``)."""
    camera_preset: str = "d435_848x480"
    """Sensor preset."""
    distance_m: float = 0.5
    """Camera distance from the workspace centre, metres."""
    elevation_deg: tuple[float, float] = (35.0, 85.0)
    """Elevation range of the quarter sphere, degrees above horizontal (90 is excluded by the tripod's look-at)."""
    azimuth_deg: tuple[float, float] = (-90.0, 90.0)
    """Azimuth range about the world z axis, degrees (0: the far side of the table from the robot)."""
    collision_voxel_m: float = 0.004
    """Spacing of the scene's object surface points in the scene collision test, metres."""
    labels: LabelConfig = field(default_factory=LabelConfig)
    """Per-object dense label parameters."""

    def __post_init__(self) -> None:
        for name in ("num_scenes", "num_views", "objects_per_scene"):
            v = getattr(self, name)
            if not (isinstance(v, int) and v >= 1):
                raise ConfigError(f"SceneDataConfig.{name} must be an int >= 1, got {v!r}")

    def to_dict(self) -> dict:
        return asdict(self)


def camera_poses(config: SceneDataConfig):
    """``num_views`` tripods on the quarter sphere: equal-area elevation steps, golden-ratio azimuths."""
    from grasp_bench.sensors.mount import TripodMount

    phi = (math.sqrt(5.0) - 1.0) / 2.0
    s0, s1 = (math.sin(math.radians(e)) for e in config.elevation_deg)
    a0, a1 = config.azimuth_deg
    mounts = []
    for i in range(config.num_views):
        el = math.degrees(math.asin(s0 + (i + 0.5) / config.num_views * (s1 - s0)))
        az = a0 + (a1 - a0) * ((i * phi) % 1.0)
        mounts.append(TripodMount.looking_at((0.5, 0.0, 0.0), config.distance_m, el, az))
    return mounts


# ---------------------------------------------------------------------------------------------------
# Per-scene labels
# ---------------------------------------------------------------------------------------------------
def _table_collision(centers: np.ndarray, rotations: np.ndarray, widths: np.ndarray, approach_dist_m: float,
                     geometry=GRASPNET_GRIPPER) -> np.ndarray:
    """N x D: does the gripper's box (plate, approach box and fingers) reach below the table top z = 0?"""
    L, fw, h = geometry.finger_length_m, geometry.finger_width_m, geometry.height_m
    out = np.zeros((len(centers), len(DEPTHS_M)), dtype=bool)
    hy = widths / 2 + fw
    for j, d in enumerate(DEPTHS_M):
        lo = np.stack([np.full_like(hy, d - L - fw - approach_dist_m), -hy, np.full_like(hy, -h / 2)], axis=1)
        hi = np.stack([np.full_like(hy, d), hy, np.full_like(hy, h / 2)], axis=1)
        rz = rotations[:, 2, :]  # world z row of R
        min_z = centers[:, 2] + np.minimum(rz * lo, rz * hi).sum(axis=1)
        out[:, j] = min_z < 0.0
    return out


def scene_collision(labels: ObjectLabels, T_world_object: np.ndarray, scene_points_world: np.ndarray,
                    approach_dist_m: float = 0.05, clearance_m: float = 0.005) -> np.ndarray:
    """Np x 300 x 12 x 4 bool: which of the object's positive label grasps hit the scene or the table."""
    np_, v, a, d = labels.scores.shape
    R = grasp_rotations().reshape(-1, 3, 3)
    pos = labels.scores.reshape(np_, v * a, d) > 0
    cand_p, cand_va = np.nonzero(pos.any(axis=2))
    out = np.zeros((np_, v * a, d), dtype=bool)
    if len(cand_p) == 0:
        return out.reshape(labels.scores.shape)
    Rw = T_world_object[:3, :3] @ R[cand_va]
    cw = transform_points(T_world_object, labels.points.astype(np.float64))[cand_p]
    # Width of the grasp at the first positive depth (the width does not depend on the depth).
    w = labels.widths.reshape(np_, v * a, d)[cand_p, cand_va].max(axis=1) + 2 * clearance_m
    coll = _table_collision(cw, Rw, w, approach_dist_m)
    reach = 0.2  # beyond the gripper's farthest extent from its centre (~0.15 m)
    centre = cw.mean(axis=0)
    radius = float(np.linalg.norm(cw - centre, axis=1).max()) + reach
    near = scene_points_world[np.linalg.norm(scene_points_world - centre, axis=1) < radius]
    # Grasps that hit the table at every depth (about half: those approaching from below) are already
    # settled; only the rest go through the far costlier point test.
    todo = ~coll.all(axis=1)
    coll[todo] |= gripper_collision(torch.from_numpy(near), torch.from_numpy(cw[todo]), torch.from_numpy(Rw[todo]),
                                    torch.from_numpy(w[todo]), approach_dist_m=approach_dist_m).numpy()
    out[cand_p, cand_va] = coll
    return out.reshape(labels.scores.shape)


def _valid(scores: np.ndarray, collision: np.ndarray, max_mu: float) -> np.ndarray:
    return (scores > 0) & (scores <= max_mu + 1e-6) & ~collision


def point_graspness(scores: np.ndarray, collision: np.ndarray) -> np.ndarray:
    """GSNet: fraction of the 300 x 12 x 4 grasps of each point with 0 < mu <= 0.8 and no collision."""
    v = _valid(scores, collision, GRASPNESS_MAX_MU)
    return v.reshape(len(v), -1).mean(axis=1).astype(np.float32)


def view_graspness(scores: np.ndarray, collision: np.ndarray) -> np.ndarray:
    """GSNet/ECO: count(0 < mu <= 0.6, no collision) / 48 per point and view, min-max over views (eps 1e-5)."""
    v = _valid(scores, collision, VIEW_GRASPNESS_MAX_MU)
    g = v.reshape(v.shape[0], v.shape[1], -1).mean(axis=2)
    lo, hi = g.min(axis=1, keepdims=True), g.max(axis=1, keepdims=True)
    return ((g - lo) / (hi - lo + 1e-5)).astype(np.float32)


def economic_labels(scores: np.ndarray, widths: np.ndarray, collision: np.ndarray, max_width_m: float = 0.1) -> dict:
    """ECO ``generate_economic.py``: the best grasp per (point, view), score 1.1 - mu (0 if none)."""
    s = np.where((scores > 0) & (widths <= max_width_m) & ~collision, 1.1 - scores, 0.0)  # Np V A D
    best_d = s.argmax(axis=3)  # max over depth first ...
    s_a = np.take_along_axis(s, best_d[..., None], axis=3)[..., 0]
    best_a = s_a.argmax(axis=2)  # ... then over angle
    score = np.take_along_axis(s_a, best_a[..., None], axis=2)[..., 0]
    depth = np.take_along_axis(best_d, best_a[..., None], axis=2)[..., 0]
    width = np.take_along_axis(np.take_along_axis(widths, best_d[..., None], axis=3)[..., 0], best_a[..., None], axis=2)[..., 0]
    none = score <= 0
    return {
        "eco_angle": np.where(none, NUM_ANGLES, best_a).astype(np.uint8),
        "eco_depth": np.where(none, len(DEPTHS_M), depth).astype(np.uint8),
        "eco_score": score.astype(np.float32),
        "eco_width": np.where(none, max_width_m, width).astype(np.float32),
        "eco_point_mask": _valid(scores, collision, ECO_POINT_MAX_MU).reshape(len(scores), -1).any(axis=1),
    }


# ---------------------------------------------------------------------------------------------------
# Graspness normalisation
# ---------------------------------------------------------------------------------------------------
def normalize_scene(raw: np.ndarray) -> np.ndarray:
    """GSNet: min-max over every point of the scene cloud."""
    lo, hi = float(raw.min(initial=0.0)), float(raw.max(initial=0.0))
    return ((raw - lo) / (hi - lo) if hi > lo else np.zeros_like(raw)).astype(np.float32)


def normalize_instance(raw: np.ndarray, segmentation: np.ndarray) -> np.ndarray:
    """FineGrasp instance-level graspness (eq. 1-2; our reconstruction, research/grasp_models.md §6): each
    object's points are min-max normalised among themselves (an object whose points all share one positive
    value gets 1), the rest of the cloud keeps its scene-normalised value, then min-max over the scene.
    Every object with a valid grasp on a visible point therefore peaks at exactly 1."""
    out = normalize_scene(raw).astype(np.float64)
    for obj in np.unique(segmentation[segmentation > 0]):
        m = segmentation == obj
        g = raw[m]
        lo, hi = float(g.min()), float(g.max())
        out[m] = (g - lo) / (hi - lo) if hi > lo else (1.0 if hi > 0 else 0.0)
    return normalize_scene(out)


def graspness_labels(points_camera: np.ndarray, segmentation: np.ndarray, label_points_camera: np.ndarray,
                     label_graspness: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(scene-level, instance-level) point graspness: each point takes its nearest label point's value (GSNet 1-NN)."""
    if len(label_points_camera) == 0:
        z = np.zeros(len(points_camera), np.float32)
        return z, z.copy()
    _, nn = cKDTree(label_points_camera).query(points_camera, k=1)
    raw = label_graspness[nn].astype(np.float64)
    return normalize_scene(raw), normalize_instance(raw, segmentation)


# ---------------------------------------------------------------------------------------------------
# Dataset generation
# ---------------------------------------------------------------------------------------------------
def _mesh(spec) -> trimesh.Trimesh:
    return trimesh.load(str(spec.visual_mesh), force="mesh", process=False)


def make_scene(out: Path, scene_index: int, config: SceneDataConfig, label_dir: Path, progress: bool = False,
               timings: dict | None = None) -> Path:
    """Settle, label and render one scene into ``out/scenes/scene_XXXX``; returns that folder.

    ``scene.json`` is written last, so a folder that has it is complete. When ``timings`` is a dict it
    receives the wall-clock seconds of each stage: ``settle_s``, ``labels_s``, ``collision_s`` (scene
    collision masks and the per-scene labels) and ``views_s`` (a list, one entry per rendered view)."""
    from tqdm import tqdm

    from grasp_bench.scene.clutter import random_pile_spec, settle_scene
    from grasp_bench.scene.object_set import load_object_set
    from grasp_bench.sensors.camera import D435Camera
    from grasp_bench.sim.pybullet_world import PyBulletWorld, populate

    clock = {} if timings is None else timings
    t0 = time.perf_counter()
    seed = config.first_seed + scene_index
    object_set = load_object_set(config.object_set)
    spec = random_pile_spec(config.object_set, config.objects_per_scene, seed, name=f"simgraspnet-{seed}")
    settled = settle_scene(spec, object_set=object_set)
    folder = Path(out) / "scenes" / f"scene_{scene_index:04d}"
    (folder / "views").mkdir(parents=True, exist_ok=True)
    clock["settle_s"] = time.perf_counter() - t0

    t0 = time.perf_counter()
    labels, label_files, meshes = [], [], []
    for name in settled.object_names:
        obj = object_set.get(name)
        lab, path = load_or_compute_labels(obj.visual_mesh, label_dir, config.labels, name=name, progress=progress)
        labels.append(lab)
        label_files.append(path.name)
        meshes.append(_mesh(obj))
    clock["labels_s"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    # Scene surface for the collision test: every object's dense sample, in the world.
    scene_pts = np.concatenate([
        transform_points(T, collision_points(m, config.collision_voxel_m, seed)) for m, T in zip(meshes, settled.poses)
    ])
    arrays: dict[str, np.ndarray] = {
        "object_indices": np.asarray(settled.indices, dtype=np.int32),
        "poses_world": np.stack(settled.poses).astype(np.float64),
    }
    for i, (lab, T) in enumerate(zip(labels, settled.poses)):
        coll = scene_collision(lab, T, scene_pts, config.labels.approach_dist_m, config.labels.clearance_m)
        arrays[f"collision_{i}"] = np.packbits(coll.reshape(-1))
        arrays[f"point_graspness_{i}"] = point_graspness(lab.scores, coll)
        arrays[f"view_graspness_{i}"] = view_graspness(lab.scores, coll).astype(np.float16)
        for k, v in economic_labels(lab.scores, lab.widths, coll, config.labels.max_width_m).items():
            arrays[f"{k}_{i}"] = v.astype(np.float16) if v.dtype == np.float32 else v
    np.savez_compressed(folder / "scene.npz", **arrays)
    clock["collision_s"] = time.perf_counter() - t0

    label_world = [transform_points(T, lab.points.astype(np.float64)) for lab, T in zip(labels, settled.poses)]
    label_world = np.concatenate(label_world)
    label_g = np.concatenate([arrays[f"point_graspness_{i}"] for i in range(len(labels))])
    box = WorkspaceBox(z_min_m=-0.01, z_max_m=0.2)  # keep the table around the pile: objectness negatives
    with PyBulletWorld() as world:
        populate(world, settled, object_set)
        instances = world.mesh_instances()
    clock["views_s"] = []
    for v, mount in enumerate(tqdm(camera_poses(config), desc=f"scene {scene_index} views", disable=not progress)):
        t0 = time.perf_counter()
        camera = D435Camera.from_preset(config.camera_preset, mount=mount, noise_tier=config.noise_tier)
        frame = camera.capture(instances, np.random.default_rng([seed, v]))
        T_wc = frame.T_world_camera
        cloud = depth_to_points(frame.depth, frame.intrinsics).reshape(-1, 3)
        keep = box.contains(transform_points(T_wc, cloud))
        pts = cloud[keep].astype(np.float32)
        seg = np.maximum(frame.segmentation.reshape(-1)[keep], 0).astype(np.int16)  # table 0 -> 0, object i -> i + 1
        label_cam = transform_points(np.linalg.inv(T_wc), label_world)
        g_scene, g_inst = graspness_labels(pts.astype(np.float64), seg, label_cam, label_g)
        np.savez_compressed(folder / "views" / f"{v:04d}.npz", points=pts, segmentation=seg,
                            graspness_scene=g_scene, graspness_instance=g_inst, T_world_camera=T_wc,
                            segmentation_image=frame.segmentation.astype(np.int16))
        clock["views_s"].append(time.perf_counter() - t0)
    meta = {"spec": spec.to_dict(), "object_names": list(settled.object_names), "label_files": label_files,
            "num_views": config.num_views}
    (folder / "scene.json").write_text(json.dumps(meta, indent=2, sort_keys=True))
    return folder


def _scene_done(out: Path, scene_index: int) -> bool:
    return (Path(out) / "scenes" / f"scene_{scene_index:04d}" / "scene.json").is_file()


def _worker_init() -> None:
    torch.set_num_threads(1)  # one worker per core: nested thread pools only oversubscribe


def _label_job(args) -> str:
    mesh, label_dir, labels, name = args
    load_or_compute_labels(mesh, label_dir, labels, name=name)
    return name


def _scene_job(args) -> int:
    out, index, config, label_dir = args
    make_scene(out, index, config, label_dir)
    return index


def make_dataset(out: Path, config: SceneDataConfig, progress: bool = False, jobs: int = 1) -> Path:
    """Generate ``config.num_scenes`` scenes into ``out`` (see the module docstring); returns ``out``.

    Scenes already complete in ``out`` (their ``scene.json`` exists) are kept, so an interrupted run
    continues where it stopped. ``jobs`` > 1 labels the objects, then the scenes, in that many worker
    processes; each scene depends only on its seed, so the folder is the same for any ``jobs``."""
    from concurrent.futures import ProcessPoolExecutor
    from multiprocessing import get_context

    from tqdm import tqdm

    from grasp_bench.scene.clutter import random_pile_spec
    from grasp_bench.scene.object_set import load_object_set

    if not (isinstance(jobs, int) and jobs >= 1):
        raise ConfigError(f"jobs must be an int >= 1, got {jobs!r}")
    out = Path(out)
    label_dir = out / "labels"
    label_dir.mkdir(parents=True, exist_ok=True)
    todo = [i for i in range(config.num_scenes) if not _scene_done(out, i)]
    if jobs == 1:
        for i in todo:
            make_scene(out, i, config, label_dir, progress=progress)
    elif todo:
        object_set = load_object_set(config.object_set)
        names = sorted({n for i in todo
                        for n in random_pile_spec(config.object_set, config.objects_per_scene,
                                                  config.first_seed + i).objects})
        label_args = [(object_set.get(n).visual_mesh, label_dir, config.labels, n) for n in names]
        # spawn: workers must not inherit a parent's simulator or torch thread pools.
        with ProcessPoolExecutor(max_workers=jobs, mp_context=get_context("spawn"), initializer=_worker_init) as pool:
            for _ in tqdm(pool.map(_label_job, label_args), total=len(label_args), desc="object labels",
                          disable=not progress):
                pass
            scene_args = [(out, i, config, label_dir) for i in todo]
            for _ in tqdm(pool.map(_scene_job, scene_args), total=len(scene_args), desc="scenes",
                          disable=not progress):
                pass
    (out / "dataset.json").write_text(json.dumps({"format": "simgraspnet-1", "config": config.to_dict(),
                                                  "scenes": [f"scene_{i:04d}" for i in range(config.num_scenes)]},
                                                 indent=2, sort_keys=True))
    return out
