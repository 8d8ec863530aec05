"""Pure-torch CPU versions of the CUDA point operations the three models use (research/grasp_models.md §11).

* :func:`furthest_point_sample`: votenet's ``furthest_point_sample`` semantics: the first pick is index
  0, then each pick is the point farthest (squared distance) from the picked set, ties to the lowest
  index. Once every point is picked all distances are 0 and the pick is index 0 again, which is how the
  CUDA kernel pads when fewer points than requested exist (§3 step 2, §10.4 pitfall 6).
* :func:`cylinder_query`: graspnet's ``cylinder_query`` (``pointnet2/_ext_src/src/cylinder_query_gpu.cu``,
  §3 step 4): a point p belongs to the cylinder of centre c with rotation R when, for
  ``local = R^T (p - c)``, ``local_y^2 + local_z^2 < r^2`` and ``hmin < local_x < hmax``. The *first*
  ``nsample`` members in index order are kept (not the nearest), and unused slots repeat the first one.
* :func:`grasp_views`: the 300 approach views, ``generate_grasp_views`` (Fibonacci lattice, §3 step 3).
* :func:`viewpoint_to_matrix`: torch twin of :func:`grasp_bench.grasp.approach_to_rotation`.
"""

from __future__ import annotations

import math

import numpy as np
import torch

__all__ = ["cylinder_query", "furthest_point_sample", "grasp_views", "viewpoint_to_matrix"]


def furthest_point_sample(xyz: torch.Tensor, num_samples: int) -> torch.Tensor:
    """Indices (``num_samples`` int64) of a furthest-point sample of ``xyz`` (N x 3), starting at 0.

    The 1024-step loop runs on NumPy views of the coordinates: per step it is three subtractions over N
    points, where torch's per-call overhead made the same loop six times slower on CPU (0.26 s vs 0.04 s
    for 20k points, 1 thread)."""
    n = int(xyz.shape[0])
    out = np.zeros(num_samples, dtype=np.int64)
    if n > 0 and num_samples > 0:
        pts = xyz.detach().cpu().to(torch.float32).numpy()
        px, py, pz = (np.ascontiguousarray(pts[:, k]) for k in range(3))
        dist = np.full(n, 1e10, dtype=np.float32)
        last = 0
        for i in range(1, num_samples):
            d = (px - px[last]) ** 2 + (py - py[last]) ** 2 + (pz - pz[last]) ** 2
            np.minimum(dist, d, out=dist)
            last = int(dist.argmax())  # the first maximal index
            out[i] = last
    return torch.from_numpy(out).to(xyz.device)


def cylinder_query(
    centers: torch.Tensor,
    rotations: torch.Tensor,
    points: torch.Tensor,
    radius: float,
    hmin: float,
    hmax: float,
    nsample: int,
) -> tuple[torch.Tensor, torch.Tensor]:
    """First-``nsample`` cylinder membership.

    centers M x 3, rotations M x 3 x 3 (columns: approach, closing, height axes), points N x 3.
    Returns (idx M x nsample int64, local M x N x 3: every point in every centre's frame, unscaled).
    A centre with no member (only possible when it is not one of the points) gets index 0 throughout,
    as the CUDA kernel leaves its zero-initialised output untouched.
    """
    d = points[None, :, :] - centers[:, None, :]  # M x N x 3
    local = torch.einsum("mjk,mnj->mnk", rotations, d)  # R^T d
    inside = (local[..., 1] ** 2 + local[..., 2] ** 2 < radius * radius) & (local[..., 0] > hmin) & (local[..., 0] < hmax)
    count = torch.cumsum(inside.to(torch.int32), dim=1)
    keep = inside & (count <= nsample)
    rows, cols = torch.nonzero(keep, as_tuple=True)
    slots = count[rows, cols].to(torch.int64) - 1
    first = torch.argmax(inside.to(torch.int8), dim=1)  # first member (0 when none)
    idx = first[:, None].expand(-1, nsample).clone()
    idx[rows, slots] = cols
    return idx, local


def grasp_views(num_views: int = 300) -> np.ndarray:
    """``generate_grasp_views``: unit vectors on a Fibonacci lattice, z_i = (2i + 1)/N - 1,
    azimuth 2 pi i phi with phi = (sqrt(5) - 1)/2 (GSNet ``utils/loss_utils.py``). float32 N x 3."""
    phi = (math.sqrt(5.0) - 1.0) / 2.0
    i = np.arange(num_views, dtype=np.float64)
    z = (2.0 * i + 1.0) / num_views - 1.0
    r = np.sqrt(1.0 - z * z)
    views = np.stack([r * np.cos(2.0 * np.pi * i * phi), r * np.sin(2.0 * np.pi * i * phi), z], axis=1)
    return views.astype(np.float32)


def viewpoint_to_matrix(approach: torch.Tensor, angle: torch.Tensor) -> torch.Tensor:
    """``batch_viewpoint_params_to_matrix`` (GSNet ``utils/loss_utils.py``, §3): x = approach/|approach|,
    y = (-a_y, a_x, 0) normalised ((0, 1, 0) when that is 0), z = x cross y, then R = [x y z] Rx(angle)."""
    x = approach / torch.linalg.norm(approach, dim=-1, keepdim=True)
    y = torch.stack([-x[:, 1], x[:, 0], torch.zeros_like(x[:, 0])], dim=-1)
    degenerate = torch.linalg.norm(y, dim=-1) == 0
    y[degenerate, 1] = 1.0
    y = y / torch.linalg.norm(y, dim=-1, keepdim=True)
    z = torch.cross(x, y, dim=-1)
    R1 = torch.stack([x, y, z], dim=-1)
    c, s = torch.cos(angle), torch.sin(angle)
    one, zero = torch.ones_like(c), torch.zeros_like(c)
    R2 = torch.stack([one, zero, zero, zero, c, -s, zero, s, c], dim=-1).reshape(-1, 3, 3)
    return R1 @ R2
