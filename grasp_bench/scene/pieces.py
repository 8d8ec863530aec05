"""The convex pieces of an object's collision mesh, and which piece a surface point lies on.

A collision OBJ holds one ``o`` group per convex piece (``object_sets/README.md``); the physics backends
load them as one compound shape and report contacts on the body, not on a piece (PyBullet's contact
points carry no child-shape index). The piece a contact touches is therefore found geometrically: the
contact point, in the body frame, lies on (within the hull margin of) the piece whose convex hull it is
least outside of. Plain numpy and scipy; no simulator import, so every backend uses the same rule.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from grasp_bench.errors import ObjectSetError

__all__ = ["ConvexPieces", "load_convex_pieces"]


@dataclass(frozen=True, eq=False)
class ConvexPieces:
    """The half-space form of each convex piece of one collision mesh (body frame, metres)."""

    normals: tuple[np.ndarray, ...]
    """Per piece, F x 3 outward unit normals of its hull facets."""
    offsets: tuple[np.ndarray, ...]
    """Per piece, F offsets: a point p is inside the piece where ``normals @ p + offsets <= 0``."""
    meshes: tuple[tuple[np.ndarray, np.ndarray], ...]
    """Per piece, its hull as (V x 3 vertices, T x 3 triangle indices), for rendering which piece a pixel sees."""

    def __len__(self) -> int:
        return len(self.normals)

    def outside_distance(self, points_body: np.ndarray) -> np.ndarray:
        """N x P: for each point (N x 3, body frame, m) and piece, the largest facet distance (m);
        <= 0 inside the piece, and for a point outside it a lower bound of its distance to the piece."""
        points = np.asarray(points_body, float).reshape(-1, 3)
        return np.stack([(points @ n.T + d).max(axis=1) for n, d in zip(self.normals, self.offsets)], axis=1)

    def piece_of(self, points_body: np.ndarray) -> np.ndarray:
        """N ints: the piece each body-frame point (N x 3, m) lies on or nearest to. A point on the seam
        of two touching pieces goes to the lower index (both contain it)."""
        return np.argmin(np.round(self.outside_distance(points_body), 7), axis=1)


def load_convex_pieces(collision_mesh: Path) -> ConvexPieces:
    """Read the ``o`` groups of a collision OBJ (metres, body frame) and take each group's hull."""
    from scipy.spatial import ConvexHull

    groups: list[list[list[float]]] = []
    with open(collision_mesh, encoding="utf-8") as f:
        for line in f:
            if line.startswith("o "):
                groups.append([])
            elif line.startswith("v "):
                if not groups:  # vertices before any 'o': the whole file is one piece
                    groups.append([])
                groups[-1].append([float(x) for x in line.split()[1:4]])
    if not groups or any(len(g) < 4 for g in groups):
        raise ObjectSetError(f"{collision_mesh}: every convex piece ('o' group) needs at least 4 vertices; "
                             "regenerate the collision mesh")
    normals, offsets, meshes = [], [], []
    for vertices in groups:
        hull = ConvexHull(np.asarray(vertices))
        equations = hull.equations  # rows [n, d] with n . p + d <= 0 inside
        normals.append(np.ascontiguousarray(equations[:, :3]))
        offsets.append(np.ascontiguousarray(equations[:, 3]))
        meshes.append((np.asarray(hull.points), np.asarray(hull.simplices)))
    return ConvexPieces(tuple(normals), tuple(offsets), tuple(meshes))
