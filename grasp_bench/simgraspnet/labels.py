"""Dense per-object grasp labels in the GraspNet-1Billion layout (research/grasp_models.md §4).

For ``num_points`` surface points x 300 approach views x 12 in-plane angles x 4 depths, each grasp gets

* ``scores``: the smallest friction coefficient of :data:`FRICTION_COEFFICIENTS` at which the grasp is
  force-closure; ``-1`` when the jaws meet the object but no listed coefficient closes it; ``0`` when
  there is no grasp (the closing line misses or grazes the object, the object is wider than the gripper
  opens, or the open gripper would penetrate the object). Lower is better, as in GraspNet.
* ``offsets[..., 0:3]``: (in-plane angle rad, depth m, width m), GraspNet's ``offsets`` layout.

The grasp model (ours, following graspnetAPI's conventions):

* Frame: ``approach_to_rotation(-view, angle)`` (GSNet's ``batch_viewpoint_params_to_matrix``):
  x = approach, y = closing axis, z = height; the frame's origin is the label point, and the fingertips
  reach ``depth`` beyond it along x.
* Contacts: the two jaws close along y on the line through the label point, symmetric about it (as
  graspnetAPI's gripper and dexnet's ``close_fingers``); each contact is the first surface hit of a ray
  cast from outside the object (Open3D ``RaycastingScene``) towards the point, so the jaws touch the
  outermost surface. The width is the symmetric opening that just reaches both contacts,
  ``2 max(|c1 - p|, |c2 - p|)``: the label point is on the surface, so this is up to twice the
  contact separation.
* Force closure for two point contacts with Coulomb friction (dexnet's ``PointGraspMetrics3D.force_closure``,
  used by graspnetAPI's evaluation): the line between the contacts must lie inside both friction cones,
  i.e. ``angle(contact normal, closing line) <= atan(mu)`` at both contacts. The smallest closing ``mu``
  is ``max(tan angle_1, tan angle_2)``.
* Object self-collision: graspnetAPI's ``ModelFreeCollisionDetector`` regions (two fingers, the bottom
  plate behind them and the approach-shift box behind that, :data:`~grasp_bench.pointcloud.GRASPNET_GRIPPER`),
  tested against a dense sample of the object surface, with the fingers open ``clearance_m`` beyond the
  contacts on each side. Only grasps with contacts are tested (the rest are 0 anyway).

Labels are cached as one ``.npz`` per object, keyed by the mesh bytes and every parameter, so a changed
mesh or setting never reads a stale file; the same inputs give identical arrays.
"""

from __future__ import annotations

import hashlib
import json
import logging
import os
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
import torch
import trimesh

from grasp_bench.errors import ConfigError
from grasp_bench.grasp import approach_to_rotation
from grasp_bench.open3d_loader import load_open3d
from grasp_bench.pointcloud import GRASPNET_GRIPPER
from grasp_bench.policies.neural.ops import furthest_point_sample, grasp_views

__all__ = [
    "DEPTHS_M",
    "FRICTION_COEFFICIENTS",
    "LabelConfig",
    "ObjectLabels",
    "NUM_ANGLES",
    "NUM_VIEWS",
    "compute_object_labels",
    "evaluate_grasps",
    "gripper_collision",
    "grasp_rotations",
    "load_or_compute_labels",
]

log = logging.getLogger(__name__)

LABEL_FORMAT_VERSION = 1
"""Bumped whenever the label computation changes, so old cache files are not reused."""
NUM_VIEWS = 300
NUM_ANGLES = 12
DEPTHS_M = (0.01, 0.02, 0.03, 0.04)
# graspnetAPI eval_utils: the friction coefficients tried, smallest first (GraspNet score semantics).
FRICTION_COEFFICIENTS = (0.2, 0.4, 0.6, 0.8, 1.0, 1.2)
GRASP_MAX_WIDTH_M = 0.1  # GSNet / ECO GRASP_MAX_WIDTH


