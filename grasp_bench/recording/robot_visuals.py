"""The robot's visual geometry as plain meshes per link, read from the resolved URDF (no simulator).

The viewer camera and the rerun recorder draw the FR3 + Franka Hand from these and the link poses a
backend reports (``Robot.link_poses``): the same data every backend loads, so a recording looks the
same whichever simulator ran the attempt.
"""

from __future__ import annotations

import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from grasp_bench.errors import RobotDescriptionError

__all__ = ["LinkVisual", "robot_visuals"]

_DEFAULT_RGB = (200, 200, 200)


@dataclass(frozen=True, eq=False)
class LinkVisual:
    """One visual element of a link: a triangle mesh in the link frame (metres) and its colour."""

    link: str
    vertices: np.ndarray
    """V x 3 float64, link frame (the URDF visual origin already applied)."""
    triangles: np.ndarray
    """F x 3 int32."""
    rgb: tuple[int, int, int]


def _origin(element: ET.Element | None) -> np.ndarray:
    """The 4 x 4 pose of a URDF ``<origin xyz rpy>`` (fixed-axis roll-pitch-yaw, URDF's convention)."""
    from scipy.spatial.transform import Rotation

    T = np.eye(4)
    if element is None:
        return T
    T[:3, 3] = [float(v) for v in element.get("xyz", "0 0 0").split()]
    T[:3, :3] = Rotation.from_euler("xyz", [float(v) for v in element.get("rpy", "0 0 0").split()]).as_matrix()
    return T


def _materials(root: ET.Element) -> dict[str, tuple[int, int, int]]:
    out = {}
    for material in root.iter("material"):
        color = material.find("color")
        if material.get("name") and color is not None:
            rgba = [float(v) for v in color.get("rgba", "0.8 0.8 0.8 1").split()]
            out[material.get("name")] = tuple(int(round(255 * v)) for v in rgba[:3])
    return out


def _geometry(geometry: ET.Element, urdf_dir: Path):
    """(vertices, triangles) of a ``<geometry>``: a mesh file (with its scale) or a box; None otherwise."""
    import trimesh

    mesh, box = geometry.find("mesh"), geometry.find("box")
    if mesh is not None:
        path = Path(mesh.get("filename", ""))
        path = path if path.is_absolute() else urdf_dir / path
        if not path.is_file():
            raise RobotDescriptionError(f"the robot URDF names a visual mesh {path} that does not exist; "
                                        f"reinstall grasp-bench or regenerate the URDF")
        loaded = trimesh.load(str(path), force="mesh", process=False)
        scale = np.array([float(v) for v in mesh.get("scale", "1 1 1").split()])
        return np.asarray(loaded.vertices) * scale, np.asarray(loaded.faces)
    if box is not None:
        loaded = trimesh.creation.box(extents=[float(v) for v in box.get("size").split()])
        return np.asarray(loaded.vertices), np.asarray(loaded.faces)
    return None


def robot_visuals(urdf_path: Path) -> list[LinkVisual]:
    """Every ``<visual>`` of the URDF at ``urdf_path`` (meshes and boxes), in the file's order."""
    urdf_path = Path(urdf_path)
    root = ET.parse(urdf_path).getroot()
    colours = _materials(root)
    out = []
    for link in root.findall("link"):
        for visual in link.findall("visual"):
            geometry = visual.find("geometry")
            shape = None if geometry is None else _geometry(geometry, urdf_path.parent)
            if shape is None:
                continue
            vertices, triangles = shape
            T = _origin(visual.find("origin"))
            material = visual.find("material")
            rgb = colours.get(material.get("name"), _DEFAULT_RGB) if material is not None else _DEFAULT_RGB
            out.append(LinkVisual(link=link.get("name"), vertices=vertices @ T[:3, :3].T + T[:3, 3],
                                  triangles=np.asarray(triangles, dtype=np.int32), rgb=rgb))
    return out
