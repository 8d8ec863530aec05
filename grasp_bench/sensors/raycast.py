"""CPU ray-cast renderer (Open3D's Embree-backed ``RaycastingScene``): depth, shaded RGB, segmentation.

Pixel convention (OpenCV's): integer pixel coordinates name pixel centres, so the ray of pixel (u, v) is
K^-1 [u, v, 1] and a camera-frame point P lands in the pixel nearest to K P / P_z. A point on the optical
axis projects onto (cx, cy) exactly as ``cv2.projectPoints`` would put it; no half-pixel shift is applied.
(Open3D's own ``RaycastingScene.create_rays_pinhole`` samples u + 0.5, which would shift the image half a
pixel against K, so the rays are built here.)

Rays are cast in the camera frame (the meshes are moved there instead), with directions whose camera z
component is 1, so the hit distance Open3D returns, measured in units of the direction's length, is the
depth along the optical axis. With the camera frame fixed the ray bundle depends only on the intrinsics
and is cached per intrinsics by :class:`RaycastRenderer`.
"""

from __future__ import annotations

from collections import OrderedDict
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from grasp_bench.errors import ConfigError
from grasp_bench.observation import CameraIntrinsics
from grasp_bench.open3d_loader import load_open3d

__all__ = ["MeshInstance", "RaycastRenderer", "RenderedFrame", "render"]

_BACKGROUND_RGB = (40, 40, 40)
# Lambert shading with a light at the camera: ambient + diffuse * |cos(angle between ray and normal)|.
# The absolute value keeps faces lit whatever their winding (trimesh and URDF meshes are not all
# consistently oriented).
_AMBIENT = 0.3
_DIFFUSE = 0.7


@dataclass(frozen=True, eq=False)
class MeshInstance:
    """One rigid body to draw."""

    vertices: np.ndarray
    """V x 3 float, body frame, metres."""
    triangles: np.ndarray
    """F x 3 int, indices into ``vertices``."""
    T_world_body: np.ndarray
    """4 x 4 pose of the body in the world."""
    segment_id: int
    """Value written into the segmentation image where this body is hit (>= 0)."""
    rgb: tuple[int, int, int] = (180, 180, 180)
    """Base colour, 0-255 per channel."""
    ir_material: str | None = None
    """IR material class (``materials.IR_MATERIAL_NAMES``) for the tiers that read one; None: guessed from
    ``rgb`` (``materials.material_from_rgb``)."""


@dataclass(frozen=True, eq=False)
class RenderedFrame:
    """What the ray caster sees, before any sensor noise."""

    depth: np.ndarray
    """H x W float32, metres along the camera z axis, 0 = no hit within range."""
    rgb: np.ndarray
    """H x W x 3 uint8: base colour times Lambert shading (light at the camera) plus ambient; dark grey
    where nothing is hit."""
    segmentation: np.ndarray
    """H x W int32: the ``segment_id`` of the body hit, -1 where nothing is hit."""


@dataclass(frozen=True)
class _RayBundle:
    rays: object  # open3d.core.Tensor, H x W x 6 float32, origins at 0, camera-frame directions (z = 1)
    rays_np: np.ndarray  # the same memory, kept alive for the zero-copy tensor
    inv_norm: np.ndarray  # H x W float32, 1 / |direction|, turns cos(ray, normal) into a dot product


def _check_pose(T, what: str) -> np.ndarray:
    T = np.asarray(T, dtype=float)
    if T.shape != (4, 4) or not np.all(np.isfinite(T)):
        raise ConfigError(f"{what} must be a finite 4 x 4 pose matrix, got shape {T.shape}")
    return T