@dataclass(frozen=True)
class LabelConfig:
    """Parameters of the dense labels (all of them enter the cache key)."""

    num_points: int = 512
    """Label points per object, a furthest-point sample of a dense surface sample (GraspNet: a few hundred to thousands)."""
    seed: int = 0
    """Seed of the dense surface sample."""
    max_width_m: float = GRASP_MAX_WIDTH_M
    """Widest opening of the gripper, metres; wider grasps are not grasps (score 0)."""
    min_width_m: float = 0.002
    """Narrower contact separations are grazing hits, not grasps (score 0), metres."""
    block_points: int = 8
    """Label points evaluated together (speed, not results)."""
    clearance_m: float = 0.005
    """How far beyond each contact the open fingers stand during the collision test, metres."""
    approach_dist_m: float = 0.05
    """Length of graspnetAPI's approach-shift box behind the gripper, metres (ModelFreeCollisionDetector default)."""
    collision_voxel_m: float = 0.003
    """Spacing of the object surface points the gripper is tested against, metres."""
    chunk: int = 4096
    """Grasps per vectorised collision block (memory, not results)."""

    def __post_init__(self) -> None:
        if not (isinstance(self.num_points, int) and self.num_points >= 1):
            raise ConfigError(f"LabelConfig.num_points must be an int >= 1, got {self.num_points!r}")
        if not 0 < self.min_width_m < self.max_width_m:
            raise ConfigError("LabelConfig needs 0 < min_width_m < max_width_m")


@dataclass(frozen=True, eq=False)
class ObjectLabels:
    """Dense labels of one object (object frame, metres)."""

    points: np.ndarray
    """Np x 3 float32 label points."""
    scores: np.ndarray
    """Np x 300 x 12 x 4 float32: smallest force-closure mu; -1 not force-closure; 0 no grasp."""
    widths: np.ndarray
    """Np x 300 x 12 x 4 float32 symmetric opening reaching both contacts (m), 0 where there is no grasp."""

    @property
    def offsets(self) -> np.ndarray:
        """GraspNet's ``offsets`` Np x 300 x 12 x 4 x 3: (angle, depth, width)."""
        angles = np.arange(NUM_ANGLES, dtype=np.float32) * np.float32(np.pi / NUM_ANGLES)
        out = np.empty(self.scores.shape + (3,), dtype=np.float32)
        out[..., 0] = angles[None, None, :, None]
        out[..., 1] = np.asarray(DEPTHS_M, dtype=np.float32)[None, None, None, :]
        out[..., 2] = self.widths
        return out

    def save(self, path: Path) -> Path:
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_name(f"{path.name}.{os.getpid()}.tmp.npz")  # two workers may write one label
        np.savez_compressed(tmp, points=self.points, scores=self.scores, widths=self.widths.astype(np.float16))
        tmp.replace(path)
        return path

    @classmethod
    def load(cls, path: Path) -> ObjectLabels:
        with np.load(path) as data:
            return cls(points=data["points"], scores=data["scores"], widths=data["widths"].astype(np.float32))


def grasp_rotations() -> np.ndarray:
    """300 x 12 x 3 x 3 grasp frames: ``approach_to_rotation(-view_v, k pi / 12)``."""
    views = grasp_views(NUM_VIEWS).astype(np.float64)
    angles = np.arange(NUM_ANGLES) * np.pi / NUM_ANGLES
    a = np.repeat(-views, NUM_ANGLES, axis=0)
    th = np.tile(angles, NUM_VIEWS)
    return approach_to_rotation(a, th).reshape(NUM_VIEWS, NUM_ANGLES, 3, 3)


def _raycasting_scene(mesh: trimesh.Trimesh):
    o3d = load_open3d()

    scene = o3d.t.geometry.RaycastingScene()
    scene.add_triangles(
        o3d.core.Tensor(np.asarray(mesh.vertices, dtype=np.float32)),
        o3d.core.Tensor(np.asarray(mesh.faces, dtype=np.uint32)),
    )
    return scene


