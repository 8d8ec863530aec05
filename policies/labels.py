"""Label replay: the dense SimGraspNet labels of the visible objects, placed by their true poses.

This is the ceiling of any network trained on our labels. The networks learn, per seed on the
visible cloud, the label grasps of the nearest label point after the scene's collision mask; this
policy returns exactly those grasps, so a closed-loop failure here is a disagreement between the labels
and the physics (gripper geometry, depth convention, table contact), never a learning problem.

It reads ground truth from ``observation.privileged`` (as the oracle does): ``object_poses`` and
``object_meshes`` (scene index -> 4 x 4 ``T_world_object`` / visual OBJ path). Per object:

1. the dense labels of :mod:`grasp_bench.simgraspnet.labels` (cached on disk, keyed by mesh and config);
2. only label points seen by the camera: within 5 mm of a point of the observed depth cloud, the radius
   at which training matches seeds to label points (``train.LABEL_RADIUS_M``);
3. candidates ``0 < mu <= max_mu`` that fit the Franka Hand's stroke, ranked as the training targets
   rank them (``1.1 - mu``, ECO's score; ties broken by the point's graspness, where a network seeds);
4. the scene mask of :func:`grasp_bench.simgraspnet.scenes.grasp_collision` (every object's surface
   and the table, with the hand opened and shaped as the executor runs it), tested best first until ``top_k`` grasps survive;
   each keeps the shallowest collision-free depth of its best score (ECO's ``generate_economic``);
5. optionally (``centre``), each grasp centred on the observed object points between its jaws.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from grasp_bench.errors import ConfigError
from grasp_bench.grasp import GraspSet
from grasp_bench.observation import Observation
from grasp_bench.pointcloud import FRANKA_HAND, depth_to_points, transform_points, workspace_points
from grasp_bench.policies.centring import centre_on_cloud
from grasp_bench.policies.privileged import object_poses_and_meshes
from grasp_bench.policies.straight_down import straight_down
from grasp_bench.simgraspnet.lattice import snap_centres, snap_rotations
from grasp_bench.simgraspnet.scenes import ExecutionModel, grasp_collision, grasp_collision_at_depth, grasped_object

__all__ = ["LabelReplayConfig", "LabelReplayPolicy", "default_label_dir"]

log = logging.getLogger(__name__)

_CHUNK = 4096  # (point, view, angle) candidates per collision test
_DENSE_SURFACE_M = 0.001  # spacing of the true-surface sample that ``centre_on_mesh`` centres on, metres
# ``centre_on_mesh`` centres on every object point the fingers sweep on their way in, not only on those the
# pads end on: the pre-grasp stand-off (ExecutorConfig.pregrasp_distance_m's default, 0.1 m, written out: a
# policy may not import grasp_bench.robot, DESIGN.md's walls) plus the finger's length (FRANKA_HAND,
# robots/fr3/franka_hand.json), so that fitted jaws clear the object's parts above the pads. On the
# delicate suite the two regions gave the same outcomes; the collisions that centring first caused came from
# the moved hand never being masked, which ``_where_clear`` now does (results/delicate_grids/labels_draws/).
_SWEPT_LENGTH_M = 0.1 + FRANKA_HAND.finger_length_m


def default_label_dir() -> Path:
    """Where label files are cached when no ``label_dir`` is given: ``~/.cache/grasp-bench/labels``."""
    return Path.home() / ".cache" / "grasp-bench" / "labels"


@dataclass(frozen=True)
class LabelReplayConfig:
    """Settings of :class:`LabelReplayPolicy`."""

    label_dir: str = ""
    """Folder of the label cache (a dataset's ``labels/`` works); empty: ``~/.cache/grasp-bench/labels``.
    A missing object's labels are computed there first (tens of seconds per object on one core)."""
    num_points: int = 512
    """Label points per object (``LabelConfig.num_points``; must match the cache to reuse it)."""
    max_mu: float = 0.8
    """Largest friction coefficient of a returned grasp (GSNet's graspness threshold)."""
    max_width_m: float = 0.08
    """Widest label grasp returned, metres (the Franka Hand's stroke)."""
    visible_radius_m: float = 0.005
    """A label point counts as seen when an observed cloud point lies this close, metres."""
    collision_voxel_m: float = 0.004
    """Spacing of the objects' surface sample in the collision test (SceneDataConfig's default), metres."""
    top_k: int = 100
    """Grasps returned at most."""
    centre: bool = False
    """Move each grasp along its closing axis to the middle of the observed object points between its
    jaws (:func:`~grasp_bench.policies.centring.centre_on_cloud`). Off: on the delicate suite it lowered
    label replay from 23/31 to 13/24 successes on scene 1 (docs/neural_collapse.md)."""
    max_com_distance_m: float = ExecutionModel.max_com_distance_m
    """``ExecutionModel.max_com_distance_m`` of the masks (inf: none); set it as the dataset was made."""
    max_closing_slope: float = ExecutionModel.max_closing_slope
    """``ExecutionModel.max_closing_slope`` of the masks (1: none); set it as the dataset was made."""
    max_lever_fraction: float = ExecutionModel.max_lever_fraction
    """``ExecutionModel.max_lever_fraction`` of the masks; set it as the dataset was made."""
    max_plate_tilt_deg: float = ExecutionModel.max_plate_tilt_deg
    """``ExecutionModel.max_plate_tilt_deg`` of the masks (180: no thin-plate rule); set it as the dataset was made."""
    centre_on_mesh: bool = False
    """Privileged diagnostic: move each grasp along its closing axis to the middle of its own object's true
    surface between the jaws (a 1 mm sample of the mesh, neighbours left out, every point the fingers sweep
    on the approach) and fit its width to that extent, as labels centred between their contacts would be.
    Not a label the networks learn: it measures what the surface-point convention (one contact at the grasp
    centre) costs in our physics. A centred grasp that fails the scene mask at its depth (the hand moved
    sideways) stays where it was."""
    straight_down_deg: float = 0.0
    """Diagnostic: turn each grasp whose approach is within this angle of straight down (world -z) onto
    it, by the smallest rotation, where the turned grasp passes the scene mask (0: off). GraspNet's 300-view
    lattice has no view straight down; on a key lying flat its nearest label approaches are 4.4-4.7 degrees
    off, which drops one pad corner to the table clearance and lifts the opposite one above the 2 mm plate;
    the oracle keeps flat objects within 3 degrees."""
    tie_break: str = "graspness"
    """Order among grasps of one label score: ``graspness`` (the point's share of valid grasps, where a
    network seeds: the targets' own order) or ``physics``, a diagnostic that ranks them with the oracle's
    weights for verticality and centrality (``policies/oracle.py``): 0.25 x the approach's downward
    component + 0.15 x (1 - the closing line's distance from the centre of mass / the object's
    half-length, as the lever rule measures it). It asks whether targets scored for our physics, not only
    by friction, would lift the ceiling."""
    snap: str = "none"
    """Quantise each grasp as a GraspSet head must (:mod:`~grasp_bench.simgraspnet.lattice`): ``none``;
    ``after_mask`` (mask the label grasps, then snap the survivors to the camera's 300 template views x 12
    angle bins and to the nearest observed point: what a network trained on today's targets can output at
    best); ``before_mask`` (snap first, then mask the snapped grasps: targets computed on the lattice)."""
    graspnet_masks: bool = False
    """Mask with GraspNet's gripper and table rule (any gripper corner below the table collides) instead
    of :class:`~grasp_bench.simgraspnet.scenes.ExecutionModel`; the diagnostic of what the old labels taught."""
    def __post_init__(self) -> None:
        checks = {
            "num_points": isinstance(self.num_points, int) and self.num_points >= 1,
            "max_mu": 0 < self.max_mu <= 1.2,
            "max_width_m": 0 < self.max_width_m <= 0.1,
            "visible_radius_m": self.visible_radius_m > 0,
            "collision_voxel_m": 0.001 <= self.collision_voxel_m <= 0.02,
            "top_k": isinstance(self.top_k, int) and self.top_k >= 1,
            "max_com_distance_m": self.max_com_distance_m > 0,
            "max_closing_slope": 0 < self.max_closing_slope <= 1,
            "max_lever_fraction": self.max_lever_fraction > 0,
            "max_plate_tilt_deg": 0 < self.max_plate_tilt_deg <= 180,
            "snap": self.snap in ("none", "after_mask", "before_mask"),
            "tie_break": self.tie_break in ("graspness", "physics"),
            "straight_down_deg": 0 <= self.straight_down_deg < 90,
        }
        bad = [k for k, ok in checks.items() if not ok]
        if bad:
            raise ConfigError(f"LabelReplayConfig: invalid {', '.join(f'{k}={getattr(self, k)!r}' for k in bad)}")


def _physics_tie_break(T_world_object: np.ndarray, R_label: np.ndarray, centres_world: np.ndarray,
                       view_angle: np.ndarray, obj) -> np.ndarray:
    """The oracle's verticality and centrality terms, with its weights (``policies/oracle.py``), of label
    grasps at ``centres_world`` (N x 3, m) with label rotations ``R_label[view_angle]`` on the placed object."""
    from grasp_bench.policies.oracle import W_CENTRAL, W_VERTICAL

    R = T_world_object[:3, :3]
    approach = (R @ R_label[:, :, 0].T).T[view_angle]
    closing = (R @ R_label[:, :, 1].T).T[view_angle]
    lever = np.linalg.norm(np.cross(obj.com_world - centres_world, closing), axis=1)
    central = np.clip(1.0 - lever / max(obj.half_length_m, 1e-3), 0.0, 1.0)
    return W_VERTICAL * np.clip(-approach[:, 2], 0.0, 1.0) + W_CENTRAL * central


class LabelReplayPolicy:
    """Replays the dataset's own labels on the true scene (``requires_privileged = True``)."""

    name = "labels"
    requires_privileged = True
    config_class = LabelReplayConfig

    def __init__(self, config: LabelReplayConfig | None = None) -> None:
        self.config = config if config is not None else LabelReplayConfig()
        self._labels: dict[str, object] = {}
        self._surface: dict[str, np.ndarray] = {}
        self._meshes: dict[str, object] = {}

    def reset(self, seed: int | None) -> None:
        """Nothing random to reseed: the ranking is deterministic."""

    def prepare(self, mesh_paths: tuple[str, ...]) -> None:
        """Load (or compute and cache on disk) the labels of every object the run can place, before its
        first plan: a cold cache costs 17-60 s an object, past any sensible plan time limit."""
        for path in mesh_paths:
            self._object_labels(str(path))

    # ------------------------------------------------------------------------------------------
    def plan(self, observation: Observation) -> GraspSet:
        from scipy.spatial import cKDTree

        from grasp_bench.simgraspnet.labels import DEPTHS_M, grasp_rotations

        cfg = self.config
        poses, paths = self._ground_truth(observation.privileged)
        if not poses:
            return GraspSet.empty()
        T_wc = np.asarray(observation.T_world_camera, dtype=np.float64)
        cloud = depth_to_points(observation.depth, observation.intrinsics).reshape(-1, 3)
        cloud = transform_points(T_wc, cloud[np.all(np.isfinite(cloud), axis=1)].astype(np.float64))
        if len(cloud) == 0:
            return GraspSet.empty()
        seen = cKDTree(cloud)
        scene_pts = np.concatenate([transform_points(poses[i], self._surface_points(paths[i])) for i in sorted(poses)])
        model = None if cfg.graspnet_masks else ExecutionModel(
            max_com_distance_m=cfg.max_com_distance_m, max_closing_slope=cfg.max_closing_slope,
            max_lever_fraction=cfg.max_lever_fraction, max_plate_tilt_deg=cfg.max_plate_tilt_deg)
        R_label = grasp_rotations().reshape(-1, 3, 3)
        va = R_label.shape[0]
        depths = np.asarray(DEPTHS_M)

        # Every candidate (object, point, view x angle) with its best score, pooled over objects.
        pooled = []
        for i in sorted(poses):
            lab, best_all, graspness_all = self._object_labels(paths[i])
            T = poses[i]
            pts_w = transform_points(T, lab.points.astype(np.float64))
            dist, _ = seen.query(pts_w, k=1, distance_upper_bound=cfg.visible_radius_m)
            vis = np.flatnonzero(np.isfinite(dist))
            if len(vis) == 0:
                continue
            best = best_all[vis]
            p, a = np.nonzero(best > 0)
            if len(p) == 0:
                continue
            obj = grasped_object(self._mesh(paths[i]), T)
            tie = graspness_all[vis][p] if cfg.tie_break == "graspness" else _physics_tie_break(
                T, R_label, pts_w[vis[p]], a, obj)
            pooled.append((i, T, lab, vis, p, a, best[p, a], tie, obj))
        if not pooled:
            return GraspSet.empty()
        keys = np.concatenate([np.stack([c[6], c[7]], axis=1) for c in pooled])
        owner = np.concatenate([np.full(len(c[4]), k) for k, c in enumerate(pooled)])
        local = np.concatenate([np.arange(len(c[4])) for c in pooled])
        order = np.lexsort((-keys[:, 1], -keys[:, 0]))  # score, then the tie-break, both descending

        rows = []
        for start in range(0, len(order), _CHUNK):
            sel = order[start:start + _CHUNK]
            for k in np.unique(owner[sel]):
                i, T, lab, vis, p, a, _, _, obj = pooled[k]
                j = local[sel[owner[sel] == k]]
                pt, view = vis[p[j]], a[j]
                s = lab.scores[pt].reshape(len(j), va, -1)[np.arange(len(j)), view]  # n x D
                w = lab.widths[pt].reshape(len(j), va, -1)[np.arange(len(j)), view]
                width = w.max(axis=1)
                Rw = T[:3, :3] @ R_label[view]
                cw = transform_points(T, lab.points[pt].astype(np.float64))
                if cfg.snap == "before_mask":
                    Rw, cw = snap_rotations(Rw, T_wc), snap_centres(cw, cloud)
                coll = grasp_collision(cw, Rw, width, scene_pts, model, obj=obj)
                good = (s > 0) & (s <= cfg.max_mu + 1e-6) & ~coll
                score = np.where(good, 1.1 - s, 0.0)
                d = score.argmax(axis=1)  # the shallowest depth of the best score
                keep = score[np.arange(len(j)), d] > 0
                for n in np.flatnonzero(keep):
                    rows.append((float(score[n, d[n]]), float(width[n]), float(depths[d[n]]), Rw[n], cw[n], i))
            if len(rows) >= cfg.top_k:
                break
        if not rows:
            return GraspSet.empty()
        rows.sort(key=lambda r: -r[0])  # stable: keeps the graspness order within a score
        rows = rows[: cfg.top_k]
        if cfg.snap == "after_mask":
            snapped_R = snap_rotations(np.stack([r[3] for r in rows]), T_wc)
            snapped_c = snap_centres(np.stack([r[4] for r in rows]), cloud)
            rows = [(r[0], r[1], r[2], R, c, r[5]) for r, R, c in zip(rows, snapped_R, snapped_c)]
        world = GraspSet.from_components(
            scores=np.array([r[0] for r in rows]), widths=np.array([r[1] for r in rows]),
            depths=np.array([r[2] for r in rows]), rotations=np.stack([r[3] for r in rows]),
            translations=np.stack([r[4] for r in rows]), heights=0.02,
            object_ids=np.array([r[5] for r in rows], dtype=np.float64),
        )
        if cfg.centre:
            world = centre_on_cloud(world, workspace_points(observation))
        if cfg.centre_on_mesh:
            centred = self._centred_on_meshes(world, poses, paths)
            world = self._where_clear(world, centred, poses, paths, scene_pts, model)
        if cfg.straight_down_deg > 0:
            turned = straight_down(world, cfg.straight_down_deg)
            world = self._where_clear(world, turned, poses, paths, scene_pts, model)
        return world.transformed(np.linalg.inv(T_wc))

    def _centred_on_meshes(self, world: GraspSet, poses: dict, paths: dict) -> GraspSet:
        """``world`` (world frame) with each grasp centred on its own object's true surface, width fitted."""
        arr = world.array.copy()
        ids = world.object_ids.astype(int)
        for i in np.unique(ids):
            rows = np.flatnonzero(ids == i)
            surface = transform_points(poses[int(i)], self._dense_surface(paths[int(i)]))
            arr[rows] = centre_on_cloud(GraspSet(world.array[rows]), surface, pad_length_m=_SWEPT_LENGTH_M,
                                        fit_width=True).array
        return GraspSet(arr)

    def _where_clear(self, original: GraspSet, moved: GraspSet, poses: dict, paths: dict, scene_pts: np.ndarray,
                     model: ExecutionModel | None) -> GraspSet:
        """``moved`` where it passes the scene mask (and stability rules) at its depth, else ``original``:
        a grasp moved after masking must not stand where the mask never looked (world frame)."""
        arr = original.array.copy()
        ids = moved.object_ids.astype(int)
        for i in np.unique(ids):
            rows = np.flatnonzero(ids == i)
            m = GraspSet(moved.array[rows])
            ok = ~grasp_collision_at_depth(m, scene_pts, model,
                                           obj=grasped_object(self._mesh(paths[int(i)]), poses[int(i)]))
            arr[rows[ok]] = m.array[ok]
        return GraspSet(arr)

    def _dense_surface(self, mesh_path: str) -> np.ndarray:
        key = mesh_path + "#dense"
        if key not in self._surface:
            from grasp_bench.simgraspnet.labels import collision_points

            self._surface[key] = collision_points(self._mesh(mesh_path), _DENSE_SURFACE_M)
        return self._surface[key]

    # ------------------------------------------------------------------------------------------
    @staticmethod
    def _ground_truth(privileged: dict) -> tuple[dict, dict]:
        poses, paths = object_poses_and_meshes(privileged, "the labels policy")
        return {int(i): T for i, T in poses.items()}, {int(i): str(p) for i, p in paths.items()}

    def _object_labels(self, mesh_path: str):
        """(labels, best pre-collision score per point and view x angle, point graspness), cached per mesh:
        none of the three depends on the pose."""
        if mesh_path not in self._labels:
            from grasp_bench.simgraspnet.labels import LabelConfig, load_or_compute_labels

            cfg = self.config
            folder = Path(cfg.label_dir) if cfg.label_dir else default_label_dir()
            lab, _ = load_or_compute_labels(Path(mesh_path), folder, LabelConfig(num_points=cfg.num_points),
                                            name=Path(mesh_path).stem)
            n = len(lab.points)
            s = lab.scores.reshape(n, -1, lab.scores.shape[-1])
            ok = (s > 0) & (s <= cfg.max_mu + 1e-6) & (lab.widths.reshape(s.shape) <= cfg.max_width_m)
            best = np.where(ok, 1.1 - s, 0.0).max(axis=2).astype(np.float32)
            self._labels[mesh_path] = (lab, best, ok.reshape(n, -1).mean(axis=1))  # graspness: share valid
        return self._labels[mesh_path]

    def _mesh(self, mesh_path: str):
        if mesh_path not in self._meshes:
            import trimesh

            self._meshes[mesh_path] = trimesh.load(mesh_path, force="mesh", process=False)
        return self._meshes[mesh_path]

    def _surface_points(self, mesh_path: str) -> np.ndarray:
        if mesh_path not in self._surface:
            from grasp_bench.simgraspnet.labels import collision_points

            self._surface[mesh_path] = collision_points(self._mesh(mesh_path), self.config.collision_voxel_m)
        return self._surface[mesh_path]
