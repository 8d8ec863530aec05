"""Point clouds from depth frames, and the gripper-versus-cloud collision test analytic policies share.

* :func:`depth_to_points`: depth image -> organised H x W x 3 cloud in the camera frame (OpenCV), NaN
  where the camera returned nothing, back-projected as GraspNet's ``create_point_cloud_from_depth_image``
  does (research/grasp_models.md §1): ``x = (u - cx) z / fx``, ``y = (v - cy) z / fy``.
* :func:`workspace_mask` / :func:`crop_workspace` / :func:`workspace_points`: keep the points inside a
  :class:`grasp_bench.workspace.Workspace` (world frame, z up, table top at z = 0); ``workspace_points``
  crops with the observation's own ``observation.workspace`` unless told otherwise.
* :func:`voxel_down_sample` and :func:`estimate_normals`: Open3D, normals turned towards the camera.
* :class:`GripperCollisionChecker`: graspnetAPI's ``ModelFreeCollisionDetector`` regions (fingers,
  bottom, approach-shift box, all within the finger height; research/grasp_models.md §7) on a voxelised
  cloud, plus an optional palm box for the Franka Hand, vectorised over (grasp, nearby point) pairs.
* :func:`table_collision_mask`: fingers or palm below the table plane.

All grasp geometry follows ``grasp_bench.grasp``: gripper frame x = approach, y = closing, z = height; the
fingers occupy ``depth - finger_length < x < depth`` of the grasp frame.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from grasp_bench.errors import ConfigError
from grasp_bench.grasp import GraspSet
from grasp_bench.observation import CameraIntrinsics
from grasp_bench.open3d_loader import load_open3d
from grasp_bench.workspace import Workspace

__all__ = [
    "FRANKA_HAND",
    "GRASPNET_GRIPPER",
    "GripperCollisionChecker",
    "GripperGeometry",
    "crop_workspace",
    "depth_to_points",
    "estimate_normals",
    "load_gripper_geometry",
    "lowest_gripper_z",
    "table_collision_mask",
    "transform_points",
    "voxel_down_sample",
    "workspace_mask",
    "workspace_pixel_bounds",
    "workspace_points",
]


# ---------------------------------------------------------------------------------------------------
# Depth -> points
# ---------------------------------------------------------------------------------------------------
def depth_to_points(depth: np.ndarray, intrinsics: CameraIntrinsics) -> np.ndarray:
    """Organised cloud (H x W x 3 float32, camera frame, metres); NaN where depth is 0, negative or not finite."""
    depth = np.asarray(depth, dtype=np.float32)
    if depth.shape != (intrinsics.height, intrinsics.width):
        raise ConfigError(
            f"depth image is {depth.shape} but the intrinsics describe a {intrinsics.height} x "
            f"{intrinsics.width} image; pass the intrinsics the frame was rendered with"
        )
    valid = np.isfinite(depth) & (depth > 0)
    z = np.where(valid, depth, np.float32(np.nan))
    u = (np.arange(intrinsics.width, dtype=np.float32) - np.float32(intrinsics.cx)) / np.float32(intrinsics.fx)
    v = (np.arange(intrinsics.height, dtype=np.float32) - np.float32(intrinsics.cy)) / np.float32(intrinsics.fy)
    points = np.empty(depth.shape + (3,), dtype=np.float32)
    points[..., 0] = z * u[None, :]
    points[..., 1] = z * v[:, None]
    points[..., 2] = z
    return points


def transform_points(T: np.ndarray, points: np.ndarray) -> np.ndarray:
    """Apply the 4 x 4 pose ``T`` to points of shape (..., 3); NaN stays NaN."""
    T = np.asarray(T, dtype=np.float64)
    pts = np.asarray(points)
    dtype = pts.dtype if np.issubdtype(pts.dtype, np.floating) else np.float64
    # Column by column: numpy's matmul with a 3-wide inner dimension is several times slower.
    x, y, z = pts[..., 0], pts[..., 1], pts[..., 2]
    out = np.empty(pts.shape, dtype=dtype)
    for i in range(3):
        out[..., i] = x * T[i, 0] + y * T[i, 1] + z * T[i, 2] + T[i, 3]
    return out


def workspace_mask(points_camera: np.ndarray, T_world_camera: np.ndarray, box: Workspace = Workspace()) -> np.ndarray:
    """Which camera-frame points (..., 3) fall inside ``box`` once moved into the world by ``T_world_camera``."""
    return box.contains(transform_points(T_world_camera, points_camera))


def crop_workspace(
    points_camera: np.ndarray, T_world_camera: np.ndarray, box: Workspace = Workspace()
) -> np.ndarray:
    """The camera-frame points (N x 3, from an organised or flat cloud) that lie inside ``box``."""
    pts = np.asarray(points_camera).reshape(-1, 3)
    return pts[workspace_mask(pts, T_world_camera, box)]


def workspace_pixel_bounds(
    intrinsics: CameraIntrinsics, T_world_camera: np.ndarray, box: Workspace = Workspace()
) -> tuple[int, int, int, int]:
    """Pixel rectangle ``(u0, u1, v0, v1)`` (half-open) that contains the image of ``box``: its eight
    corners projected, clipped to the image. The whole image if a corner lies behind the camera."""
    cx, cy = box.center_xy
    h = box.half_extent_m
    corners = np.array(
        [[cx + sx * h, cy + sy * h, z] for sx in (-1, 1) for sy in (-1, 1) for z in (box.z_min_m, box.z_max_m)]
    )
    cam = transform_points(np.linalg.inv(np.asarray(T_world_camera, dtype=np.float64)), corners)
    W, H = intrinsics.width, intrinsics.height
    if np.any(cam[:, 2] <= 1e-6):
        return 0, W, 0, H
    u = intrinsics.fx * cam[:, 0] / cam[:, 2] + intrinsics.cx
    v = intrinsics.fy * cam[:, 1] / cam[:, 2] + intrinsics.cy
    u0, u1 = int(np.clip(np.floor(u.min()) - 1, 0, W)), int(np.clip(np.ceil(u.max()) + 2, 0, W))
    v0, v1 = int(np.clip(np.floor(v.min()) - 1, 0, H)), int(np.clip(np.ceil(v.max()) + 2, 0, H))
    return u0, u1, v0, v1


def workspace_points(observation, box: Workspace | None = None) -> np.ndarray:
    """World-frame points (N x 3 float64) of an Observation's depth returns that fall inside ``box``
    (default: the observation's own ``workspace``), in row-major pixel order. Only the pixel rectangle
    that can see the box is back-projected."""
    if box is None:
        box = getattr(observation, "workspace", None) or Workspace()
    intr = observation.intrinsics
    depth = np.asarray(observation.depth, dtype=np.float32)
    if depth.shape != (intr.height, intr.width):
        raise ConfigError(
            f"depth image is {depth.shape} but the intrinsics describe a {intr.height} x {intr.width} image"
        )
    T = np.asarray(observation.T_world_camera, dtype=np.float64)
    u0, u1, v0, v1 = workspace_pixel_bounds(intr, T, box)
    sub = depth[v0:v1, u0:u1]
    valid = np.isfinite(sub) & (sub > 0)
    vv, uu = np.nonzero(valid)
    z = sub[valid].astype(np.float64)
    cam = np.stack(
        [(uu + u0 - intr.cx) / intr.fx * z, (vv + v0 - intr.cy) / intr.fy * z, z], axis=1
    )
    world = transform_points(T, cam)
    return world[box.contains(world)]


def voxel_down_sample(points: np.ndarray, voxel_size: float) -> np.ndarray:
    """Open3D voxel-grid down-sampling (one centroid per occupied voxel), rows sorted by x, then y, then z,
    so the order does not depend on Open3D's hash map or the input order. Returns float64 N' x 3."""
    o3d = load_open3d()

    if not voxel_size > 0:
        raise ConfigError(f"voxel_size must be positive, got {voxel_size!r}")
    pts = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    pts = pts[np.all(np.isfinite(pts), axis=1)]
    if len(pts) == 0:
        return np.zeros((0, 3))
    cloud = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(pts))
    out = np.asarray(cloud.voxel_down_sample(float(voxel_size)).points)
    keys = np.round(out, 9)  # centroids of distinct voxels differ far more than summation round-off
    return out[np.lexsort(keys.T[::-1])]


def estimate_normals(
    points: np.ndarray,
    radius: float,
    max_nn: int = 30,
    camera_location: np.ndarray | tuple[float, float, float] = (0.0, 0.0, 0.0),
) -> np.ndarray:
    """Unit normals (N x 3) by Open3D's local PCA over neighbours within ``radius`` (at most ``max_nn``),
    each flipped to face ``camera_location`` (given in the points' frame; the origin for camera-frame points)."""
    o3d = load_open3d()

    pts = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    if len(pts) == 0:
        return np.zeros((0, 3))
    cloud = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(pts))
    cloud.estimate_normals(o3d.geometry.KDTreeSearchParamHybrid(radius=float(radius), max_nn=int(max_nn)))
    normals = np.asarray(cloud.normals).copy()
    # Flip by hand rather than with orient_normals_towards_camera_location, to keep the rule explicit.
    to_camera = np.asarray(camera_location, dtype=np.float64).reshape(1, 3) - pts
    flip = np.einsum("ij,ij->i", normals, to_camera) < 0
    normals[flip] *= -1.0
    return normals


# ---------------------------------------------------------------------------------------------------
# Gripper geometry and collision tests
# ---------------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class GripperGeometry:
    """Boxes of a parallel-jaw gripper in its grasp frame (x approach, y closing, z height), metres.

    The fingers are ``finger_length_m`` long behind the fingertips and ``finger_width_m`` thick along y
    outside the opening; graspnetAPI's ModelFreeCollisionDetector adds a bottom plate one finger width
    thick behind the fingers and an approach-shift box behind that (research/grasp_models.md §7). A
    palm box (half sizes > 0) stands for a hand body much wider than the fingers' span.
    """

    finger_width_m: float = 0.01
    """Finger thickness along the closing axis (graspnetAPI: 0.01)."""
    finger_length_m: float = 0.06
    """Finger length along the approach axis (graspnetAPI: 0.06)."""
    height_m: float = 0.02
    """Finger extent along the height axis written into GraspSet rows (GraspNet: 0.02)."""
    pad_length_m: float = 0.02
    """Length of the contact pad behind the fingertip; policies centre it on the contacts."""
    pad_height_m: float = 0.02
    """Extent of the contact pad along the height axis (its corners are the hand's lowest points)."""
    palm_depth_m: float = 0.0
    """Palm extent along the approach axis behind the fingers; 0 = no palm box."""
    palm_half_width_m: float = 0.0
    """Palm half extent along the closing axis."""
    palm_half_height_m: float = 0.0
    """Palm half extent along the height axis."""

    @property
    def has_palm(self) -> bool:
        return self.palm_depth_m > 0 and self.palm_half_width_m > 0 and self.palm_half_height_m > 0


GRASPNET_GRIPPER = GripperGeometry()
"""The gripper graspnetAPI's ModelFreeCollisionDetector assumes (no palm)."""

def load_gripper_geometry(path) -> GripperGeometry:
    """A GripperGeometry from a JSON file of its fields (metres; keys ``about`` and ``sources`` are notes)."""
    import json
    from dataclasses import fields
    from pathlib import Path

    data = json.loads(Path(path).read_text(encoding="utf-8"))
    known = {f.name for f in fields(GripperGeometry)}
    unknown = set(data) - known - {"about", "sources"}
    if unknown:
        raise ConfigError(f"{path}: unknown gripper fields {sorted(unknown)}; known: {sorted(known)}")
    return GripperGeometry(**{k: float(v) for k, v in data.items() if k in known})


def _franka_hand() -> GripperGeometry:
    from grasp_bench.paths import robots_dir

    return load_gripper_geometry(robots_dir() / "fr3" / "franka_hand.json")


# The numbers and their sources live in robots/fr3/franka_hand.json, with the robot they describe.
FRANKA_HAND = _franka_hand()
"""The FR3's Franka Hand (fingers, pads and palm)."""


def _grasp_arrays(grasps: GraspSet):
    return (
        grasps.translations,
        grasps.rotations,
        grasps.depths,
        grasps.widths,
        grasps.heights,
    )


class GripperCollisionChecker:
    """Gripper-versus-scene test on one cloud: graspnetAPI's ModelFreeCollisionDetector regions.

    ``points`` are in the frame of the grasps that will be tested (the camera frame for a policy's
    GraspSet). With ``voxel_size`` set the cloud is voxel-down-sampled first, as upstream does, and a
    grasp collides when the points in its finger, bottom and approach-shift boxes, divided by those boxes'
    volume in voxels, exceed ``collision_thresh`` (upstream's "IoU"; GSNet's test uses voxel 0.01,
    approach 0.05, threshold 0.01). With ``voxel_size=None`` the points are used as given and
    ``spacing_m`` sets the voxel volume of that ratio (use ``collision_thresh=0`` to reject any contact).
    A palm box, if the geometry has one, collides when it holds more than ``palm_max_points`` points.
    """

    def __init__(
        self,
        points: np.ndarray,
        voxel_size: float | None = 0.005,
        geometry: GripperGeometry = GRASPNET_GRIPPER,
        spacing_m: float | None = None,
    ) -> None:
        from scipy.spatial import cKDTree

        pts = np.asarray(points, dtype=np.float64).reshape(-1, 3)
        pts = pts[np.all(np.isfinite(pts), axis=1)]
        if voxel_size is not None:
            pts = voxel_down_sample(pts, voxel_size)
        self.points = pts
        self.geometry = geometry
        self.voxel_size = float(voxel_size if voxel_size is not None else (spacing_m or 0.005))
        self._tree = cKDTree(pts) if len(pts) else None

    # -- per-region point counts ------------------------------------------------------------------
    def region_counts(
        self,
        grasps: GraspSet,
        approach_dist: float = 0.05,
        finger_width_m: float | None = None,
        include_palm: bool = True,
    ) -> dict[str, np.ndarray]:
        """Points per grasp in each region: ``fingers`` (both), ``bottom``, ``shift``, ``palm``, ``inner``
        (between the fingers, the closing region). ``finger_width_m`` overrides the geometry's (to probe
        clearance with fattened fingers); ``include_palm=False`` skips the palm (its count stays 0)."""
        g = self.geometry
        fw = float(g.finger_width_m if finger_width_m is None else finger_width_m)
        L = g.finger_length_m
        approach_dist = max(float(approach_dist), fw)  # upstream: approach_dist = max(approach_dist, finger_width)
        m = len(grasps)
        names = ("fingers", "bottom", "shift", "palm", "inner")
        counts = {k: np.zeros(m, dtype=np.int64) for k in names}
        if m == 0 or self._tree is None:
            return counts
        t, R, d, w, h = _grasp_arrays(grasps)

        # The finger, bottom, shift and inner regions tile one box; the palm is a second box.
        eps = 1e-9
        span = w / 2 + fw + eps
        lo = np.stack([d - L - fw - approach_dist - eps, -span, -h / 2 - eps], axis=1)
        hi = np.stack([d + eps, span, h / 2 + eps], axis=1)
        gi, local = self._points_in_boxes(t, R, lo, hi)
        x, y, z = local[:, 0], np.abs(local[:, 1]), np.abs(local[:, 2])
        dg, wg, hg = d[gi], w[gi] / 2, h[gi] / 2
        in_h = z < hg
        in_span = y < wg + fw
        finger_x = (x > dg - L) & (x < dg)
        regions = {
            "fingers": in_h & finger_x & (y > wg) & in_span,
            "bottom": in_h & in_span & (x <= dg - L) & (x > dg - L - fw),
            "shift": in_h & in_span & (x <= dg - L - fw) & (x > dg - L - fw - approach_dist),
            "inner": in_h & finger_x & (y <= wg),
        }
        for name, mask in regions.items():
            counts[name] = np.bincount(gi[mask], minlength=m)
        if g.has_palm and include_palm:
            lo = np.stack(
                np.broadcast_arrays(d - L - g.palm_depth_m, -g.palm_half_width_m, -g.palm_half_height_m), axis=1
            )
            hi = np.stack(np.broadcast_arrays(d - L + eps, g.palm_half_width_m, g.palm_half_height_m), axis=1)
            gi, local = self._points_in_boxes(t, R, lo, hi)
            counts["palm"] = np.bincount(gi[local[:, 0] > (d - L - g.palm_depth_m)[gi]], minlength=m)
        return counts

    _PIECE_M = 0.04  # boxes are queried in pieces about this large, so bounding spheres stay tight

    def _points_in_boxes(self, t, R, lo, hi):
        """(grasp index, grasp-frame coordinates) of the cloud points inside each grasp's box
        ``lo <= p < hi`` (M x 3 grasp-frame corners). The box is cut into a grid of pieces, each queried
        with its own bounding sphere; a point is kept only by the piece that contains it, so no point
        is reported twice and no Python loop runs over points."""
        from scipy.spatial import cKDTree

        extent = hi - lo
        splits = np.maximum(np.ceil(extent.max(axis=0) / self._PIECE_M).astype(int), 1)
        step = extent / splits
        radius = np.linalg.norm(step, axis=1) / 2
        out_g, out_l = [], []
        for a in range(splits[0]):
            for b in range(splits[1]):
                for c in range(splits[2]):
                    p_lo = lo + step * np.array([a, b, c])
                    centre = t + np.einsum("mij,mj->mi", R, p_lo + step / 2)
                    pairs = cKDTree(centre).sparse_distance_matrix(self._tree, float(radius.max()), output_type="ndarray")
                    gi = pairs["i"].astype(np.intp)
                    keep = pairs["v"] <= radius[gi]
                    gi, pj = gi[keep], pairs["j"][keep].astype(np.intp)
                    local = np.einsum("nk,nkj->nj", self.points[pj] - t[gi], R[gi])
                    rel = local - p_lo[gi]
                    own = np.all((rel >= 0) & (rel < step[gi]), axis=1)
                    out_g.append(gi[own])
                    out_l.append(local[own])
        return np.concatenate(out_g), np.concatenate(out_l)

    def collision_ratio(self, grasps: GraspSet, approach_dist: float = 0.05, counts: dict | None = None) -> np.ndarray:
        """Upstream's IoU: points in fingers + bottom + shift over those boxes' volume in voxels."""
        g = self.geometry
        fw = g.finger_width_m
        approach_dist = max(float(approach_dist), fw)
        counts = counts if counts is not None else self.region_counts(grasps, approach_dist)
        h, w = grasps.heights, grasps.widths
        v3 = self.voxel_size**3
        volume = (
            2 * h * g.finger_length_m * fw + h * (w + 2 * fw) * fw + h * (w + 2 * fw) * approach_dist
        ) / v3
        hits = counts["fingers"] + counts["bottom"] + counts["shift"]
        return hits / (volume + 1e-6)

    def detect(
        self,
        grasps: GraspSet,
        approach_dist: float = 0.05,
        collision_thresh: float = 0.01,
        palm_max_points: int = 0,
    ) -> np.ndarray:
        """Boolean mask, True where a grasp's gripper collides with the cloud."""
        counts = self.region_counts(grasps, approach_dist)
        collide = self.collision_ratio(grasps, approach_dist, counts) > collision_thresh
        if self.geometry.has_palm:
            collide |= counts["palm"] > palm_max_points
        return collide

    def empty(self, grasps: GraspSet, min_points: int = 1) -> np.ndarray:
        """True where fewer than ``min_points`` points lie between the fingers (nothing would be grasped)."""
        return self.region_counts(grasps)["inner"] < min_points


def _gripper_corners(grasps: GraspSet, geometry: GripperGeometry) -> np.ndarray:
    """Corners (M x K x 3, the grasps' frame) of both fingers and, if any, the palm."""
    t, R, d, w, h = _grasp_arrays(grasps)
    m = len(grasps)
    fw, L = geometry.finger_width_m, geometry.finger_length_m
    # Local corners: x in {d - L, d}, |y| in {w/2, w/2 + fw} on both sides, z = +-h/2.
    xs = np.stack([d - L, d], axis=1)  # M x 2
    ys = np.stack([-(w / 2 + fw), -w / 2, w / 2, w / 2 + fw], axis=1)  # M x 4
    zs = np.stack([-h / 2, h / 2], axis=1)  # M x 2
    local = [
        np.stack(np.broadcast_arrays(xs[:, :, None, None], ys[:, None, :, None], zs[:, None, None, :]), axis=-1).reshape(m, -1, 3)
    ]
    if geometry.has_palm:
        px = np.stack([d - L, d - L - geometry.palm_depth_m], axis=1)
        py = np.tile([-geometry.palm_half_width_m, geometry.palm_half_width_m], (m, 1))
        pz = np.tile([-geometry.palm_half_height_m, geometry.palm_half_height_m], (m, 1))
        local.append(
            np.stack(np.broadcast_arrays(px[:, :, None, None], py[:, None, :, None], pz[:, None, None, :]), axis=-1).reshape(m, -1, 3)
        )
    local = np.concatenate(local, axis=1)
    return np.einsum("mij,mkj->mki", R, local) + t[:, None, :]


def lowest_gripper_z(grasps: GraspSet, T_world_camera: np.ndarray, geometry: GripperGeometry = FRANKA_HAND) -> np.ndarray:
    """World height (m) of the lowest corner of each grasp's finger (and palm) boxes."""
    if len(grasps) == 0:
        return np.zeros(0)
    corners = _gripper_corners(grasps, geometry)
    T = np.asarray(T_world_camera, dtype=np.float64)
    z_world = np.einsum("j,mkj->mk", T[2, :3], corners) + T[2, 3]
    return z_world.min(axis=1)


def table_collision_mask(
    grasps: GraspSet,
    T_world_camera: np.ndarray,
    geometry: GripperGeometry = FRANKA_HAND,
    tolerance_m: float = 0.0,
) -> np.ndarray:
    """True where a finger (or palm) corner of a camera-frame grasp goes below the table top (world z = 0)
    by more than ``tolerance_m``."""
    return lowest_gripper_z(grasps, T_world_camera, geometry) < -float(tolerance_m)