class RaycastRenderer:
    """Renders :class:`MeshInstance` lists; keeps the ray bundle of the last few intrinsics it saw."""

    _MAX_CACHED = 4

    def __init__(self, nthreads: int = 0) -> None:
        """``nthreads``: Embree worker threads, 0 lets Open3D choose (all cores)."""
        self._nthreads = int(nthreads)
        self._bundles: OrderedDict[CameraIntrinsics, _RayBundle] = OrderedDict()

    def __getstate__(self) -> dict:
        # The cache holds Open3D tensors, which do not pickle; a copy (e.g. sent to a Ray worker) rebuilds it.
        return {"_nthreads": self._nthreads}

    def __setstate__(self, state: dict) -> None:
        self._nthreads = state["_nthreads"]
        self._bundles = OrderedDict()

    def _bundle(self, intrinsics: CameraIntrinsics) -> _RayBundle:
        bundle = self._bundles.get(intrinsics)
        if bundle is not None:
            self._bundles.move_to_end(intrinsics)
            return bundle
        o3d = load_open3d()

        w, h = int(intrinsics.width), int(intrinsics.height)
        if w <= 0 or h <= 0 or not (intrinsics.fx > 0 and intrinsics.fy > 0):
            raise ConfigError(f"intrinsics need a positive image size and focal lengths, got {intrinsics}")
        rays = np.zeros((h, w, 6), dtype=np.float32)
        rays[..., 3] = ((np.arange(w, dtype=np.float64) - intrinsics.cx) / intrinsics.fx)[None, :]
        rays[..., 4] = ((np.arange(h, dtype=np.float64) - intrinsics.cy) / intrinsics.fy)[:, None]
        rays[..., 5] = 1.0
        inv_norm = (1.0 / np.linalg.norm(rays[..., 3:], axis=-1)).astype(np.float32)
        bundle = _RayBundle(o3d.core.Tensor.from_numpy(rays), rays, inv_norm)
        self._bundles[intrinsics] = bundle
        while len(self._bundles) > self._MAX_CACHED:
            self._bundles.popitem(last=False)
        return bundle

    def render(
        self,
        instances: Sequence[MeshInstance],
        intrinsics: CameraIntrinsics,
        T_world_camera: np.ndarray,
        max_range_m: float = 10.0,
        shade: bool = True,
    ) -> RenderedFrame:
        """Cast one ray per pixel; see the module docstring for the pixel and depth conventions.

        ``shade=False`` skips the RGB image (returned as an empty H x W x 0 array): for views that only
        need depth and segmentation, such as the stereo tier's right imager and projector."""
        o3d = load_open3d()

        if not max_range_m > 0:
            raise ConfigError(f"max_range_m must be positive, got {max_range_m!r}")
        bundle = self._bundle(intrinsics)
        T_camera_world = np.linalg.inv(_check_pose(T_world_camera, "T_world_camera"))

        scene = o3d.t.geometry.RaycastingScene(nthreads=self._nthreads)
        lut_seg = np.full(len(instances) + 1, -1, dtype=np.int32)
        lut_rgb = np.empty((len(instances) + 1, 3), dtype=np.float32)
        n_added = 0
        for i, inst in enumerate(instances):
            if int(inst.segment_id) < 0:
                raise ConfigError(f"instance {i}: segment_id must be >= 0 (-1 marks the background)")
            tris = np.asarray(inst.triangles)
            if tris.size == 0:
                continue
            verts = np.asarray(inst.vertices, dtype=float)
            if verts.ndim != 2 or verts.shape[1] != 3 or tris.ndim != 2 or tris.shape[1] != 3:
                raise ConfigError(
                    f"instance {i}: vertices must be V x 3 and triangles F x 3, got {verts.shape} and "
                    f"{tris.shape}"
                )
            T = T_camera_world @ _check_pose(inst.T_world_body, f"instance {i} T_world_body")
            verts_cam = (verts @ T[:3, :3].T + T[:3, 3]).astype(np.float32)
            geometry_id = scene.add_triangles(
                o3d.core.Tensor.from_numpy(np.ascontiguousarray(verts_cam)),
                o3d.core.Tensor.from_numpy(np.ascontiguousarray(tris, dtype=np.uint32)),
            )
            # Geometry ids are handed out 0, 1, 2, ... in insertion order; the tables rely on it.
            if geometry_id != n_added:
                raise RuntimeError(f"Open3D returned geometry id {geometry_id}, expected {n_added}")
            lut_seg[n_added] = int(inst.segment_id)
            lut_rgb[n_added] = inst.rgb
            n_added += 1
        lut_seg[n_added] = -1
        lut_rgb[n_added] = _BACKGROUND_RGB
        lut_rgb = lut_rgb[: n_added + 1]
        lut_seg = lut_seg[: n_added + 1]

        h, w = intrinsics.height, intrinsics.width
        if n_added == 0:
            return RenderedFrame(
                depth=np.zeros((h, w), np.float32),
                rgb=np.broadcast_to(np.array(_BACKGROUND_RGB, np.uint8), (h, w, 3)).copy(),
                segmentation=np.full((h, w), -1, np.int32),
            )

        hits = scene.cast_rays(bundle.rays, nthreads=self._nthreads)
        t_hit = hits["t_hit"].numpy()
        geometry_ids = hits["geometry_ids"].numpy()
        normals = hits["primitive_normals"].numpy()

        # A miss has t = inf and geometry id INVALID_ID (> n_added): both land on the background row.
        index = np.minimum(geometry_ids, n_added).astype(np.intp)
        index[t_hit > max_range_m] = n_added
        background = index == n_added
        depth = t_hit.astype(np.float32, copy=True)
        depth[background] = 0.0
        segmentation = lut_seg[index]
        if not shade:
            return RenderedFrame(depth=depth, rgb=np.zeros((h, w, 0), np.uint8), segmentation=segmentation)

        # Shade through a (body, 8-bit brightness level) table: one gather builds the uint8 image.
        d = bundle.rays_np
        cos = np.abs(normals[..., 0] * d[..., 3] + normals[..., 1] * d[..., 4] + normals[..., 2] * d[..., 5])
        cos *= bundle.inv_norm
        # fmin also maps a NaN normal (degenerate triangle) to full brightness instead of a wild index.
        level = np.fmin(cos * np.float32(255.0) + np.float32(0.5), np.float32(255.0)).astype(np.intp)
        shade = np.float32(_AMBIENT) + np.float32(_DIFFUSE) * np.arange(256, dtype=np.float32) / 255.0
        table = lut_rgb[:, None, :] * shade[None, :, None]
        table[n_added] = _BACKGROUND_RGB
        table = np.clip(table + 0.5, 0, 255).astype(np.uint8).reshape(-1, 3)
        level += index * 256
        rgb = np.take(table, level, axis=0)
        return RenderedFrame(depth=depth, rgb=rgb, segmentation=segmentation)


def render(
    instances: Sequence[MeshInstance],
    intrinsics: CameraIntrinsics,
    T_world_camera: np.ndarray,
    max_range_m: float = 10.0,
) -> RenderedFrame:
    """Render one frame with a fresh :class:`RaycastRenderer` (no ray cache kept between calls; hold a
    renderer yourself, as :class:`~grasp_bench.sensors.camera.D435Camera` does, to reuse it)."""
    return RaycastRenderer().render(instances, intrinsics, T_world_camera, max_range_m)