def evaluate_grasps(mesh: trimesh.Trimesh, centers: np.ndarray, closing: np.ndarray, config: LabelConfig = LabelConfig(),
                    scene=None) -> tuple[np.ndarray, np.ndarray]:
    """Force-closure of parallel-jaw grasps closing along unit ``closing`` (N x 3) on the line through
    ``centers`` (N x 3). Returns (score N float32 as in :class:`ObjectLabels`, width N float32);
    collisions are not tested here."""
    o3d = load_open3d()

    scene = scene if scene is not None else _raycasting_scene(mesh)
    c = np.asarray(centers, dtype=np.float64).reshape(-1, 3)
    y = np.asarray(closing, dtype=np.float64).reshape(-1, 3)
    reach = float(np.linalg.norm(mesh.extents)) + 0.01  # rays start outside the whole object
    rays = np.concatenate(
        [np.concatenate([c + reach * y, -y], axis=1), np.concatenate([c - reach * y, y], axis=1)], axis=0
    ).astype(np.float32)
    hit = scene.cast_rays(o3d.core.Tensor(rays))
    t = hit["t_hit"].numpy().astype(np.float64)
    normals = hit["primitive_normals"].numpy().astype(np.float64)
    n = len(c)
    t1, t2 = t[:n], t[n:]
    found = np.isfinite(t1) & np.isfinite(t2)
    a1 = reach - np.where(found, t1, reach)  # contact offsets from the centre along +y and -y
    a2 = reach - np.where(found, t2, reach)
    separation = a1 + a2
    width = 2.0 * np.maximum(a1, a2)
    # Face winding is not consistent across meshes: the cone test only needs the normal's line.
    nn = np.linalg.norm(normals, axis=1, keepdims=True)
    unit = normals / np.maximum(nn, 1e-12)
    cos1 = np.abs(np.einsum("ij,ij->i", unit[:n], y))
    cos2 = np.abs(np.einsum("ij,ij->i", unit[n:], y))
    cos = np.clip(np.minimum(cos1, cos2), 0.0, 1.0)
    with np.errstate(divide="ignore"):
        mu_needed = np.sqrt(np.maximum(1.0 - cos * cos, 0.0)) / cos  # tan(angle); inf when tangent
    mus = np.asarray(FRICTION_COEFFICIENTS)
    # Smallest listed mu >= needed (a hair of tolerance so an exact tan(angle) = mu still closes).
    k = np.searchsorted(mus, mu_needed - 1e-9, side="left")
    score = np.where(k < len(mus), mus[np.minimum(k, len(mus) - 1)], -1.0)
    ok = found & (separation >= config.min_width_m) & (width <= config.max_width_m)
    score = np.where(ok, score, 0.0)
    return score.astype(np.float32), np.where(ok, width, 0.0).astype(np.float32)


