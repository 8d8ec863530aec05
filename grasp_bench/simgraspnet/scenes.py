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
from grasp_bench.robot.config import MIN_CLEARANCE_RISE, ExecutorConfig
from grasp_bench.pointcloud import FRANKA_HAND, GRASPNET_GRIPPER, GripperGeometry, depth_to_points, transform_points
from grasp_bench.workspace import Workspace
from grasp_bench.simgraspnet.labels import (
    DEPTHS_M, NUM_ANGLES, LabelConfig, ObjectLabels, collision_points, grasp_rotations,
    gripper_collision, load_or_compute_labels,
)

__all__ = [
    "ExecutionModel", "GraspedObject", "LABEL_FINGERS", "SceneDataConfig", "camera_poses", "economic_labels", "grasp_collision", "grasped_object", "graspness_labels", "make_dataset", "normalize_instance",
    "normalize_scene", "scene_collision", "view_graspness",
]

log = logging.getLogger(__name__)

GRASPNESS_MAX_MU = 0.8  # GSNet generate_graspness.py
VIEW_GRASPNESS_MAX_MU = 0.6  # GSNet / ECO view graspness
ECO_POINT_MAX_MU = 0.4  # ECO generate_economic.py point filter


LABEL_FINGERS = GripperGeometry(finger_width_m=FRANKA_HAND.finger_width_m, finger_length_m=0.06,
                                height_m=FRANKA_HAND.height_m)
"""The Franka Hand's fingers (FRANKA_HAND's thickness and height) in graspnetAPI's box model, whose 6 cm
finger length and approach box the binned collision test needs in whole centimetres."""
_EXECUTOR = ExecutorConfig()


