"""Oracle: antipodal grasps planned on the true object meshes, the benchmark's upper bound.

It reads ground truth from ``observation.privileged`` (the one channel a policy gets it through):

* ``"object_poses"``: ``{scene index: 4 x 4 T_world_object}``;
* ``"object_meshes"``: ``{scene index: path of the object's visual OBJ, body frame}``.

Per object, contacts are sampled on the surface (area-weighted, face normals); a ray cast from each
contact into the object along the inward normal finds the opposite contact where it leaves (Open3D's
``RaycastingScene`` over all objects; a ray that first meets another object is dropped). Pairs whose
exit normal lies inside the friction cone become grasps as in ``pair_grasps`` (top-down first, tilted
fans), and a grasp survives only if no surface point of ANY object, sampled every
``collision_spacing`` metres, lies in the Franka Hand's fingers, bottom, approach box or palm, and no
corner of it goes below the table. Scores favour antipodality, vertical approaches, finger clearance
and grasping near the object's centre of mass. Grasps come back in the camera frame with
``object_id`` = scene index.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from grasp_bench.errors import ConfigError, PolicyError
from grasp_bench.grasp import GraspSet
from grasp_bench.observation import Observation
from grasp_bench.open3d_loader import load_open3d
from grasp_bench.pointcloud import FRANKA_HAND, GripperCollisionChecker, lowest_gripper_z
from grasp_bench.policies.privileged import object_poses_and_meshes
from grasp_bench.policies.pair_grasps import diverse_top_k, grasps_from_contact_pairs, tilt_angles

__all__ = ["OracleConfig", "OraclePolicy"]

log = logging.getLogger(__name__)

# Score weights: antipodality first; top-down approaches leave the fingers most room on a table;
# clearance, grasping near the centre of mass (long objects do not pivot) and a narrow opening (less
# travel before contact, more margin to the stroke) next.
W_ANTIPODAL, W_VERTICAL, W_CLEARANCE, W_CENTRAL, W_NARROW = 0.35, 0.25, 0.15, 0.15, 0.10
_BATCH = 400  # candidates per collision-test batch


@dataclass(frozen=True)
class OracleConfig:
    """Settings of :class:`OraclePolicy`."""

    samples_per_object: int = 300
    """Contact points sampled on each object's surface per call."""
    friction_coef: float = 0.4
    """Coulomb friction coefficient; cone half-angle atan(friction_coef)."""
    max_width: float = 0.08
    """Largest jaw opening, metres (Franka Hand stroke)."""
    width_margin: float = 0.01
    """Opening beyond the contact distance, metres (half on each side)."""
    num_approaches: int = 5
    """Approach directions per contact pair (0 tilt, then alternating tilts about the closing axis)."""
    max_tilt_deg: float = 40.0
    """Largest approach tilt away from the most top-down direction, degrees."""
    table_clearance: float = 0.0011
    """Lowest allowed fingertip corner above the table, metres."""
    collision_spacing: float = 0.002
    """Spacing of the surface points the gripper is tested against, metres (thinner than any finger)."""
    approach_dist: float = 0.05
    """Length of the approach-shift box behind the gripper checked for collisions, metres."""
    max_checked: int = 2000
    """Most candidates, best pre-scores first, that go through the collision test (in batches, until
    three times ``top_k`` are collision-free)."""
    top_k: int = 100
    """Grasps returned at most."""
    seed: int | None = None
    """Seed used until :meth:`OraclePolicy.reset` is called."""
    max_closing_slope: float = 0.1
    """Largest sine of the closing axis' angle to the table. Parallel pads close horizontally on a
    round object's widest section whatever pair of contacts was sampled; a tilted axis only puts one
    finger near the table and the other above the widest section (the slips of an earlier version)."""
    flat_object_height: float = 0.01
    """Objects lower than this (m) are grasped with straight-down approaches only."""
    deep_grasps: bool = True
    """Push the fingertips as far down as the table allows (up to about half a pad past the contacts).
    Pads centred on the contacts of a round object often end above its widest section and squeeze it
    out: with this off the oracle slipped on 31 of 141 delicate-suite attempts (seeds 0-4)."""

    def __post_init__(self) -> None:
        checks = {
            "samples_per_object": self.samples_per_object >= 1,
            "friction_coef": self.friction_coef > 0,
            "max_width": 0 < self.max_width <= 0.1,
            "width_margin": 0 <= self.width_margin < self.max_width,
            "num_approaches": self.num_approaches >= 1,
            "max_tilt_deg": 0 <= self.max_tilt_deg < 90,
            "collision_spacing": 0.0005 <= self.collision_spacing <= 0.01,
            "max_checked": self.max_checked >= 1,
            "max_closing_slope": 0 < self.max_closing_slope <= 1,
            "top_k": self.top_k >= 1,
        }
        bad = [k for k, ok in checks.items() if not ok]
        if bad:
            raise ConfigError(f"OracleConfig: invalid {', '.join(f'{k}={getattr(self, k)!r}' for k in bad)}")


