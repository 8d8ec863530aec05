"""Antipodal grasp sampling on the depth camera's point cloud: the analytic baseline.

One depth frame shows one side of each object, so two antipodal contacts are rarely both visible (a box
seen from above shows its top and at most two adjacent sides). The policy therefore samples contacts on
a 2.5-D completion of the cloud, which holds for objects resting on a table: each visible point implies
the object fills the column beneath it, so the object's footprint on a world-xy height map has walls
down to the table. Walls get horizontal outward normals from the footprint's boundary, and are added as
points to the visible cloud. Then, per sampled contact ``c`` with outward normal ``n``:

1. march along ``c - s n`` (kd-tree lookups at half-voxel steps) for the first point whose normal and
   the pair direction satisfy the friction cone at both ends (half-angle ``atan(friction_coef)``), with
   the segment between them inside the footprint (one object, not a gap);
2. build grasps: closing axis = pair direction, centre = midpoint, approaches perpendicular to the
   closing axis from straight down (world -z) tilted in a fan, pads centred on the contacts, fingertips
   above the table, width = pair distance + margin;
3. drop the ones whose Franka Hand (fingers, bottom, approach box, palm) hits the cloud or the table,
   score the rest by antipodality, approach verticality, finger clearance, centrality on the object and
   how well the contacts were observed, and return the best ``top_k``.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, replace

import numpy as np

from grasp_bench.errors import ConfigError
from grasp_bench.grasp import GraspSet
from grasp_bench.observation import Observation
from grasp_bench.pointcloud import (
    FRANKA_HAND,
    GripperCollisionChecker,
    estimate_normals,
    table_collision_mask,
    voxel_down_sample,
    workspace_points,
)
from grasp_bench.policies.pair_grasps import diverse_top_k, grasps_from_contact_pairs, tilt_angles
from grasp_bench.workspace import Workspace

__all__ = ["AntipodalConfig", "AntipodalPolicy"]

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class AntipodalConfig:
    """Settings of :class:`AntipodalPolicy` (defaults tuned for the delicate suite at ~0.5 m)."""

    num_samples: int = 400
    """Contact points sampled per call."""
    friction_coef: float = 0.4
    """Coulomb friction coefficient; the friction cone's half-angle is atan(friction_coef) (0.4: 21.8 deg)."""
    max_width: float = 0.08
    """Largest jaw opening, metres (Franka Hand stroke)."""
    voxel: float = 0.003
    """Voxel size of the cloud and cell size of the height map, metres."""
    top_k: int = 100
    """Grasps returned at most."""
    width_margin: float = 0.01
    """Opening beyond the contact distance, metres (half on each side)."""
    table_z: float = 0.003
    """Points below this world height are table, metres (above D435 noise at 0.5 m, below object tops)."""
    table_clearance: float = 0.0015
    """Lowest allowed fingertip corner above the table, metres."""
    num_approaches: int = 5
    """Approach directions per contact pair (0 tilt, then alternating tilts about the closing axis)."""
    max_tilt_deg: float = 40.0
    """Largest approach tilt away from the most top-down direction, degrees."""
    approach_dist: float = 0.05
    """Length of the approach-shift box behind the gripper checked for collisions, metres (GSNet's test)."""
    max_collision_points: int = 1
    """Cloud points tolerated in the fingers, bottom and approach boxes (sensor noise)."""
    max_palm_points: int = 2
    """Cloud points tolerated in the palm box."""
    max_checked: int = 800
    """Candidates, best pre-scores first, that go through the collision test."""
    seed: int | None = None
    """Seed used until :meth:`AntipodalPolicy.reset` is called."""

    def __post_init__(self) -> None:
        checks = {
            "num_samples": self.num_samples >= 1,
            "friction_coef": self.friction_coef > 0,
            "max_width": 0 < self.max_width <= 0.1,
            "voxel": 0.0005 <= self.voxel <= 0.02,
            "top_k": self.top_k >= 1,
            "width_margin": 0 <= self.width_margin < self.max_width,
            "num_approaches": self.num_approaches >= 1,
            "max_tilt_deg": 0 <= self.max_tilt_deg < 90,
            "max_checked": self.max_checked >= 1,
        }
        bad = [k for k, ok in checks.items() if not ok]
        if bad:
            raise ConfigError(f"AntipodalConfig: invalid {', '.join(f'{k}={getattr(self, k)!r}' for k in bad)}")