@dataclass(frozen=True)
class ExecutionModel:
    """How the executor will carry out a label grasp, so the labels mask what would fail physically.

    GraspNet's masks assume its own gripper: 1 cm fingers opened 5 mm beyond the contacts, no palm, and a
    table far below most contacts, so any gripper corner below the table collides. Our executor
    (``robot/executor.py``) instead opens the Franka Hand ``open_margin_m`` beyond the grasp width, with
    15.2 mm pads and a 208 mm wide palm, and does not reject a grasp whose fingertips end below the
    table: it shifts the hand back along the approach until the lowest pad corner clears the table by
    ``clearance_m``, if the approach points down by at least ``min_rise`` and the shift is at most
    ``max_shift_m``. The pads are 18.5 mm long, so after such a shift a small lying object still sits
    between them. GraspNet's table rule masks nearly every grasp of a lying pen or die
    (research/neural_collapse.md). The values mirror ``ExecutorConfig`` and ``GraspFilter``."""

    clearance_m: float = _EXECUTOR.table_clearance_m
    """Lowest pad corner above the table after the shift, metres (ExecutorConfig.table_clearance_m)."""
    max_shift_m: float = _EXECUTOR.max_clearance_shift_m
    """Largest shift back along the approach, metres (ExecutorConfig.max_clearance_shift_m)."""
    min_rise: float = MIN_CLEARANCE_RISE
    """Smallest downward component of the unit approach for a shift to be allowed (GraspFilter)."""
    min_reach_m: float = 0.0
    """After the shift the fingertips must still reach this far past the label point along the approach."""
    pad_half_height_m: float = FRANKA_HAND.pad_height_m / 2
    """Half the Franka pad's extent along the grasp height axis (FRANKA_HAND.pad_height_m)."""
    open_margin_m: float = _EXECUTOR.open_margin_m
    """The executor opens the jaws this much wider than the grasp width (ExecutorConfig.open_margin_m)."""
    fingers: GripperGeometry = LABEL_FINGERS
    """Finger boxes of the scene collision test."""
    approach_dist_m: float = round(0.13 - LABEL_FINGERS.finger_length_m - LABEL_FINGERS.finger_width_m, 9)
    """Approach box behind the fingers, metres: graspnetAPI's 5 cm, made up so that finger, plate and box
    end on a whole centimetre (0.06 + 0.0152 + 0.0548 = 0.13 m), as the binned test needs."""
    palm: bool = True
    """Also test the Franka Hand's palm box (FRANKA_HAND) against the scene."""
    max_com_distance_m: float = math.inf
    """Largest distance from the object's centre of mass to the closing line, metres (inf: no limit).
    Force closure ignores gravity; two pads on a light round object resist little torque about the
    closing line: the top label grasp of delicate scene 4 (seed 3) closed 55 mm from a pen's middle and
    slipped, moved halfway it dropped during the hold, at the middle it lifted. Over the suite, though,
    15 mm cost more grasps than it saved (label replay, scenes 0-2: 64 % with it and a 0.1 slope limit,
    70.5 % without; docs/neural_collapse.md), so it is off by default."""
    max_closing_slope: float = 0.4
    """Largest sine of the closing axis' angle to the table (1: no limit). Flat pads on a lying round
    object: a closing line tilted far enough squeezes it out upwards during the lift. Single grasps of the
    lying hand-cream tube (delicate scene 3, seed 1, at the first frame and after three attempts; each grasp
    alone from the same state, benchmarks/label_grasp_trials.py) lifted it 22 of 22 times at slopes up to
    0.34 and slipped both times at 0.47. The oracle's 0.1 is far stricter: for the labels, together with a
    15 mm centre-of-mass limit, it cost more grasps than it saved (docs/neural_collapse.md)."""
    max_lever_fraction: float = 0.6
    """Largest distance from the closing line to the object's centre of mass, as a fraction of the
    object's half-length (its farthest surface point from the centre of mass). The gravity torque about
    the closing line grows with that distance, and PyBullet resists it with a few contact points per pad.
    Set from single grasps of the lying pen (half-length 81 mm; delicate scene 4, seed 2, at the first
    frame and after two attempts; each grasp alone from the same state, benchmarks/label_grasp_trials.py):
    closing lines 33-42 mm from its centre of mass lifted it 9 of 10 times (the tenth closed on air),
    47-63 mm 2 of 10. 0.6 x 81 = 49 mm keeps the 47 mm grasp: 0.55, which drops it, lowered the label-replay
    ceiling from 79.3 % to 72.3 %, its grasps of scissors and glue sticks replaced by worse ones. A
    fraction, not a distance: an absolute 15 mm limit emptied long objects of grasps (docs/neural_collapse.md)."""
    thin_plate_m: float = 0.004
    """An object whose thinnest oriented-box extent is at most this (metres) is a thin plate (the 2 mm
    key): its only contact is its edge, a band as thick as the plate."""
    max_plate_tilt_deg: float = 6.0
    """A thin plate is held only with the approach within this angle of straight down (world -z), so
    that the pads' lower edges lie level along the plate's edge. Single grasps of the key (delicate
    scenes 0 and 2, seeds 0, 1, 3; lying flat, and once resting 17 deg tilted on a neighbour) lifted it 14
    of 15 times at 2-5 degrees from straight down and 2 of 12 at 8-26 degrees: tilted, the pads' lowest
    corners rest at the table clearance and their faces cross the 2 mm edge obliquely. The angle to the
    plate's own normal does not decide it: the tilted key lifted 10 of 10 times at 19 degrees from it."""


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
    tripod_views: float = 0.0
    """Share of each scene's views drawn around the benchmark's tripod (:data:`TRIPOD_JITTER`) instead of
    the quarter sphere, so training sees the evaluation viewpoint's neighbourhood."""
    suite: str = ""
    """When set (``delicate``), scene i is that suite's scene ``i mod 5`` under evaluation seed ``i // 5``:
    the benchmark's own layouts. A diagnostic (the overfit test of decode, frames and executor), never
    training data for a shipped model."""
    collision_voxel_m: float = 0.004
    """Spacing of the scene's object surface points in the scene collision test, metres."""
    backend: str = "pybullet"
    """Physics engine that settles the piles (``PhysicsConfig.backend``: pybullet or sapien); the labels,
    masks and views do not depend on it beyond the rest poses."""
    labels: LabelConfig = field(default_factory=LabelConfig)
    """Per-object dense label parameters."""
    execution: ExecutionModel | None = field(default_factory=lambda: ExecutionModel())
    """The hand and table model of the scene collision masks (:class:`ExecutionModel`: as our executor
    runs a grasp); None is GraspNet's (its gripper, any corner below the table collides)."""

    def __post_init__(self) -> None:
        for name in ("num_scenes", "num_views", "objects_per_scene"):
            v = getattr(self, name)
            if not (isinstance(v, int) and v >= 1):
                raise ConfigError(f"SceneDataConfig.{name} must be an int >= 1, got {v!r}")
        from grasp_bench.sim.config import PhysicsConfig

        PhysicsConfig(backend=self.backend)  # an unknown or uninstalled backend fails here, before any work

    def to_dict(self) -> dict:
        return asdict(self)