@dataclass(frozen=True)
class _WorldMesh:
    index: int
    vertices: np.ndarray  # V x 3 world
    faces: np.ndarray  # F x 3
    face_normals: np.ndarray  # F x 3 world, unit
    face_areas: np.ndarray  # F
    center_mass: np.ndarray  # 3 world
    half_length: float  # half the largest extent, m
    oriented: bool  # watertight with outward winding: face normals point out


class OraclePolicy:
    """Plans on ground-truth meshes and poses (``requires_privileged = True``)."""

    name = "oracle"
    requires_privileged = True
    config_class = OracleConfig

    def __init__(self, config: OracleConfig | None = None) -> None:
        self.config = config if config is not None else OracleConfig()
        self.geometry = FRANKA_HAND
        self._mesh_cache: dict[str, tuple[np.ndarray, np.ndarray, np.ndarray, bool]] = {}
        self.reset(self.config.seed)

    def reset(self, seed: int | None) -> None:
        self._rng = np.random.default_rng(seed)

    # ------------------------------------------------------------------------------------------
    def plan(self, observation: Observation) -> GraspSet:
        cfg = self.config
        meshes = self._world_meshes(observation.privileged)
        if not meshes:
            return GraspSet.empty()
        o3d = load_open3d()

        scene = o3d.t.geometry.RaycastingScene()
        for m in meshes:  # geometry ids 0, 1, ... follow this order
            scene.add_triangles(
                o3d.core.Tensor(m.vertices.astype(np.float32)), o3d.core.Tensor(m.faces.astype(np.uint32))
            )
        cos_cone = np.cos(np.arctan(cfg.friction_coef))
        p1s, p2s, qs, objs = [], [], [], []
        for gid, m in enumerate(meshes):
            p, n = self._sample_surface(m, cfg.samples_per_object)
            p1, p2, cos2 = self._partners(scene, gid, p, n, m.oriented)
            keep = cos2 >= cos_cone
            p1s.append(p1[keep])
            p2s.append(p2[keep])
            qs.append((cos2[keep] - cos_cone) / (1 - cos_cone))
            objs.append(np.full(int(keep.sum()), gid))
        p1, p2, q_anti, obj = (np.concatenate(a) for a in (p1s, p2s, qs, objs))
        if len(p1) == 0:
            return GraspSet.empty()

        tops = np.array([m.vertices[:, 2].max() for m in meshes])
        cand = grasps_from_contact_pairs(
            p1, p2, self.geometry, tilt_angles(cfg.num_approaches, cfg.max_tilt_deg),
            width_margin_m=cfg.width_margin, max_width_m=cfg.max_width,
            table_clearance_m=cfg.table_clearance, top_z=tops[obj], max_closing_slope=cfg.max_closing_slope,
        )
        if len(cand) == 0:
            return GraspSet.empty()
        o = obj[cand.pair]
        # A flat object (a key lying down) can be held only edge-on with the pad tips at the table: a
        # tilted approach lowers the pads' corners by up to half the finger height and so keeps the
        # tips millimetres above the object. Keep only straight-down approaches for such objects.
        heights = tops - np.array([m.vertices[:, 2].min() for m in meshes])
        upright = (heights[o] >= cfg.flat_object_height) | (cand.verticality >= np.cos(np.deg2rad(3.0)))
        if not upright.all():
            keep = np.flatnonzero(upright)
            cand = type(cand)(**{f: getattr(cand, f)[keep] for f in cand.__dataclass_fields__})
            o = o[keep]
        if len(cand) == 0:
            return GraspSet.empty()
        mid = ((p1 + p2) / 2)[cand.pair]
        com = np.stack([m.center_mass for m in meshes])[o]
        half = np.array([m.half_length for m in meshes])[o]
        q_central = np.clip(1.0 - np.linalg.norm(mid - com, axis=1) / np.maximum(half, 1e-3), 0.0, 1.0)
        pre = (
            W_ANTIPODAL * q_anti[cand.pair] + W_VERTICAL * cand.verticality + W_CENTRAL * q_central
            + W_NARROW * (1.0 - cand.widths / cfg.max_width)
        )
        order = np.argsort(-pre, kind="stable")[: cfg.max_checked]
        ids = np.array([m.index for m in meshes])[o[order]]
        world = GraspSet.from_components(
            scores=pre[order], widths=cand.widths[order], depths=cand.depths[order],
            rotations=cand.rotations[order], translations=cand.translations[order],
            heights=self.geometry.height_m, object_ids=ids,
        )

        if cfg.deep_grasps:
            world = self._deepen(world)

        cloud = np.concatenate([self._collision_points(m) for m in meshes])
        checker = GripperCollisionChecker(cloud, voxel_size=None, geometry=self.geometry, spacing_m=cfg.collision_spacing)
        kept = []
        for start in range(0, len(world), _BATCH):
            batch = world[np.arange(start, min(start + _BATCH, len(world)))]
            counts = checker.region_counts(batch, cfg.approach_dist)
            free = (counts["fingers"] + counts["bottom"] + counts["shift"] + counts["palm"]) == 0
            free &= lowest_gripper_z(batch, np.eye(4), self.geometry) >= 0.0
            kept.append(batch.array[free])
            if sum(len(k) for k in kept) >= 3 * cfg.top_k:
                break
        world = GraspSet(np.concatenate(kept))
        if len(world) == 0:
            return GraspSet.empty()
        fat = checker.region_counts(
            world, cfg.approach_dist, finger_width_m=self.geometry.finger_width_m + 0.006, include_palm=False
        )
        arr = world.array.copy()
        arr[:, 0] += W_CLEARANCE / (1.0 + fat["fingers"] / 4.0)
        chosen = diverse_top_k(arr[:, 0], arr[:, 16], cfg.top_k)
        log.debug("oracle: %d objects, %d pairs, %d candidates, %d collision-free kept", len(meshes), len(p1), len(cand), len(world))
        grasps = GraspSet(arr[chosen])
        return grasps.transformed(np.linalg.inv(np.asarray(observation.T_world_camera, dtype=np.float64)))

    def _deepen(self, world: GraspSet) -> GraspSet:
        """The same grasps with larger depths: fingertips lowered towards the table (keeping
        ``table_clearance``), by at most half a pad length, so the pads span the object's height."""
        cfg = self.config
        down = np.clip(-world.rotations[:, 2, 0], 1e-3, None)
        room = lowest_gripper_z(world, np.eye(4), self.geometry) - cfg.table_clearance
        # 2 mm short of half a pad: the contacts stay on the pad, not at its back edge.
        extra = np.clip(room / down, 0.0, self.geometry.pad_length_m / 2 - 0.002)
        arr = world.array.copy()
        arr[:, 3] += extra
        return GraspSet(arr)

    # ------------------------------------------------------------------------------------------
    def _world_meshes(self, privileged: dict) -> list[_WorldMesh]:
        poses, paths = object_poses_and_meshes(privileged, "the oracle")
        out = []
        for index in sorted(poses, key=lambda k: (str(type(k)), k)):
            T = poses[index]
            v, f, com, oriented = self._load(paths[index])
            vw = v @ T[:3, :3].T + T[:3, 3]
            tri = vw[f]
            cross = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
            area2 = np.linalg.norm(cross, axis=1)
            ok = area2 > 1e-14
            extent = vw.max(axis=0) - vw.min(axis=0)
            out.append(
                _WorldMesh(
                    index=int(index),
                    vertices=vw,
                    faces=f[ok],
                    face_normals=cross[ok] / area2[ok, None],
                    face_areas=area2[ok] / 2,
                    center_mass=T[:3, :3] @ com + T[:3, 3],
                    half_length=float(extent.max() / 2),
                    oriented=oriented,
                )
            )
        return out

    def _load(self, path) -> tuple[np.ndarray, np.ndarray, np.ndarray, bool]:
        key = str(Path(path))
        if key not in self._mesh_cache:
            import trimesh

            try:
                mesh = trimesh.load(key, force="mesh", process=True)
            except Exception as exc:
                raise PolicyError(f"the oracle could not load the object mesh {key}: {exc}") from exc
            if not isinstance(mesh, trimesh.Trimesh) or len(mesh.faces) == 0:
                raise PolicyError(f"the object mesh {key} has no triangles")
            mesh.fix_normals()  # consistent outward winding where the mesh allows it
            oriented = bool(mesh.is_watertight and mesh.is_winding_consistent and mesh.volume > 0)
            com = mesh.center_mass if oriented else mesh.centroid
            self._mesh_cache[key] = (
                np.asarray(mesh.vertices, dtype=np.float64),
                np.asarray(mesh.faces, dtype=np.int64),
                np.asarray(com, dtype=np.float64),
                oriented,
            )
        return self._mesh_cache[key]

    def _sample_surface(self, m: _WorldMesh, count: int, rng: np.random.Generator | None = None):
        """Area-weighted surface samples and their face normals (world)."""
        rng = self._rng if rng is None else rng
        face = rng.choice(len(m.faces), size=count, p=m.face_areas / m.face_areas.sum())
        r1, r2 = rng.random(count), rng.random(count)
        s = np.sqrt(r1)
        bary = np.stack([1 - s, s * (1 - r2), s * r2], axis=1)
        tri = m.vertices[m.faces[face]]
        return np.einsum("nk,nkd->nd", bary, tri), m.face_normals[face]

    def _collision_points(self, m: _WorldMesh) -> np.ndarray:
        """Surface points about ``collision_spacing`` apart, from a fixed per-mesh seed so the collision
        test does not depend on the policy's rng; plus the vertices (sharp corners)."""
        spacing = self.config.collision_spacing
        count = int(np.clip(m.face_areas.sum() / spacing**2, 200, 50000))
        p, _ = self._sample_surface(m, count, np.random.default_rng(len(m.faces)))
        return np.concatenate([p, m.vertices])

    def _partners(self, scene, gid: int, p: np.ndarray, n: np.ndarray, oriented: bool):
        """For contacts ``p`` with normals ``n`` on geometry ``gid``: where a ray into the object leaves it.

        Rays go along -n and, for meshes whose winding could not be made outward (``oriented`` False),
        also along +n; the first direction that meets the same object within ``max_width -
        width_margin`` wins. Returns the
        contacts kept, their partners and |cos| between the partner's normal and the closing axis."""
        o3d = load_open3d()

        cfg = self.config
        eps = 1e-4
        max_pair = cfg.max_width - cfg.width_margin
        best_p2 = np.full(p.shape, np.nan)
        best_cos = np.full(len(p), -1.0)
        for sign in (-1.0,) if oriented else (-1.0, 1.0):
            d = sign * n
            rays = np.concatenate([p + eps * d, d], axis=1).astype(np.float32)
            hit = scene.cast_rays(o3d.core.Tensor(rays))
            t = hit["t_hit"].numpy().astype(np.float64) + eps
            g = hit["geometry_ids"].numpy().astype(np.int64)
            n2 = hit["primitive_normals"].numpy().astype(np.float64)
            ok = (g == gid) & np.isfinite(t) & (t <= max_pair) & (t >= 0.002) & np.isnan(best_p2[:, 0])
            cos2 = np.abs(np.einsum("ij,ij->i", n2, d))
            best_p2[ok] = p[ok] + t[ok, None] * d[ok]
            best_cos[ok] = cos2[ok]
        found = np.isfinite(best_p2[:, 0])
        return p[found], best_p2[found], best_cos[found]