# Score weights: antipodality matters most; verticality because top-down grasps of small objects on a
# table leave the fingers the most room; clearance, centrality (long objects grasped near their
# middle do not pivot in the fingers) and a narrow opening (more margin to the stroke) next;
# observed-contact confidence last.
_W_ANTIPODAL, _W_VERTICAL, _W_CLEARANCE, _W_CENTRAL, _W_OBSERVED, _W_NARROW = 0.30, 0.25, 0.15, 0.10, 0.10, 0.10
_MIN_POINTS_PER_CELL = 2  # height-map cells with fewer object points are treated as noise
_MIN_CELLS_PER_OBJECT = 3
_TABLE_MARGIN_M = 0.01  # the crop reaches this far below the table top (depth noise on the table)
_WALL_LEVELS = (0.35, 0.65)  # contact heights on the walls, fractions of the local object height


class AntipodalPolicy:
    """Antipodal sampling on the completed depth cloud (see the module docstring)."""

    name = "antipodal"
    requires_privileged = False
    config_class = AntipodalConfig

    def __init__(self, config: AntipodalConfig | None = None) -> None:
        self.config = config if config is not None else AntipodalConfig()
        self.geometry = FRANKA_HAND
        self.reset(self.config.seed)

    def reset(self, seed: int | None) -> None:
        self._rng = np.random.default_rng(seed)

    # ------------------------------------------------------------------------------------------
    def plan(self, observation: Observation) -> GraspSet:
        cfg = self.config
        T = np.asarray(observation.T_world_camera, dtype=np.float64)
        # Down to 1 cm below the table top: the height map needs the table points to see free cells.
        box = replace(observation.workspace, z_min_m=-_TABLE_MARGIN_M)
        pts_world = workspace_points(observation, box)
        if len(pts_world) == 0:
            return GraspSet.empty()
        is_obj = pts_world[:, 2] >= cfg.table_z
        hmap = _HeightMap(pts_world[is_obj], pts_world[~is_obj], box, cfg.voxel)
        if not hmap.occupied.any():
            return GraspSet.empty()

        # Visible object points (voxelised, normals towards the camera), kept where the height map
        # agrees there is an object (drops isolated noise), plus the footprint walls.
        vis = voxel_down_sample(pts_world[is_obj], cfg.voxel)
        vis = vis[hmap.occupied_at(vis)]
        vis_n = estimate_normals(vis, radius=2.5 * cfg.voxel, max_nn=30, camera_location=T[:3, 3])
        wall, wall_n, wall_conf = hmap.walls()
        cloud = np.concatenate([vis, wall])
        normals = np.concatenate([vis_n, wall_n])
        conf = np.concatenate([np.ones(len(vis)), wall_conf])
        if len(cloud) < 2:
            return GraspSet.empty()

        from scipy.spatial import cKDTree

        tree = cKDTree(cloud)
        p1, p2, i1, i2, q_anti = self._contact_pairs(cloud, normals, tree, hmap)
        if len(p1) == 0:
            return GraspSet.empty()

        top = hmap.top_between(p1, p2)
        cand = grasps_from_contact_pairs(
            p1, p2, self.geometry, tilt_angles(cfg.num_approaches, cfg.max_tilt_deg),
            width_margin_m=cfg.width_margin, max_width_m=cfg.max_width,
            table_clearance_m=cfg.table_clearance, top_z=top,
        )
        if len(cand) == 0:
            return GraspSet.empty()
        mid = ((p1 + p2) / 2)[cand.pair]
        q_central = hmap.centrality(mid)
        q_obs = (conf[i1] * conf[i2])[cand.pair]
        pre = (
            _W_ANTIPODAL * q_anti[cand.pair] + _W_VERTICAL * cand.verticality
            + _W_CENTRAL * q_central + _W_OBSERVED * q_obs + _W_NARROW * (1.0 - cand.widths / cfg.max_width)
        )
        order = np.argsort(-pre, kind="stable")[: cfg.max_checked]
        footprint = hmap.label_at(mid[order])
        world = GraspSet.from_components(
            scores=pre[order], widths=cand.widths[order], depths=cand.depths[order],
            rotations=cand.rotations[order], translations=cand.translations[order],
            heights=self.geometry.height_m,
        )

        checker = GripperCollisionChecker(cloud, voxel_size=None, geometry=self.geometry, spacing_m=cfg.voxel)
        counts = checker.region_counts(world, cfg.approach_dist)
        hits = counts["fingers"] + counts["bottom"] + counts["shift"]
        free = (hits <= cfg.max_collision_points) & (counts["palm"] <= cfg.max_palm_points)
        free &= ~table_collision_mask(world, np.eye(4), self.geometry)
        if not free.any():
            return GraspSet.empty()
        world, footprint = world[np.flatnonzero(free)], footprint[free]
        fat = checker.region_counts(
            world, cfg.approach_dist, finger_width_m=self.geometry.finger_width_m + 0.006, include_palm=False
        )
        q_clear = 1.0 / (1.0 + fat["fingers"] / 4.0)
        arr = world.array.copy()
        arr[:, 0] = arr[:, 0] + _W_CLEARANCE * q_clear
        grasps = GraspSet(arr[diverse_top_k(arr[:, 0], footprint, cfg.top_k)])
        log.debug(
            "antipodal: %d visible + %d wall points, %d pairs, %d candidates, %d checked, %d collision-free",
            len(vis), len(wall), len(p1), len(cand), len(order), len(world),
        )
        return grasps.transformed(np.linalg.inv(T))

    # ------------------------------------------------------------------------------------------
    def _contact_pairs(self, cloud, normals, tree, hmap):
        """Sample contacts and march across the object for their antipodal partners."""
        cfg = self.config
        cos_cone = np.cos(np.arctan(cfg.friction_coef))
        # Contacts on faces that a horizontal-ish closing axis can squeeze (not the tops).
        candidates = np.flatnonzero(np.abs(normals[:, 2]) < 0.75)
        if candidates.size == 0:
            return (np.zeros((0, 3)),) * 2 + (np.zeros(0, int),) * 2 + (np.zeros(0),)
        n_pick = min(cfg.num_samples, candidates.size)
        idx = np.sort(self._rng.choice(candidates, size=n_pick, replace=False))
        c, n = cloud[idx], normals[idx]

        step = cfg.voxel / 2
        max_pair = cfg.max_width - cfg.width_margin
        s = np.arange(1.5 * cfg.voxel, max_pair + 1e-9, step)
        q = c[:, None, :] - s[None, :, None] * n[:, None, :]  # S x K x 3
        # The 4 nearest points of each probe: the first exit across the object, and its neighbours, so
        # the best-aligned partner near the exit wins over whichever point happens to be closest.
        nn = 4
        dist, j = tree.query(q.reshape(-1, 3), k=nn, distance_upper_bound=cfg.voxel)
        shape = (len(idx), len(s) * nn)
        hit = np.isfinite(dist).reshape(shape)
        j = np.where(hit, j.reshape(shape), 0)
        d = cloud[j] - c[:, None, :]
        dn = np.linalg.norm(d, axis=2)
        y = d / np.maximum(dn, 1e-12)[..., None]
        cos1 = -np.einsum("skd,sd->sk", y, n)  # (-n1) . y
        cos2 = np.einsum("skd,skd->sk", normals[j], y)  # n2 . y
        valid = hit & (dn > cfg.voxel) & (dn <= max_pair) & (cos1 >= cos_cone) & (cos2 >= cos_cone)
        has = valid.any(axis=1)
        rows = np.flatnonzero(has)
        # Exit window: from the first valid probe to two voxels past it.
        first_s = s[np.argmax(valid, axis=1) // nn]
        s_of = np.repeat(s, nn)
        window = valid & (s_of[None, :] <= first_s[:, None] + 2 * cfg.voxel)
        quality = np.where(window, np.minimum(cos1, cos2), -np.inf)
        k = np.argmax(quality, axis=1)[rows]
        i1, i2 = idx[rows], j[rows, k]
        p1, p2 = cloud[i1], cloud[i2]
        inside = hmap.segment_inside(p1, p2)
        keep = inside >= 0.8
        c1, c2 = cos1[rows, k][keep], cos2[rows, k][keep]
        q_anti = (np.minimum(c1, c2) - cos_cone) / (1 - cos_cone)
        return p1[keep], p2[keep], i1[keep], i2[keep], np.clip(q_anti, 0.0, 1.0)


class _HeightMap:
    """World-xy grid over the workspace: object footprint, top heights, observed-free table cells."""

    def __init__(self, obj: np.ndarray, table: np.ndarray, box: Workspace, cell: float) -> None:
        from scipy import ndimage

        self.cell = cell
        self.origin = np.array(box.center_xy) - box.half_extent_m
        self.n = int(np.ceil(2 * box.half_extent_m / cell))
        n = self.n
        oi = self._flat(obj)
        count = np.bincount(oi, minlength=n * n).reshape(n, n)
        top = np.full(n * n, -np.inf)
        np.maximum.at(top, oi, obj[:, 2])
        top = top.reshape(n, n)
        self.free = np.bincount(self._flat(table), minlength=n * n).reshape(n, n) > 0
        self._obj_xy, self._obj_cell = obj[:, :2], oi

        occ = count >= _MIN_POINTS_PER_CELL
        labels, num = ndimage.label(occ, structure=np.ones((3, 3)))
        sizes = np.bincount(labels.ravel(), minlength=num + 1)
        occ &= sizes[labels] >= _MIN_CELLS_PER_OBJECT
        occ = ndimage.binary_fill_holes(ndimage.binary_closing(occ, structure=_CROSS)) | occ
        measured = np.where(occ & np.isfinite(top), top, 0.0)
        filled = ndimage.maximum_filter(measured, size=5)
        self.top = np.where(occ, np.where(np.isfinite(top) & (measured > 0), measured, filled), 0.0)
        self.occupied = occ
        self.labels, num = ndimage.label(occ, structure=np.ones((3, 3)))
        self._objects(num)

    def _flat(self, p: np.ndarray) -> np.ndarray:
        ij = np.floor((p[:, :2] - self.origin) / self.cell).astype(np.int64)
        ij = np.clip(ij, 0, self.n - 1)
        return ij[:, 0] * self.n + ij[:, 1]

    def _ij(self, p: np.ndarray):
        ij = np.clip(np.floor((p[..., :2] - self.origin) / self.cell).astype(np.int64), 0, self.n - 1)
        return ij[..., 0], ij[..., 1]

    def _objects(self, num: int) -> None:
        """Per footprint component: centroid and half-length along its major axis (metres)."""
        lab = self.labels.ravel()
        ii, jj = np.divmod(np.arange(lab.size), self.n)
        xy = self.origin + (np.stack([ii, jj], axis=1) + 0.5) * self.cell
        w = np.bincount(lab, minlength=num + 1).astype(float)
        w[0] = 1.0
        mx = np.bincount(lab, xy[:, 0], minlength=num + 1) / w
        my = np.bincount(lab, xy[:, 1], minlength=num + 1) / w
        dx, dy = xy[:, 0] - mx[lab], xy[:, 1] - my[lab]
        sxx = np.bincount(lab, dx * dx, minlength=num + 1) / w
        syy = np.bincount(lab, dy * dy, minlength=num + 1) / w
        sxy = np.bincount(lab, dx * dy, minlength=num + 1) / w
        lam = (sxx + syy) / 2 + np.sqrt(((sxx - syy) / 2) ** 2 + sxy**2)
        self.centroid = np.stack([mx, my], axis=1)
        self.half_length = np.sqrt(3.0 * lam) + self.cell  # uniform bar: var = L^2 / 12, half = sqrt(3 var)

    def occupied_at(self, p: np.ndarray) -> np.ndarray:
        i, j = self._ij(p)
        return self.occupied[i, j]

    def label_at(self, p: np.ndarray) -> np.ndarray:
        """Footprint component under each point (0: none)."""
        i, j = self._ij(p)
        return self.labels[i, j]

    def centrality(self, p: np.ndarray) -> np.ndarray:
        """1 at a footprint's centroid, falling to 0 at its ends."""
        i, j = self._ij(p)
        lab = self.labels[i, j]
        dist = np.linalg.norm(p[:, :2] - self.centroid[lab], axis=1)
        return np.where(lab > 0, np.clip(1.0 - dist / self.half_length[lab], 0.0, 1.0), 0.0)

    def segment_inside(self, p1: np.ndarray, p2: np.ndarray, samples: int = 7) -> np.ndarray:
        """Fraction of points between the contacts lying inside one footprint, under its top."""
        f = np.linspace(0.15, 0.85, samples)
        q = p1[:, None, :] + f[None, :, None] * (p2 - p1)[:, None, :]
        i, j = self._ij(q)
        inside = self.occupied[i, j] & (self.top[i, j] >= q[..., 2] - self.cell)
        lab = self.labels[i, j]
        same = lab == lab[:, samples // 2 : samples // 2 + 1]
        return (inside & same).mean(axis=1)

    def top_between(self, p1: np.ndarray, p2: np.ndarray) -> np.ndarray:
        """Highest footprint top under the segment between the contacts (m)."""
        f = np.linspace(0.0, 1.0, 7)
        q = p1[:, None, :] + f[None, :, None] * (p2 - p1)[:, None, :]
        i, j = self._ij(q)
        return np.max(self.top[i, j], axis=1)

    def _reach(self, bi, bj, centre, normal) -> np.ndarray:
        """How far (m, within +-half a cell) the object points of each boundary cell reach along ``normal``."""
        slot = np.full(self.n * self.n, -1, dtype=np.int64)
        slot[bi * self.n + bj] = np.arange(bi.size)
        k = slot[self._obj_cell]
        on = k >= 0
        reach = np.full(bi.size, -np.inf)
        np.maximum.at(reach, k[on], np.einsum("ij,ij->i", self._obj_xy[on] - centre[k[on]], normal[k[on]]))
        half = 0.5 * self.cell
        return np.where(np.isfinite(reach), np.clip(reach, -half, half), half)

    def walls(self):
        """Points on the footprint boundary at ``_WALL_LEVELS`` of the local height, with horizontal
        outward normals from a local line fit, and a confidence: line-fit linearity, halved where the
        cell beyond the wall was not seen as free table (occluded)."""
        from scipy import ndimage

        occ = self.occupied
        boundary = occ & ~ndimage.binary_erosion(occ, structure=_CROSS, border_value=0)
        bi, bj = np.nonzero(boundary)
        if bi.size == 0:
            return np.zeros((0, 3)), np.zeros((0, 3)), np.zeros(0)
        centre = self.origin + (np.stack([bi, bj], axis=1) + 0.5) * self.cell
        slot = np.full((self.n, self.n), -1, dtype=np.int64)
        slot[bi, bj] = np.arange(bi.size)
        # First guess of the outward normal: minus the gradient of the smoothed footprint.
        smooth = ndimage.gaussian_filter(occ.astype(float), 1.0)
        gi, gj = np.gradient(smooth)
        n0 = -np.stack([gi[bi, bj], gj[bi, bj]], axis=1)
        n0 /= np.maximum(np.linalg.norm(n0, axis=1, keepdims=True), 1e-12)
        edge0 = centre + self._reach(bi, bj, centre, n0)[:, None] * n0
        # Refined normal: a line fit through the wall points of the 5 x 5 neighbourhood whose first
        # guesses agree with this cell's within 35 degrees, so the wall across a corner does not tilt
        # the fit (small objects have walls only a few cells long).
        off = np.arange(-2, 3)
        oi, oj = np.meshgrid(off, off, indexing="ij")
        ni, nj = bi[:, None] + oi.ravel(), bj[:, None] + oj.ravel()  # B x 25
        inside = (ni >= 0) & (ni < self.n) & (nj >= 0) & (nj < self.n)
        nb = np.where(inside, slot[np.clip(ni, 0, self.n - 1), np.clip(nj, 0, self.n - 1)], -1)
        w = (nb >= 0) & (np.einsum("bkd,bd->bk", n0[np.maximum(nb, 0)], n0) >= np.cos(np.deg2rad(35)))
        w = w.astype(float)
        pts = edge0[np.maximum(nb, 0)]  # B x 25 x 2
        # A cell with no agreeing neighbour (degenerate normal) keeps its own normal below (use_fit);
        # the clamp only keeps its unused statistics finite.
        cnt = np.maximum(w.sum(axis=1), 1.0)
        mean = np.einsum("bk,bkd->bd", w, pts) / cnt[:, None]
        dev = pts - mean[:, None, :]
        sii = np.einsum("bk,bk->b", w, dev[..., 0] ** 2) / cnt
        sjj = np.einsum("bk,bk->b", w, dev[..., 1] ** 2) / cnt
        sij = np.einsum("bk,bk->b", w, dev[..., 0] * dev[..., 1]) / cnt
        theta = 0.5 * np.arctan2(2 * sij, sii - sjj)  # direction of the wall
        normal = np.stack([-np.sin(theta), np.cos(theta)], axis=1)
        normal *= np.sign(np.einsum("ij,ij->i", normal, n0) + 1e-12)[:, None]
        spread = np.sqrt(((sii - sjj) / 2) ** 2 + sij**2)
        lam_max, lam_min = (sii + sjj) / 2 + spread, (sii + sjj) / 2 - spread
        linearity = np.clip(1.0 - lam_min / np.maximum(lam_max, 1e-12), 0.0, 1.0)
        use_fit = (cnt >= 3) & (linearity > 0.5)
        normal = np.where(use_fit[:, None], normal, n0)
        linearity = np.where(use_fit, linearity, 0.5)
        # The wall sits at the outermost object point of the cell along the normal (half a cell out
        # where the cell holds no point), not at the cell's outer edge: up to a cell less width error.
        edge = centre + self._reach(bi, bj, centre, normal)[:, None] * normal
        beyond_i, beyond_j = self._ij(centre + 1.5 * self.cell * normal)
        seen = self.free[beyond_i, beyond_j] & ~occ[beyond_i, beyond_j]
        conf = linearity * np.where(seen, 1.0, 0.5)
        local_top = ndimage.maximum_filter(self.top, size=5)[bi, bj]

        levels = np.asarray(_WALL_LEVELS)
        z = np.maximum(local_top[:, None] * levels[None, :], 0.002)  # L per wall cell
        nl = len(levels)
        pts = np.concatenate([np.repeat(edge, nl, axis=0), z.reshape(-1, 1)], axis=1)
        nrm = np.concatenate([np.repeat(normal, nl, axis=0), np.zeros((len(pts), 1))], axis=1)
        return pts, nrm, np.repeat(conf, nl)


_CROSS = np.array([[0, 1, 0], [1, 1, 1], [0, 1, 0]], dtype=bool)