TRIPOD_JITTER = {"elevation_deg": (50.0, 70.0), "azimuth_deg": (-20.0, 20.0), "distance_m": (0.44, 0.58)}
"""Uniform ranges of the views around the benchmark tripod (0.5 m, 60 deg elevation, azimuth 0)."""


def camera_poses(config: SceneDataConfig, scene_seed: int = 0):
    """``num_views`` tripods: the quarter sphere (equal-area elevation steps, golden-ratio azimuths), then
    ``round(tripod_views * num_views)`` seeded draws around the benchmark tripod (:data:`TRIPOD_JITTER`)."""
    from grasp_bench.sensors.mount import TripodMount

    n_tripod = int(round(config.tripod_views * config.num_views))
    n_sphere = config.num_views - n_tripod
    phi = (math.sqrt(5.0) - 1.0) / 2.0
    s0, s1 = (math.sin(math.radians(e)) for e in config.elevation_deg)
    a0, a1 = config.azimuth_deg
    mounts = []
    for i in range(n_sphere):
        el = math.degrees(math.asin(s0 + (i + 0.5) / n_sphere * (s1 - s0)))
        az = a0 + (a1 - a0) * ((i * phi) % 1.0)
        mounts.append(TripodMount.looking_at((0.5, 0.0, 0.0), config.distance_m, el, az))
    rng = np.random.default_rng([scene_seed, 0x7219])
    for _ in range(n_tripod):
        el, az, dist = (float(rng.uniform(*TRIPOD_JITTER[k])) for k in ("elevation_deg", "azimuth_deg", "distance_m"))
        mounts.append(TripodMount.looking_at((0.5, 0.0, 0.0), dist, el, az))
    return mounts


