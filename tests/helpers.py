"""Test helpers: hand-placed grasps built from ground truth (no policy code involved)."""

from __future__ import annotations

import numpy as np

from grasp_bench.grasp import GraspSet


def top_down_grasp_world(T_world_object: np.ndarray, dimensions_m, width_m: float, top_z_m: float,
                         depth_m: float = 0.02, score: float = 1.0) -> GraspSet:
    """A vertical grasp (world frame) on an object lying flat: approach straight down, closing across
    the object's shorter horizontal body axis, grasp point at the object's top centre."""
    ext = np.asarray(dimensions_m)
    axis = 0 if ext[0] < ext[1] else 1
    closing = T_world_object[:3, axis].copy()
    closing[2] = 0.0
    closing /= np.linalg.norm(closing)
    approach = np.array([0.0, 0.0, -1.0])
    R = np.stack([approach, closing, np.cross(approach, closing)], axis=1)
    t = T_world_object[:3, 3].copy()
    t[2] = top_z_m
    return GraspSet.from_components([score], [width_m], [depth_m], R[None], t[None])


class GroundTruthTopDownPolicy:
    """For tests of the loop only: one top-down grasp per remaining object, from privileged poses."""

    name = "gt-top-down"
    requires_privileged = True

    def __init__(self, object_set):
        self.object_set = object_set

    def reset(self, seed):
        pass

    def plan(self, observation):
        poses = observation.privileged["object_poses"]
        names = observation.privileged["object_names"]
        rows = []
        for i, T in sorted(poses.items(), key=lambda kv: -kv[1][2, 3]):
            spec = self.object_set.get(names[i])
            g = top_down_grasp_world(T, spec.dimensions_m, min(spec.graspable_width_m, 0.06),
                                     T[2, 3] + 0.5 * spec.dimensions_m[2], score=float(T[2, 3]))
            rows.append(g.array)
        if not rows:
            return GraspSet.empty()
        world = GraspSet(np.concatenate(rows))
        return world.transformed(np.linalg.inv(observation.T_world_camera)).sorted()


def write_plugin_distribution(root, package: str, entry_name: str, class_name: str, source: str) -> None:
    """Lay out, under ``root``, what ``pip install`` of a lab's policy package leaves: the package
    (``source`` as its ``__init__.py``) and a dist-info folder declaring ``entry_name`` in the
    ``grasp_bench.policies`` group. Put ``root`` on sys.path to "install" it."""
    import textwrap
    from pathlib import Path

    root = Path(root)
    (root / package).mkdir()
    (root / package / "__init__.py").write_text(textwrap.dedent(source))
    dist = root / f"{package}-0.1.dist-info"
    dist.mkdir()
    (dist / "METADATA").write_text(f"Metadata-Version: 2.1\nName: {package.replace('_', '-')}\nVersion: 0.1\n")
    (dist / "entry_points.txt").write_text(f"[grasp_bench.policies]\n{entry_name} = {package}:{class_name}\n")


def place_on_table(world, object_set, names, xy) -> None:
    """Add ``names`` (scene indices 0, 1, ...) upright at the table positions ``xy`` (world, m), 2 mm above
    the table, and let them settle: the fixed scenes of the executor and backend tests."""
    for i, (name, (x, y)) in enumerate(zip(names, xy)):
        spec = object_set.get(name)
        T = np.eye(4)
        T[:3, 3] = (x, y, 0.5 * spec.dimensions_m[2] + 0.002)
        world.add_object(i, spec, T)
    world.settle()


def grasp_from_above(world, index: int, width=None, depth: float = 0.02):
    """A top-down GraspSet (world frame) on scene object ``index`` at its current pose: its graspable
    width unless ``width`` (m) is given, ``depth`` (m) below its top."""
    spec = world.object_spec(index)
    T = world.object_pose(index)
    width = spec.graspable_width_m if width is None else width
    return top_down_grasp_world(T, spec.dimensions_m, width, T[2, 3] + 0.5 * spec.dimensions_m[2], depth_m=depth)