def gripper_collision(points: torch.Tensor, centers: torch.Tensor, rotations: torch.Tensor, widths: torch.Tensor,
                      depths=DEPTHS_M, approach_dist_m: float = 0.05, geometry=GRASPNET_GRIPPER,
                      chunk: int = 4096, palm=None) -> torch.Tensor:
    """graspnetAPI ``ModelFreeCollisionDetector`` regions for N grasps x D depths against K points.

    points K x 3, centers N x 3, rotations N x 3 x 3 (columns approach, closing, height), widths N
    (finger inner faces at +-width/2). A grasp collides when any point lies in a finger
    (``depth - L < x < depth`` beside the opening), or, across the whole span, in the bottom plate or the
    approach-shift box (``depth - L - finger_width - approach_dist < x <= depth - L``). Returns N x D bool.

    Depths, finger length and the boxes behind are all whole centimetres (GraspNet's 1-4 cm depths,
    graspnetAPI's 6 cm fingers, 1 cm plate, 5 cm approach box), so each point's approach coordinate is
    binned once into 1 cm bins and every depth's test is a range of bins; results differ from the
    explicit inequalities only for points exactly on a bin edge.

    ``palm`` (a :class:`~grasp_bench.pointcloud.GripperGeometry` with a palm box, e.g. ``FRANKA_HAND``) adds
    that hand's palm, ``palm.finger_length_m`` behind the fingertips, tested exactly (no bins)."""
    n = int(centers.shape[0])
    depths = tuple(float(d) for d in depths)
    out = torch.zeros((n, len(depths)), dtype=torch.bool)
    if n == 0 or points.shape[0] == 0:
        return out
    cm = 0.01
    L, fw, h = geometry.finger_length_m, geometry.finger_width_m, geometry.height_m
    steps = [round(v / cm) for v in (L, L + fw + approach_dist_m, *depths)]
    if any(abs(v - k * cm) > 1e-9 for v, k in zip((L, L + fw + approach_dist_m, *depths), steps)):
        raise ConfigError("gripper_collision bins in 1 cm: depths, finger length and the boxes behind must be whole cm")
    n_finger, n_total, d_steps = steps[0], steps[1], steps[2:]
    lo = min(d_steps) - n_total  # first bin (in cm) any depth can reach
    nbins = max(d_steps) - lo
    pts = points.to(torch.float32)
    rot = rotations.to(torch.float32)
    for s in range(0, n, chunk):
        e = min(n, s + chunk)
        m = e - s
        local = torch.bmm(pts[None].expand(m, -1, -1) - centers[s:e, None, :].to(torch.float32), rot[s:e])  # R^T (p - c)
        x, y = local[..., 0], local[..., 1].abs()
        half = (widths[s:e, None] * 0.5).to(torch.float32)
        span = (local[..., 2].abs() < h / 2) & (y < half + fw)
        gap = y <= half
        b = torch.floor(x / cm).to(torch.int64) - lo
        keep = span & (b >= 0) & (b < nbins)
        rows = torch.arange(m)[:, None].expand_as(b)
        key = (rows[keep] * 2 + gap[keep].to(torch.int64)) * nbins + b[keep]
        counts = torch.bincount(key, minlength=m * 2 * nbins).reshape(m, 2, nbins)
        csum = torch.nn.functional.pad(torch.cumsum(counts, dim=2), (1, 0))  # csum[..., k] = count in bins < k
        for j, d in enumerate(d_steps):
            first = d - n_total - lo  # bin of x in [d - 0.12, d - 0.11)
            finger = csum[:, 0, d - lo] - csum[:, 0, first]  # beside the opening, anywhere from plate to tip
            behind = csum[:, 1, d - n_finger - lo] - csum[:, 1, first]  # inside the span, behind the fingers
            out[s:e, j] = (finger > 0) | (behind > 0)
        if palm is not None and palm.has_palm:
            across = (y < palm.palm_half_width_m) & (local[..., 2].abs() < palm.palm_half_height_m)
            for j, d in enumerate(depths):
                front = d - palm.finger_length_m
                out[s:e, j] |= (across & (x < front) & (x > front - palm.palm_depth_m)).any(dim=1)
    return out


def _surface_points(mesh: trimesh.Trimesh, count: int, seed: int) -> np.ndarray:
    dense, _ = trimesh.sample.sample_surface(mesh, max(20 * count, 2000), seed=seed)
    pick = furthest_point_sample(torch.from_numpy(np.asarray(dense, dtype=np.float32)), min(count, len(dense)))
    return np.asarray(dense, dtype=np.float64)[pick.numpy()]


def collision_points(mesh: trimesh.Trimesh, voxel_m: float, seed: int = 0) -> np.ndarray:
    """A dense surface sample (about one point per ``voxel_m`` square) for collision tests, float64 K x 3."""
    count = int(np.clip(mesh.area / (voxel_m * voxel_m), 200, 20000))
    pts, _ = trimesh.sample.sample_surface(mesh, count, seed=seed + 1)
    return np.asarray(pts, dtype=np.float64)