def scene_spec(config: SceneDataConfig, scene_index: int):
    """The SceneSpec of dataset scene ``scene_index``: a seeded random pile, or a suite's layout."""
    from grasp_bench.scene.clutter import random_pile_spec
    from grasp_bench.scene.suites import get_suite

    if config.suite:
        suite = get_suite(config.suite)
        n = len(suite.scenes)
        return suite.scene_spec(scene_index % n, config.first_seed + scene_index // n)
    seed = config.first_seed + scene_index
    return random_pile_spec(config.object_set, config.objects_per_scene, seed, name=f"simgraspnet-{seed}")


# ---------------------------------------------------------------------------------------------------
# Per-scene labels
# ---------------------------------------------------------------------------------------------------
def _lowest_z(centers: np.ndarray, rotations: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """World z (m) of the lowest corner of the grasp-frame boxes ``[lo, hi]`` (N x 3 each) at ``centers``."""
    rz = rotations[:, 2, :]  # world z row of R
    return centers[:, 2] + np.minimum(rz * lo, rz * hi).sum(axis=1)


def _table_collision(centers: np.ndarray, rotations: np.ndarray, widths: np.ndarray, approach_dist_m: float,
                     geometry=GRASPNET_GRIPPER, model: ExecutionModel | None = None) -> np.ndarray:
    """N x D: does the grasp at each depth (widths: the opening, m) meet the table in a way the executor
    cannot recover from?

    With ``model=None`` this is GraspNet's test: any corner of the gripper's box (plate, approach box and
    fingers) below z = 0. With an :class:`ExecutionModel`, a grasp is first shifted back along its
    approach as the executor would shift it (the lowest pad corner to ``clearance_m``); it collides when
    no allowed shift exists, when the shifted fingertips no longer reach the label point, or when the
    shifted plate, approach box or Franka palm still reaches below the table."""
    L, fw, h = geometry.finger_length_m, geometry.finger_width_m, geometry.height_m
    out = np.zeros((len(centers), len(DEPTHS_M)), dtype=bool)
    hy = widths / 2 + fw
    rise = -rotations[:, 2, 0]  # downward component of the approach (x column)
    for j, d in enumerate(DEPTHS_M):
        lo = np.stack([np.full_like(hy, d - L - fw - approach_dist_m), -hy, np.full_like(hy, -h / 2)], axis=1)
        hi = np.stack([np.full_like(hy, d), hy, np.full_like(hy, h / 2)], axis=1)
        if model is None:
            out[:, j] = _lowest_z(centers, rotations, lo, hi) < 0.0
            continue
        tip = np.stack([np.full_like(hy, d), hy, np.full_like(hy, model.pad_half_height_m)], axis=1)
        deficit = np.maximum(0.0, model.clearance_m - _lowest_z(centers, rotations, tip * (1, -1, -1), tip))
        with np.errstate(divide="ignore", invalid="ignore"):
            shift = np.where(deficit > 0, deficit / rise, 0.0)
        ok = (deficit == 0) | ((rise > model.min_rise) & (shift <= model.max_shift_m) & (d - shift >= model.min_reach_m))
        shifted = centers - np.where(ok, shift, 0.0)[:, None] * rotations[:, :, 0]
        # The pads are settled above; behind them the plate and approach box, and the Franka palm.
        behind_hi = hi.copy()
        behind_hi[:, 0] = d - L
        below = _lowest_z(shifted, rotations, lo, behind_hi) < 0.0
        if model.palm:
            p = FRANKA_HAND
            front = d - p.finger_length_m
            palm_lo = np.tile([front - p.palm_depth_m, -p.palm_half_width_m, -p.palm_half_height_m], (len(hy), 1))
            palm_hi = np.tile([front, p.palm_half_width_m, p.palm_half_height_m], (len(hy), 1))
            below |= _lowest_z(shifted, rotations, palm_lo, palm_hi) < 0.0
        out[:, j] = ~ok | below
    return out


@dataclass(frozen=True)
class GraspedObject:
    """What the stability rules of :class:`ExecutionModel` need of the grasped object (world frame, m)."""

    com_world: np.ndarray
    """Centre of mass, 3."""
    half_length_m: float
    """Farthest surface point from the centre of mass."""
    plate_normal_world: np.ndarray | None = None
    """Unit normal of a thin plate's faces (``ExecutionModel.thin_plate_m``); None for other objects."""


def grasped_object(mesh: trimesh.Trimesh, T_world_object: np.ndarray,
                   thin_plate_m: float = ExecutionModel.thin_plate_m) -> GraspedObject:
    """The :class:`GraspedObject` of ``mesh`` (object frame, m) placed at ``T_world_object``."""
    com = np.asarray(mesh.center_mass, dtype=np.float64)
    half_length = float(np.linalg.norm(np.asarray(mesh.vertices) - com, axis=1).max())
    box = mesh.bounding_box_oriented
    extents = np.asarray(box.primitive.extents)
    normal = None
    if extents.min() <= thin_plate_m:
        axis = np.asarray(box.primitive.transform)[:3, int(np.argmin(extents))]
        normal = T_world_object[:3, :3] @ (axis / np.linalg.norm(axis))
    return GraspedObject(com_world=transform_points(T_world_object, com[None])[0], half_length_m=half_length,
                         plate_normal_world=normal)


def grasp_collision(centers_world: np.ndarray, rotations_world: np.ndarray, widths: np.ndarray,
                    scene_points_world: np.ndarray, model: ExecutionModel | None = ExecutionModel(),
                    approach_dist_m: float = 0.05, clearance_m: float = 0.005,
                    com_world: np.ndarray | None = None, obj: GraspedObject | None = None) -> np.ndarray:
    """N x D bool (D = the label depths): label grasps (world frame: centres m, rotations, contact widths
    m) that hit the table (:func:`_table_collision`) or any point of the scene's surface, with the hand
    opened and shaped as ``model`` says, or that ``model`` rules out as unstable: the closing slope, and
    given the grasped object ``obj`` (or only its centre of mass ``com_world``, 3 m) the closing line's
    distance from its centre of mass and, for a thin plate, the approach's angle from straight down.
    ``model=None`` is GraspNet's test: its gripper opened ``clearance_m`` beyond each contact, an
    ``approach_dist_m`` approach box, no palm, no table shift."""
    if model is None:
        geometry, opening, approach, palm = GRASPNET_GRIPPER, widths + 2 * clearance_m, approach_dist_m, None
    else:
        geometry, opening, approach = model.fingers, widths + model.open_margin_m, model.approach_dist_m
        palm = FRANKA_HAND if model.palm else None
    coll = _table_collision(centers_world, rotations_world, opening, approach, geometry, model)
    if model is not None:
        coll |= (np.abs(rotations_world[:, 2, 1]) > model.max_closing_slope)[:, None]
        if obj is not None:
            com_world = obj.com_world
        if com_world is not None:
            lever = np.linalg.norm(np.cross(np.asarray(com_world) - centers_world, rotations_world[:, :, 1]), axis=1)
            coll |= (lever > model.max_com_distance_m)[:, None]
            if obj is not None:
                coll |= (lever > model.max_lever_fraction * obj.half_length_m)[:, None]
        if obj is not None and obj.plate_normal_world is not None:
            down = -rotations_world[:, 2, 0]
            coll |= (down < math.cos(math.radians(model.max_plate_tilt_deg)))[:, None]
    if len(centers_world) == 0:
        return coll
    reach = 0.25  # beyond the hand's farthest extent from the grasp centre (palm corner ~0.2 m)
    centre = centers_world.mean(axis=0)
    radius = float(np.linalg.norm(centers_world - centre, axis=1).max()) + reach
    near = scene_points_world[np.linalg.norm(scene_points_world - centre, axis=1) < radius]
    # Grasps that hit the table at every depth are already settled; only the rest go through the far
    # costlier point test.
    todo = ~coll.all(axis=1)
    coll[todo] |= gripper_collision(torch.from_numpy(near), torch.from_numpy(centers_world[todo]),
                                    torch.from_numpy(rotations_world[todo]), torch.from_numpy(opening[todo]),
                                    approach_dist_m=approach, geometry=geometry, palm=palm).numpy()
    return coll


def grasp_collision_at_depth(grasps_world, scene_points_world: np.ndarray,
                             model: ExecutionModel | None = ExecutionModel(),
                             obj: GraspedObject | None = None) -> np.ndarray:
    """N bool: :func:`grasp_collision` of a world-frame GraspSet, each grasp read at the label depth bin
    nearest its own depth (the masks are binned on ``DEPTHS_M``)."""
    from grasp_bench.simgraspnet.labels import DEPTHS_M

    coll = grasp_collision(grasps_world.translations, grasps_world.rotations, grasps_world.widths,
                           scene_points_world, model, obj=obj)
    depth_bin = np.abs(np.asarray(DEPTHS_M)[None, :] - grasps_world.depths[:, None]).argmin(axis=1)
    return coll[np.arange(len(depth_bin)), depth_bin]


def scene_collision(labels: ObjectLabels, T_world_object: np.ndarray, scene_points_world: np.ndarray,
                    approach_dist_m: float = 0.05, clearance_m: float = 0.005,
                    model: ExecutionModel | None = ExecutionModel(),
                    center_of_mass: np.ndarray | None = None, obj: GraspedObject | None = None) -> np.ndarray:
    """Np x 300 x 12 x 4 bool: which of the object's positive label grasps hit the scene or the table
    (:func:`grasp_collision`; ``approach_dist_m`` and ``clearance_m`` apply to GraspNet's test only;
    ``center_of_mass``: object frame, m; ``obj``: the placed object, :func:`grasped_object`)."""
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
    w = labels.widths.reshape(np_, v * a, d)[cand_p, cand_va].max(axis=1)
    com = None if center_of_mass is None else transform_points(T_world_object, np.asarray(center_of_mass, float)[None])[0]
    out[cand_p, cand_va] = grasp_collision(cw, Rw, w, scene_points_world, model, approach_dist_m, clearance_m, com, obj)
    return out.reshape(labels.scores.shape)


def execution_model_from_dict(d: dict | None) -> ExecutionModel | None:
    """The ExecutionModel a dataset's ``dataset.json`` recorded (``SceneDataConfig.to_dict``); None stays None."""
    if d is None:
        return None
    d = dict(d)
    if isinstance(d.get("fingers"), dict):
        d["fingers"] = GripperGeometry(**d["fingers"])
    known = set(ExecutionModel.__dataclass_fields__)
    return ExecutionModel(**{k: v for k, v in d.items() if k in known})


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

    from grasp_bench.scene.cache import settled_scene
    from grasp_bench.scene.object_set import load_object_set
    from grasp_bench.sensors.camera import D435Camera
    from grasp_bench.sim.backend import make_world, populate
    from grasp_bench.sim.config import PhysicsConfig

    clock = {} if timings is None else timings
    t0 = time.perf_counter()
    spec = scene_spec(config, scene_index)
    seed = spec.seed
    object_set = load_object_set(spec.object_set)
    physics = PhysicsConfig(backend=config.backend)
    # The evaluation's settled-scene cache (GRASP_BENCH_CACHE): bit-identical to settling, and a suite's
    # own layouts (--suite) are the very scenes evaluate has already settled.
    settled = settled_scene(spec, physics, object_set=object_set)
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
        coll = scene_collision(lab, T, scene_pts, config.labels.approach_dist_m, config.labels.clearance_m,
                               config.execution, obj=grasped_object(meshes[i], T))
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
    box = Workspace(z_min_m=-0.01, z_max_m=0.2)  # keep the table around the pile: objectness negatives
    with make_world(physics) as world:
        populate(world, settled, object_set)
        instances = world.mesh_instances()
    clock["views_s"] = []
    for v, mount in enumerate(tqdm(camera_poses(config, seed), desc=f"scene {scene_index} views", disable=not progress)):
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


def _run_in_order(pool, job, args: list, desc: str, progress: bool) -> None:
    """Run ``job`` on every item of ``args`` in ``pool``, waiting on each in submission order.

    Not ``pool.map``: on Ctrl-C its generator cancels the futures still queued, while the pool's manager
    thread, finding the workers that ``cli.interrupt`` has just stopped, fails every queued future. A
    future cancelled first cannot be failed, so under load that thread died with a traceback on stderr
    (CPython 3.11's ``terminate_broken`` does not skip cancelled futures). Futures that nobody cancels
    are simply failed, and the command exits with its one-line message."""
    from tqdm import tqdm

    from grasp_bench.signals import workers_ignore_sigint

    with workers_ignore_sigint():
        futures = [pool.submit(job, a) for a in args]
    for future in tqdm(futures, desc=desc, disable=not progress):
        future.result()


def make_dataset(out: Path, config: SceneDataConfig, progress: bool = False, jobs: int = 1) -> Path:
    """Generate ``config.num_scenes`` scenes into ``out`` (see the module docstring); returns ``out``.

    Scenes already complete in ``out`` (their ``scene.json`` exists) are kept, so an interrupted run
    continues where it stopped. ``jobs`` > 1 labels the objects, then the scenes, in that many worker
    processes; each scene depends only on its seed, so the folder is the same for any ``jobs``."""
    from concurrent.futures import ProcessPoolExecutor
    from multiprocessing import get_context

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
        object_set = load_object_set(scene_spec(config, todo[0]).object_set)  # a suite names its own set
        names = sorted({n for i in todo for n in scene_spec(config, i).objects})
        label_args = [(object_set.get(n).visual_mesh, label_dir, config.labels, n) for n in names]
        # spawn: workers must not inherit a parent's simulator or torch thread pools.
        # The pool starts its workers inside the first submits; started there, they leave Ctrl-C to the parent.
        with ProcessPoolExecutor(max_workers=jobs, mp_context=get_context("spawn"), initializer=_worker_init) as pool:
            _run_in_order(pool, _label_job, label_args, "object labels", progress)
            _run_in_order(pool, _scene_job, [(out, i, config, label_dir) for i in todo], "scenes", progress)
    (out / "dataset.json").write_text(json.dumps({"format": "simgraspnet-1", "config": config.to_dict(),
                                                  "scenes": [f"scene_{i:04d}" for i in range(config.num_scenes)]},
                                                 indent=2, sort_keys=True))
    return out