def compute_object_labels(mesh: trimesh.Trimesh, config: LabelConfig = LabelConfig(), progress: bool = False,
                          desc: str = "labels") -> ObjectLabels:
    """Dense labels of ``mesh`` (object frame, metres); see the module docstring."""
    from tqdm import tqdm

    points = _surface_points(mesh, config.num_points, config.seed)
    R = grasp_rotations()  # V x A x 3 x 3
    closing = R[..., 1].reshape(-1, 3)  # (V A) x 3
    scene = _raycasting_scene(mesh)
    coll_pts = torch.from_numpy(collision_points(mesh, config.collision_voxel_m, config.seed))
    R_t = torch.from_numpy(R.reshape(-1, 3, 3))
    va = NUM_VIEWS * NUM_ANGLES
    nd = len(DEPTHS_M)
    scores = np.zeros((len(points), va, nd), dtype=np.float32)
    widths = np.zeros((len(points), va, nd), dtype=np.float32)
    reach = float(np.linalg.norm([GRASPNET_GRIPPER.finger_length_m + GRASPNET_GRIPPER.finger_width_m + config.approach_dist_m,
                                  config.max_width_m / 2 + config.clearance_m + GRASPNET_GRIPPER.finger_width_m,
                                  GRASPNET_GRIPPER.height_m / 2])) + max(DEPTHS_M)
    blocks = range(0, len(points), config.block_points)
    with tqdm(total=len(points), desc=desc, unit="pt", disable=not progress) as bar:
        for b in blocks:
            idx = np.arange(b, min(len(points), b + config.block_points))
            p = points[idx]  # B x 3
            centers = np.repeat(p, va, axis=0)
            s, w = evaluate_grasps(mesh, centers, np.tile(closing, (len(idx), 1)), config, scene=scene)
            cand = np.nonzero(s != 0)[0]
            coll = np.zeros((len(centers), nd), dtype=bool)
            if len(cand):
                dist = torch.cdist(coll_pts, torch.from_numpy(p)).amin(dim=1)
                near = coll_pts[dist < reach]
                coll[cand] = gripper_collision(
                    near, torch.from_numpy(centers[cand]), R_t[cand % va],
                    torch.from_numpy(w[cand].astype(np.float64)) + 2 * config.clearance_m,
                    approach_dist_m=config.approach_dist_m, chunk=config.chunk,
                ).numpy()
            s_d = np.repeat(s[:, None], nd, axis=1)
            w_d = np.repeat(w[:, None], nd, axis=1)
            s_d[coll] = 0.0
            w_d[coll] = 0.0
            scores[idx], widths[idx] = s_d.reshape(len(idx), va, nd), w_d.reshape(len(idx), va, nd)
            bar.update(len(idx))
    shape = (len(points), NUM_VIEWS, NUM_ANGLES, nd)
    return ObjectLabels(points=points.astype(np.float32), scores=scores.reshape(shape), widths=widths.reshape(shape))


def label_cache_key(mesh_path: Path, config: LabelConfig) -> str:
    h = hashlib.sha256()
    h.update(Path(mesh_path).read_bytes())
    params = {**asdict(config), "format": LABEL_FORMAT_VERSION}
    params.pop("chunk")  # memory and speed only, never the result
    params.pop("block_points")
    h.update(json.dumps(params, sort_keys=True).encode())
    return h.hexdigest()[:16]


def load_or_compute_labels(mesh_path: Path, cache_dir: Path, config: LabelConfig = LabelConfig(), name: str | None = None,
                           progress: bool = False) -> tuple[ObjectLabels, Path]:
    """The labels of the mesh at ``mesh_path`` from ``cache_dir/{name}_{key}.npz``, computed and written on a miss."""
    mesh_path = Path(mesh_path)
    name = name or mesh_path.stem
    path = Path(cache_dir) / f"{name}_{label_cache_key(mesh_path, config)}.npz"
    if path.exists():
        return ObjectLabels.load(path), path
    mesh = trimesh.load(str(mesh_path), force="mesh", process=False)
    log.info("computing grasp labels of %s (%d points)", name, config.num_points)
    labels = compute_object_labels(mesh, config, progress=progress, desc=name)
    labels.save(path)
    return ObjectLabels.load(path), path
