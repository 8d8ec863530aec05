"""Generate the ``delicate`` object set: 18 small household objects at real-world size.

Run from the repository root (needs the ``objects`` extra: coacd, plus manifold3d for the booleans)::

    python object_sets/generate_delicate.py

The set is modelled on the real-robot set of the FineGrasp paper: small, thin and light objects, most of
which a parallel gripper can only hold across less than 4 cm. Every shape is built here from primitives,
extrusions, lofts and booleans (millimetres while modelling, metres in the files). For each object the
script writes, under ``object_sets/delicate/``:

* ``meshes/<name>.obj``: the visual mesh in the body frame (origin at the centre of mass, resting pose with
  z up, long axis along x);
* ``meshes/<name>_collision.obj``: convex parts, one ``o`` group each, which PyBullet loads as a compound of
  convex hulls (one hull for convex objects, a seeded coacd decomposition for concave ones);
* ``<name>.urdf``: one link with the inertia of the visual mesh scaled to the object's mass;

and one ``manifest.json`` read by :func:`grasp_bench.scene.object_set.load_object_set`. The outputs are
committed; episodes never recompute them. Reruns give identical files (coacd is seeded).
"""

from __future__ import annotations

import argparse
import json
import logging
import math
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

import numpy as np
import trimesh
from manifold3d import CrossSection, JoinType, Manifold, Mesh64, OpType

from grasp_bench.scene.object_set import MANIFEST_NAME, MANIFEST_VERSION, size_class_for_width

log = logging.getLogger("generate_delicate")

SET_NAME = "delicate"
OUT_DIR = Path(__file__).resolve().parent / SET_NAME

MM = 1e-3
SPINNING_FRICTION = 0.002
# Objects are modelled in millimetres; OBJ files carry metres to the micrometre.
VERTEX_DECIMALS = 6
MAX_VISUAL_FACES = 3000
COACD_SEED = 0
COACD_THRESHOLD = 0.05  # research/robot_sim.md §3.5: 11 parts, hull/true volume 1.06 on a torus
COACD_MAX_PARTS = 16
COACD_MAX_HULL_VERTICES = 64
# Resting pose: the hull facet with the largest tipping angle (atan(COM-to-edge / COM height)), less this
# many degrees per degree of turn away from the designed pose, among facets turned by at most 90 degrees.
REST_TURN_PENALTY = 0.25
# Round objects get hexagonal collision hulls. With rolling_friction 0 (research/robot_sim.md §3) PyBullet
# at 240 Hz keeps 12- and 32-sided cylinders rolling after a 2 cm drop (measured: 150-300 mm travelled and
# still rolling after 3 s); hexagons settle. PyBullet's default 1 mm hull margin puts the hexagon's flats
# (0.866 r + 1 mm) within 0.1 mm of the visual radius for these 7-11 mm radii.
ANTI_ROLL_SEGMENTS = 6


# --------------------------------------------------------------------------------------------------
# Modelling helpers (millimetres)
# --------------------------------------------------------------------------------------------------


def along_x(solid: Manifold) -> Manifold:
    """Turn a solid built along +z so that its axis points along +x."""
    return solid.rotate((0.0, 90.0, 0.0))


def lathe(profile_rz: list[tuple[float, float]], segments: int = 32) -> Manifold:
    """Revolve a closed (radius, axial position) profile about the x axis, one flat facing -z."""
    solid = Manifold.revolve(CrossSection([np.asarray(profile_rz, float)]), segments)
    return along_x(solid.rotate((0.0, 0.0, 180.0 / segments)))


def cylinder_x(radius: float, x0: float, x1: float, segments: int = 32) -> Manifold:
    return along_x(Manifold.cylinder(x1 - x0, radius, radius, segments)).translate((x0, 0.0, 0.0))


def box(x0: float, x1: float, y0: float, y1: float, z0: float, z1: float) -> Manifold:
    return Manifold.cube((x1 - x0, y1 - y0, z1 - z0)).translate((x0, y0, z0))


def extrude_z(section: CrossSection, z0: float, z1: float) -> Manifold:
    return Manifold.extrude(section, z1 - z0).translate((0.0, 0.0, z0))


def circle(radius: float, cx: float = 0.0, cy: float = 0.0, segments: int = 32) -> CrossSection:
    return CrossSection.circle(radius, segments).translate((cx, cy))


def rounded_rect(size_x: float, size_y: float, radius: float, segments: int = 32) -> CrossSection:
    """A centred rectangle with rounded corners."""
    core = CrossSection.square((size_x - 2 * radius, size_y - 2 * radius), center=True)
    # Positional: manifold3d 3.x names the last argument circular_segments, 4.x quality (an int is the
    # segment count in both).
    return core.offset(radius, JoinType.Round, 2.0, segments)


def loft_x(stations: list[tuple[float, float, float, float]], ring: int = 16, exponent: float = 2.0) -> Manifold:
    """A solid through superellipse sections ``(x, half_width_y, half_thickness_z, z_centre)``.

    ``exponent`` 2 gives ellipses, larger values squarer sections. Stations must have increasing x.
    """
    # Offset by half a step so that a flat strip, not a ridge, runs along the underside.
    theta = 2 * np.pi * (np.arange(ring) + 0.5) / ring
    c, s = np.cos(theta), np.sin(theta)
    shape_y = np.sign(c) * np.abs(c) ** (2 / exponent)
    shape_z = np.sign(s) * np.abs(s) ** (2 / exponent)
    verts = []
    for x, hw, ht, zc in stations:
        verts.append(np.column_stack([np.full(ring, x), hw * shape_y, zc + ht * shape_z]))
    verts = np.concatenate(verts)
    n = len(stations)
    faces = []
    for i in range(n - 1):
        for k in range(ring):
            a, b = i * ring + k, i * ring + (k + 1) % ring
            c_, d = b + ring, a + ring
            faces += [(a, b, c_), (a, c_, d)]
    start, end = len(verts), len(verts) + 1
    x0, _, _, z0 = stations[0]
    x1, _, _, z1 = stations[-1]
    verts = np.vstack([verts, [x0, 0.0, z0], [x1, 0.0, z1]])
    for k in range(ring):
        faces.append((start, (k + 1) % ring, k))
        faces.append((end, (n - 1) * ring + k, (n - 1) * ring + (k + 1) % ring))
    return Manifold(Mesh64(np.ascontiguousarray(verts, float), np.ascontiguousarray(faces, np.uint64)))


def hull_of_spheres(centres: np.ndarray, radius: float, segments: int = 16) -> Manifold:
    """Minkowski sum of a convex point set with a sphere (rounded boxes, pebbles)."""
    sphere = np.asarray(Manifold.sphere(radius, segments).to_mesh64().vert_properties)[:, :3]
    return Manifold.hull_points((centres[:, None, :] + sphere[None, :, :]).reshape(-1, 3))


def union(*solids: Manifold) -> Manifold:
    return Manifold.batch_boolean(list(solids), OpType.Add)


# --------------------------------------------------------------------------------------------------
# The 18 objects. Each builder returns a Manifold in millimetres, long axis along x, resting side -z.
# --------------------------------------------------------------------------------------------------


def build_lip_balm(segments: int = 32) -> Manifold:
    # Twist base, barrel and cap of a ChapStick-type stick: 68 mm long, 16 mm across the cap.
    profile = [
        (0.0, 0.0), (7.4, 0.0), (7.9, 0.6), (7.9, 9.0), (7.4, 9.6), (7.6, 10.2), (7.6, 46.5),
        (8.0, 47.0), (8.0, 67.2), (7.2, 68.0), (0.0, 68.0),
    ]
    return lathe(profile, segments)


def build_hand_cream_tube() -> Manifold:
    # 30 ml tube: Ø 30 mm at the shoulder flattening to a 45 mm crimp, Ø 26 mm screw cap.
    n = 10
    stations = []
    for i in range(n + 1):
        t = i / n
        stations.append((t * 86.0, 15.0 + 7.5 * t, 15.0 * (1 - t) + 1.4 * t, 0.0))
    body = loft_x(stations, ring=28)
    crimp = box(85.0, 94.0, -22.8, 22.8, -0.8, 0.8)
    shoulder = lathe([(0.0, -6.0), (9.0, -6.0), (15.0, 0.5), (0.0, 0.5)], 28)
    cap = lathe([(0.0, -26.0), (12.2, -26.0), (13.0, -25.2), (13.0, -5.5), (0.0, -5.5)], 28)
    return union(body, crimp, shoulder, cap)


def build_pen(segments: int = 24) -> Manifold:
    # BIC Cristal-type ballpoint, capped: hexagonal barrel 7.6 mm across flats, 150 mm overall.
    across_flats = 7.6
    r_corner = across_flats / math.sqrt(3)
    hexagon = CrossSection([np.array([[r_corner * math.cos(a), r_corner * math.sin(a)]
                                      for a in np.arange(6) * math.pi / 3 + math.pi / 6])])
    barrel = along_x(Manifold.extrude(hexagon, 118.0))
    plug = lathe([(0.0, -2.5), (2.6, -2.5), (3.0, -2.0), (3.0, 0.5), (0.0, 0.5)], min(segments, 16))
    nose = lathe([(0.0, 117.5), (3.8, 117.5), (1.3, 128.0), (0.5, 131.0), (0.0, 131.2)], min(segments, 16))
    cap = lathe([(0.0, 106.0), (4.8, 106.0), (4.8, 145.0), (3.5, 147.5), (0.0, 147.5)], segments)
    clip = union(box(118.0, 144.0, -1.6, 1.6, 4.3, 5.2), box(140.0, 146.0, -1.6, 1.6, 3.0, 5.2))
    return union(barrel, plug, nose, cap, clip)


def build_marker(segments: int = 32) -> Manifold:
    # Sharpie Fine Point-type permanent marker: Ø 11 mm barrel, Ø 12.5 mm cap with clip, 138 mm long.
    body = lathe([(0.0, 0.0), (4.6, 0.0), (5.5, 1.5), (5.5, 99.0), (0.0, 99.0)], segments)
    cap = lathe([(0.0, 96.0), (6.25, 96.0), (6.25, 135.0), (5.0, 138.0), (0.0, 138.0)], segments)
    clip = union(box(106.0, 134.0, -2.2, 2.2, 6.0, 7.4), box(131.0, 135.0, -2.2, 2.2, 5.0, 7.4))
    return union(body, cap, clip)


def build_aa_battery(segments: int = 32) -> Manifold:
    # IEC LR6: Ø 14.5 mm x 50.5 mm including the positive terminal (Ø 5.5 mm, 1 mm proud).
    profile = [
        (0.0, 0.0), (6.5, 0.0), (7.25, 0.7), (7.25, 48.8), (6.6, 49.5), (2.75, 49.5), (2.75, 50.5),
        (0.0, 50.5),
    ]
    return lathe(profile, segments)


def build_usb_stick() -> Manifold:
    # Flash drive: 40 x 18 x 8 mm body with a lanyard hole, USB-A plug 12.0 x 4.5 mm, 12 mm long.
    body = extrude_z(rounded_rect(40.0, 18.0, 4.0, 24), -4.0, 4.0)
    hole = Manifold.cylinder(10.0, 2.0, 2.0, 16).translate((-15.5, 0.0, -5.0))
    shell = box(19.0, 32.0, -6.0, 6.0, -2.25, 2.25)
    mouth = box(21.0, 33.0, -5.4, 5.4, -1.65, 0.2)  # the plug's open front above its contact tongue
    windows = union(box(25.0, 27.5, -4.0, -2.0, 1.0, 3.0), box(25.0, 27.5, 2.0, 4.0, 1.0, 3.0))
    return union(body, shell) - hole - mouth - windows


def build_key() -> Manifold:
    # Kwikset KW1-type house key, 2 mm brass: round bow Ø 24 mm with a Ø 6 mm hole, 31 mm bitted blade.
    thickness = 2.0
    bow = circle(12.0, 0.0, 0.0, 40) - circle(3.0, -4.5, 0.0, 20)
    shoulder = CrossSection.square((4.0, 12.0), center=True).translate((12.5, 0.0))
    blade_outline = [(12.0, -4.3), (41.0, -4.3), (44.5, -1.0), (44.5, 1.2)]
    # Bitting: V cuts along the top edge (depths in mm below the 4.3 mm blade edge).
    cut_x = [40.5, 36.5, 32.5, 28.5, 24.5, 20.5, 16.5]
    cut_depth = [1.2, 2.2, 0.8, 1.8, 1.0, 2.4, 1.4]
    top = [(43.0, 4.3)]
    for x, depth in zip(cut_x, cut_depth):
        top += [(x + 1.6, 4.3), (x, 4.3 - depth), (x - 1.6, 4.3)]
    top += [(12.0, 4.3)]
    blade = CrossSection([np.array(blade_outline + top, float)])
    flat = bow + shoulder + blade
    key = extrude_z(flat, -thickness / 2, thickness / 2)
    groove = box(16.0, 43.0, -1.2, -0.2, 0.45, 1.5)  # milled keyway along one face
    return key - groove


def build_small_screwdriver() -> Manifold:
    # Precision screwdriver: fluted Ø 14 mm handle with a swivel cap, Ø 3 mm shaft, 2.5 mm flat tip.
    lobes = 6
    theta = 2 * np.pi * np.arange(60) / 60
    radius = 7.0 - 0.6 * (1 - np.cos(lobes * theta)) / 2
    fluted = CrossSection([np.column_stack([radius * np.cos(theta), radius * np.sin(theta)])])
    handle = along_x(Manifold.extrude(fluted, 78.0)).translate((6.0, 0.0, 0.0))
    swivel = lathe([(0.0, 0.0), (4.8, 0.0), (5.5, 0.7), (5.5, 6.5), (0.0, 6.5)], 24)
    nose = lathe([(0.0, 83.5), (6.4, 83.5), (2.6, 94.0), (0.0, 94.0)], 24)
    shaft = cylinder_x(1.5, 93.0, 143.0, 16)
    tip = Manifold.batch_hull([
        cylinder_x(1.5, 142.0, 143.0, 16),
        box(147.0, 147.4, -1.25, 1.25, -0.25, 0.25),
    ])
    return union(handle, swivel, nose, shaft, tip)


def build_scissors() -> Manifold:
    # 5-inch (130 mm) craft scissors: 3 mm steel blades opened 10 degrees, 6.5 mm plastic ring handles.
    def blade(angle_deg: float, side: float) -> CrossSection:
        outline = CrossSection.batch_hull([circle(5.0, 0.0, 0.0, 24), circle(1.8, 76.0, 1.2 * side, 12)])
        return outline.rotate(angle_deg)

    blades = blade(5.0, 1.0) + blade(-5.0, -1.0)
    upper_ring = circle(11.0, -36.0, 13.0, 36) - circle(7.5, -36.0, 13.0, 32)
    lower_ring = (circle(1.0, 0.0, 0.0, 40).scale((14.0, 11.0)).translate((-38.0, -15.0))
                  - circle(1.0, 0.0, 0.0, 36).scale((10.5, 7.5)).translate((-38.0, -15.0)))
    shanks = (CrossSection.batch_hull([circle(4.5, -3.0, 2.0, 16), circle(3.5, -27.0, 7.0, 16)])
              + CrossSection.batch_hull([circle(4.5, -3.0, -2.0, 16), circle(3.5, -27.0, -8.0, 16)]))
    steel = extrude_z(blades, 0.0, 3.0)
    handles = extrude_z(upper_ring + lower_ring + shanks, 0.0, 6.5)
    pivot = Manifold.cylinder(4.2, 3.2, 3.2, 20)
    return union(steel, handles, pivot)


def build_pliers() -> Manifold:
    # Mini long-nose pliers, 125 mm: 7 mm steel head and jaws, 10 mm dipped grips splayed 25 degrees.
    nose = CrossSection.batch_hull([circle(6.5, 2.0, 0.0, 24), circle(1.4, 45.0, 0.0, 12)])
    joint = circle(9.0, 0.0, 0.0, 32)
    head = extrude_z(nose + joint, -3.5, 3.5)
    slit = box(11.0, 46.0, -0.35, 0.35, -4.0, 4.0)  # the line between the closed jaws
    def handle(side: float) -> CrossSection:
        return CrossSection.batch_hull([circle(4.0, -6.0, 3.5 * side, 16), circle(5.5, -74.0, 17.0 * side, 20)])
    grips = extrude_z(handle(1.0) + handle(-1.0), -5.0, 5.0)
    rivet = Manifold.cylinder(8.4, 3.0, 3.0, 20).translate((0.0, 0.0, -4.2))
    return union(head - slit, grips, rivet)


def build_toothbrush() -> Manifold:
    # Manual toothbrush, 190 mm: 13 x 9 mm handle, slim neck, 28 x 11 mm head with a 3 x 8 tuft block.
    stations = [
        (0.0, 3.0, 2.5, 0.0), (2.0, 5.5, 4.0, 0.0), (6.0, 6.5, 4.5, 0.0), (60.0, 6.5, 4.5, 0.0),
        (110.0, 5.5, 4.0, 0.3), (130.0, 3.0, 2.2, 1.8), (155.0, 2.6, 2.0, 2.0), (162.0, 5.2, 2.2, 2.0),
        (166.0, 5.5, 2.2, 2.0), (186.0, 5.5, 2.2, 2.0), (189.0, 4.2, 2.2, 2.0), (190.0, 2.0, 1.6, 2.0),
    ]
    body = loft_x(stations, ring=16, exponent=3.0)
    tufts = [box(x - 1.1, x + 1.1, y - 1.1, y + 1.1, 3.6, 14.5)
             for x in np.linspace(165.5, 186.5, 8) for y in (-3.2, 0.0, 3.2)]
    return union(body, *tufts)


def build_eraser() -> Manifold:
    # Block eraser the size of a Staedtler Mars plastic 526 50: 65 x 23 x 13 mm, with a 44 mm card sleeve.
    block = Manifold.batch_hull([box(-32.5, 32.5, -11.0, 11.0, 0.6, 12.4), box(-31.9, 31.9, -11.5, 11.5, 0.0, 13.0)])
    sleeve = box(-17.0, 27.0, -11.85, 11.85, -0.35, 13.35)
    return union(block, sleeve)


def build_glue_stick(segments: int = 36) -> Manifold:
    # 8-10 g glue stick: Ø 21 mm tube, Ø 22 mm cap, Ø 16 mm twist knob, 88 mm overall.
    profile = [
        (0.0, 0.0), (7.5, 0.0), (8.0, 0.5), (8.0, 6.0), (10.5, 6.5), (10.5, 60.0), (11.0, 60.0),
        (11.0, 86.0), (9.5, 88.0), (0.0, 88.0),
    ]
    return lathe(profile, segments)


def build_bottle_cap() -> Manifold:
    # 38 mm-neck screw closure (juice / sports bottle): Ø 40.5 mm with 60 grip ribs, 18 mm tall, open up.
    ribs = 60
    theta = 2 * np.pi * np.arange(2 * ribs) / (2 * ribs)
    radius = np.where(np.arange(2 * ribs) % 2 == 0, 20.25, 19.8)
    outline = CrossSection([np.column_stack([radius * np.cos(theta), radius * np.sin(theta)])])
    shell = Manifold.extrude(outline, 18.0)
    bore = Manifold.cylinder(17.0, 18.55, 18.55, 48).translate((0.0, 0.0, 2.0))
    thread = Manifold.revolve(CrossSection([np.array([[18.0, 0.0], [18.6, -0.6], [18.6, 0.6]])]), 48)
    threads = union(*(thread.translate((0.0, 0.0, z)) for z in (6.0, 9.5, 13.0)))
    return (shell - bore) + threads


def build_earbud_case() -> Manifold:
    # AirPods Pro (2nd generation) charging case, lying on its back: 60.6 x 45.2 x 21.7 mm.
    size = np.array([60.6, 45.2, 21.7])
    edge = 7.5     # rounding of the front and back faces into the sides
    corner = 15.0  # plan-view corner radius
    inner = rounded_rect(size[0] - 2 * edge, size[1] - 2 * edge, corner - edge, 24)
    ring = np.concatenate([np.asarray(p) for p in inner.to_polygons()])
    half = size[2] / 2 - edge
    centres = np.vstack([np.column_stack([ring, np.full(len(ring), z)]) for z in (-half, half)])
    return hull_of_spheres(centres, edge, 16)


def build_die() -> Manifold:
    # Standard 16 mm six-sided die (acrylic, 2 mm corner radius), pips Ø 2.5 mm, 0.6 mm deep.
    half = 8.0
    rounding = 2.0
    corners = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)]) * (half - rounding)
    cube = hull_of_spheres(corners, rounding, 12)
    pip = Manifold.sphere(1.6, 10)
    s = 4.5
    layouts = {
        1: [(0, 0)], 2: [(-s, -s), (s, s)], 3: [(-s, -s), (0, 0), (s, s)],
        4: [(-s, -s), (-s, s), (s, -s), (s, s)], 5: [(-s, -s), (-s, s), (0, 0), (s, -s), (s, s)],
        6: [(-s, -s), (-s, 0), (-s, s), (s, -s), (s, 0), (s, s)],
    }
    # Opposite faces sum to seven: 1 on top, 6 underneath, 2/5 on +-x, 3/4 on +-y.
    faces = {1: (2, 1), 6: (2, -1), 2: (0, 1), 5: (0, -1), 3: (1, 1), 4: (1, -1)}
    depth_centre = half + 1.0
    pips = []
    for value, (axis, sign) in faces.items():
        u, v = [a for a in range(3) if a != axis]
        for a, b in layouts[value]:
            centre = np.zeros(3)
            centre[axis], centre[u], centre[v] = sign * depth_centre, a, b
            pips.append(pip.translate(tuple(centre)))
    return cube - union(*pips)


def build_hair_clip() -> Manifold:
    # Duckbill sectioning hair clip, 95 x 10 mm: flat lower arm, upper arm hinged at 62 mm, open levers.
    width = 10.0
    upper = [(0.0, 2.0), (1.5, 1.0), (3.0, 2.0), (62.0, 5.0), (95.0, 12.5), (95.0, 14.5), (62.0, 7.0), (2.0, 4.0)]
    lower = [(0.0, 0.0), (95.0, 0.0), (95.0, 2.0), (0.0, 2.0)]
    lower_arm = CrossSection([np.array(lower, float)])
    upper_arm = CrossSection([np.array(upper, float)])
    hinge_block = CrossSection.square((8.0, 5.0)).translate((58.0, 1.5))
    side = lower_arm + upper_arm + hinge_block
    # The side profile lies in x-z; extrude it across the clip's width (y).
    clip = Manifold.extrude(side, width).rotate((90.0, 0.0, 0.0)).translate((0.0, width / 2, 0.0))
    # The spring coil round the hinge pin, a little wider than the arms.
    coil = Manifold.cylinder(width + 2.0, 3.0, 3.0, 20).rotate((90.0, 0.0, 0.0)).translate((62.0, width / 2 + 1.0, 4.0))
    return union(clip, coil)


def build_teaspoon() -> Manifold:
    # Stainless teaspoon, 134 mm: 38 x 26 mm bowl 6 mm deep (1 mm wall), handle 1.8 mm thick.
    a, b, c, wall = 19.0, 13.0, 6.0, 1.0
    outer = Manifold.sphere(1.0, 28).scale((a, b, c))
    inner = Manifold.sphere(1.0, 28).scale((a - wall, b - wall, c - wall))
    lower_half = box(-30.0, 30.0, -20.0, 20.0, -10.0, 0.0)
    bowl = (outer - inner) ^ lower_half
    stations = []
    xs = [17.5, 22.0, 30.0, 45.0, 60.0, 80.0, 100.0, 108.0, 111.0, 113.5, 115.0]
    half_widths = [2.6, 2.6, 2.8, 3.4, 4.2, 5.2, 6.0, 5.6, 4.6, 3.0, 1.4]
    for x, hw in zip(xs, half_widths):
        # The neck rises from the rim, then the handle falls so that its end rests on the table.
        fall = min(max((x - 45.0) / 55.0, 0.0), 1.0)
        z = -0.4 + 1.6 * math.sin(math.pi * min(x - 17.5, 28.0) / 56.0) - 6.5 * fall * fall * (3 - 2 * fall)
        stations.append((x, hw, 0.9, z))
    handle = loft_x(stations, ring=12, exponent=4.0)
    return bowl + handle


@dataclass(frozen=True)
class ObjectDesign:
    name: str
    build: Callable[..., Manifold]
    mass_kg: float
    lateral_friction: float
    rgba: tuple[float, float, float, float]
    graspable_width_m: float
    """Narrowest part a parallel gripper closing from above holds in the resting pose, metres."""
    grasped_across: str
    convex: bool
    """True: one hull is a faithful collision shape; False: decompose with coacd."""
    description: str
    coacd_threshold: float = COACD_THRESHOLD
    """coacd concavity threshold; lower keeps narrow gaps (between pliers handles, under a spoon's neck)."""
    collision_segments: int | None = None
    """Round objects: build the collision hull with this many sides so that it cannot roll for ever."""


# Masses: maker data where published, otherwise typical retail weights or volume x material density (noted).
# Friction by surface: hard smooth plastic and bare metal 0.5, soft/textured plastic 0.6-0.7, rubber 0.8-1.0
# (research/robot_sim.md §3: object lateral 0.5-1.0; PyBullet multiplies it with the finger's 1.0).
DESIGNS: tuple[ObjectDesign, ...] = (
    ObjectDesign("lip_balm", build_lip_balm, 0.008, 0.5, (0.78, 0.12, 0.35, 1.0), 0.016, "the cap", True,
                 "Lip balm stick (ChapStick Classic type): about 68 x 16 mm, 4 g of balm in a ~4 g tube",
                 collision_segments=ANTI_ROLL_SEGMENTS),
    ObjectDesign("hand_cream_tube", build_hand_cream_tube, 0.040, 0.6, (0.94, 0.91, 0.82, 1.0), 0.026,
                 "the screw cap", False,
                 "30 ml hand cream tube: 120 mm long, Ø 30 mm shoulder to 45 mm crimp, Ø 26 mm cap; ~40 g full"),
    ObjectDesign("pen", build_pen, 0.006, 0.5, (0.15, 0.32, 0.85, 1.0), 0.0088, "the hexagonal barrel", True,
                 "Capped ballpoint pen (BIC Cristal type): 7.6 mm hexagonal barrel, 150 mm long, ~6 g",
                 collision_segments=ANTI_ROLL_SEGMENTS),
    ObjectDesign("marker", build_marker, 0.011, 0.5, (0.08, 0.08, 0.08, 1.0), 0.011, "the barrel", True,
                 "Permanent marker (Sharpie Fine Point type): Ø 11 mm barrel, Ø 12.5 mm cap, 138 mm long, ~11 g",
                 collision_segments=ANTI_ROLL_SEGMENTS),
    ObjectDesign("aa_battery", build_aa_battery, 0.023, 0.5, (0.85, 0.55, 0.10, 1.0), 0.0145, "the cell", True,
                 "AA alkaline battery: IEC LR6 Ø 14.5 x 50.5 mm, ~23 g (maker datasheets)",
                 collision_segments=ANTI_ROLL_SEGMENTS),
    ObjectDesign("usb_stick", build_usb_stick, 0.009, 0.6, (0.30, 0.30, 0.34, 1.0), 0.012, "the USB-A plug",
                 False, "USB flash drive: 40 x 18 x 8 mm body, USB-A plug 12.0 x 4.5 mm (USB 2.0 spec), ~9 g"),
    ObjectDesign("key", build_key, 0.008, 0.5, (0.80, 0.71, 0.42, 1.0), 0.0086, "the blade", False,
                 "House key (Kwikset KW1 type): 56 x 24 x 2 mm nickel-plated brass, 8.6 mm blade, ~8 g"),
    ObjectDesign("small_screwdriver", build_small_screwdriver, 0.018, 0.7, (0.95, 0.78, 0.10, 1.0), 0.014,
                 "the handle", False,
                 "Precision screwdriver (electronics type): 147 mm, Ø 14 mm fluted handle, Ø 3 mm shaft; ~18 g"),
    ObjectDesign("scissors", build_scissors, 0.025, 0.5, (0.95, 0.45, 0.10, 1.0), 0.014, "the closed blades",
                 False, "5-inch craft scissors (Fiskars kids type): ~130 x 50 mm, 3 mm blades, ~25 g"),
    ObjectDesign("pliers", build_pliers, 0.070, 0.8, (0.70, 0.06, 0.06, 1.0), 0.011, "one handle grip", False,
                 "Mini long-nose pliers: ~125 mm long, 7 mm head, dipped 11 mm grips, ~70 g", 0.03),
    ObjectDesign("toothbrush", build_toothbrush, 0.017, 0.7, (0.20, 0.68, 0.90, 1.0), 0.013, "the handle",
                 False, "Manual toothbrush: 190 mm, 13 x 9 mm handle, 28 x 11 mm head with bristle tufts, ~17 g", 0.03),
    ObjectDesign("eraser", build_eraser, 0.024, 1.0, (0.96, 0.62, 0.68, 1.0), 0.023, "the block", True,
                 "Block eraser, Staedtler Mars plastic 526 50 size (65 x 23 x 13 mm); mass = volume x 1.25 g/cm3"),
    ObjectDesign("glue_stick", build_glue_stick, 0.016, 0.5, (0.55, 0.30, 0.75, 1.0), 0.021, "the tube", True,
                 "Glue stick, 8-10 g size (UHU stic / Pritt type): Ø 21 mm tube, 88 mm with cap, ~16 g",
                 collision_segments=ANTI_ROLL_SEGMENTS),
    ObjectDesign("bottle_cap", build_bottle_cap, 0.005, 0.6, (0.12, 0.55, 0.25, 1.0), 0.0405, "the rim", False,
                 "38 mm-neck screw closure (juice / sports bottle): Ø 40.5 x 18 mm, 60 ribs, ~5 g polypropylene"),
    ObjectDesign("earbud_case", build_earbud_case, 0.051, 0.5, (0.98, 0.98, 0.98, 1.0), 0.0452, "its short side",
                 True, "AirPods Pro (2nd gen) case: 60.6 x 45.2 x 21.7 mm, 50.8 g (Apple tech specs)"),
    ObjectDesign("die", build_die, 0.005, 0.5, (0.95, 0.93, 0.85, 1.0), 0.016, "two faces", True,
                 "Standard six-sided die: 16 mm acrylic cube, rounded corners, drilled pips; ~5 g"),
    ObjectDesign("hair_clip", build_hair_clip, 0.006, 0.6, (0.45, 0.25, 0.12, 1.0), 0.010, "the arms", False,
                 "Duckbill sectioning hair clip: 95 x 10 mm, up to 15 mm open at the levers, ~6 g plastic"),
    ObjectDesign("teaspoon", build_teaspoon, 0.018, 0.5, (0.78, 0.79, 0.82, 1.0), 0.009, "the handle", False,
                 "Stainless steel teaspoon: 134 mm, 38 x 26 mm bowl, 1.8 mm handle; ~18 g", 0.03),
)


# --------------------------------------------------------------------------------------------------
# Body frame, decomposition and files
# --------------------------------------------------------------------------------------------------


def to_trimesh(solid: Manifold) -> trimesh.Trimesh:
    mesh = solid.to_mesh64()
    # Clean up in millimetres (trimesh's merge tolerance is absolute), then scale to metres.
    out = trimesh.Trimesh(np.asarray(mesh.vert_properties)[:, :3], np.asarray(mesh.tri_verts), process=True)
    out.apply_scale(MM)
    if not (out.is_watertight and out.is_winding_consistent and out.volume > 0):
        raise RuntimeError("modelled solid is not a closed, outward-facing mesh")
    return out


def _rest_facets(hull: trimesh.Trimesh, com: np.ndarray) -> list[tuple[np.ndarray, float]]:
    """Outward normals of the hull facets the object can rest on, with their tipping angle (radians)."""
    grouped = [np.asarray(f) for f in hull.facets]
    seen = np.zeros(len(hull.faces), bool)
    for f in grouped:
        seen[f] = True
    grouped += [np.array([i]) for i in np.flatnonzero(~seen)]
    out = []
    for faces in grouped:
        normal = hull.face_normals[faces].mean(axis=0)
        normal /= np.linalg.norm(normal)
        tris = hull.triangles[faces]
        p = com - np.dot(com - tris[0, 0], normal) * normal
        bary = trimesh.triangles.points_to_barycentric(tris, np.repeat(p[None], len(tris), axis=0))
        if not np.any(np.all(bary >= -1e-9, axis=1)):
            continue
        edges = np.sort(hull.faces[faces][:, [0, 1, 1, 2, 2, 0]].reshape(-1, 2), axis=1)
        uniq, count = np.unique(edges, axis=0, return_counts=True)
        a, b = hull.vertices[uniq[count == 1, 0]], hull.vertices[uniq[count == 1, 1]]
        t = np.clip(np.einsum("ij,ij->i", p - a, b - a) / np.einsum("ij,ij->i", b - a, b - a), 0, 1)
        margin = np.min(np.linalg.norm(a + t[:, None] * (b - a) - p, axis=1))
        out.append((normal, math.atan2(margin, np.linalg.norm(com - p))))
    return out


def _minimal_rotation(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """The 4x4 rotation by the smallest angle that turns unit vector a onto unit vector b (Rodrigues)."""
    axis = np.cross(a, b)
    sin, cos = np.linalg.norm(axis), float(np.dot(a, b))
    transform = np.eye(4)
    if sin < 1e-12:
        if cos < 0:
            raise RuntimeError("designed pose is upside down")
        return transform
    k = axis / sin
    skew = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    transform[:3, :3] = np.eye(3) + sin * skew + (1 - cos) * skew @ skew
    return transform


def body_frame(visual: trimesh.Trimesh, support: trimesh.Trimesh) -> np.ndarray:
    """The transform from the design frame to the body frame: COM at the origin, resting facet down.

    ``support`` is the shape that touches the table (the collision proxy where there is one).
    """
    com = visual.center_mass
    down = np.array([0.0, 0.0, -1.0])
    best, best_score = None, -math.inf
    for normal, tipping in _rest_facets(support.convex_hull, com):
        turn = math.degrees(math.acos(float(np.clip(np.dot(normal, down), -1.0, 1.0))))
        score = math.degrees(tipping) - REST_TURN_PENALTY * turn
        if turn <= 90.0 and score > best_score + 1e-9:
            best, best_score = normal, score
    if best is None:
        raise RuntimeError("no stable resting facet within 90 degrees of the designed pose")
    transform = _minimal_rotation(best, down)
    transform[:3, 3] = -transform[:3, :3] @ com
    return transform


def in_frame(mesh: trimesh.Trimesh, transform: np.ndarray) -> trimesh.Trimesh:
    out = mesh.copy()
    out.apply_transform(transform)
    out.vertices = np.round(out.vertices, VERTEX_DECIMALS)
    return out


def decompose(mesh: trimesh.Trimesh, threshold: float) -> list[trimesh.Trimesh]:
    import coacd  # only needed to regenerate the set

    coacd.set_log_level("error")
    parts = coacd.run_coacd(
        coacd.Mesh(mesh.vertices, mesh.faces),
        threshold=threshold,
        max_convex_hull=COACD_MAX_PARTS,
        max_ch_vertex=COACD_MAX_HULL_VERTICES,
        seed=COACD_SEED,
    )
    hulls = [trimesh.Trimesh(np.asarray(v), np.asarray(f)).convex_hull for v, f in parts]
    # A stable part order keeps the file identical between runs with the same parts.
    return sorted(hulls, key=lambda h: tuple(np.round(h.centroid, 6)))


def obj_text(groups: list[tuple[str, trimesh.Trimesh]], header: str) -> str:
    lines = [f"# {header}", "# units: metres, body frame (origin at the centre of mass)"]
    offset = 1
    for name, mesh in groups:
        lines.append(f"o {name}")
        lines += [f"v {x:.6f} {y:.6f} {z:.6f}" for x, y, z in mesh.vertices]
        lines += [f"f {a + offset} {b + offset} {c + offset}" for a, b, c in mesh.faces]
        offset += len(mesh.vertices)
    return "\n".join(lines) + "\n"


def _fmt(x: float) -> str:
    return f"{x:.9g}"


def urdf_text(design: ObjectDesign, mesh: trimesh.Trimesh) -> str:
    inertia = mesh.moment_inertia * (design.mass_kg / mesh.mass)  # about the COM, body axes
    ixx, ixy, ixz, iyy, iyz, izz = (inertia[0, 0], inertia[0, 1], inertia[0, 2], inertia[1, 1],
                                    inertia[1, 2], inertia[2, 2])
    rgba = " ".join(_fmt(c) for c in design.rgba)
    name = design.name
    return f"""<?xml version="1.0"?>
<!-- Generated by object_sets/generate_delicate.py. {design.description} -->
<robot name="{name}">
  <link name="{name}">
    <contact>
      <lateral_friction value="{_fmt(design.lateral_friction)}"/>
      <spinning_friction value="{_fmt(SPINNING_FRICTION)}"/>
      <rolling_friction value="0"/>
    </contact>
    <inertial>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <mass value="{_fmt(design.mass_kg)}"/>
      <inertia ixx="{ixx:.6e}" ixy="{ixy:.6e}" ixz="{ixz:.6e}" iyy="{iyy:.6e}" iyz="{iyz:.6e}" izz="{izz:.6e}"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry>
        <mesh filename="meshes/{name}.obj" scale="1 1 1"/>
      </geometry>
      <material name="{name}">
        <color rgba="{rgba}"/>
      </material>
    </visual>
    <collision>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry>
        <mesh filename="meshes/{name}_collision.obj" scale="1 1 1"/>
      </geometry>
    </collision>
  </link>
</robot>
"""


def generate(design: ObjectDesign, out_dir: Path) -> dict:
    started = time.perf_counter()
    design_mesh = to_trimesh(design.build())
    proxy = to_trimesh(design.build(segments=design.collision_segments)) if design.collision_segments else None
    transform = body_frame(design_mesh, proxy if proxy is not None else design_mesh)
    mesh = in_frame(design_mesh, transform)
    if len(mesh.faces) > MAX_VISUAL_FACES:
        raise RuntimeError(f"{design.name}: {len(mesh.faces)} visual faces, more than {MAX_VISUAL_FACES}")
    if proxy is not None:
        parts = [in_frame(proxy, transform).convex_hull]
    elif design.convex:
        parts = [mesh.convex_hull]
    else:
        parts = decompose(mesh, design.coacd_threshold)
    meshes = out_dir / "meshes"
    (meshes / f"{design.name}.obj").write_text(obj_text([(design.name, mesh)], f"{design.name}: visual mesh"))
    collision = [(f"{design.name}_part{i:02d}", part) for i, part in enumerate(parts)]
    (meshes / f"{design.name}_collision.obj").write_text(
        obj_text(collision, f"{design.name}: {len(parts)} convex part(s), one 'o' group each"))
    (out_dir / f"{design.name}.urdf").write_text(urdf_text(design, mesh))
    extents = mesh.bounds[1] - mesh.bounds[0]
    log.info("%-18s %4d faces, %2d parts, %5.1f s", design.name, len(mesh.faces), len(parts),
             time.perf_counter() - started)
    return {
        "name": design.name,
        "urdf": f"{design.name}.urdf",
        "visual_mesh": f"meshes/{design.name}.obj",
        "collision_mesh": f"meshes/{design.name}_collision.obj",
        "mass_kg": design.mass_kg,
        "lateral_friction": design.lateral_friction,
        "spinning_friction": SPINNING_FRICTION,
        "rgba": list(design.rgba),
        "dimensions_m": [round(float(e), 6) for e in extents],
        "graspable_width_m": design.graspable_width_m,
        "size_class": size_class_for_width(design.graspable_width_m),
        "description": design.description,
    }


def readme_table(out_dir: Path) -> str:
    """The object table of object_sets/README.md, from the written manifest and collision files."""
    manifest = json.loads((out_dir / MANIFEST_NAME).read_text())
    across = {d.name: d.grasped_across for d in DESIGNS}
    rows = [
        "| object | x × y × z (mm) | mass (g) | friction | grasp width (mm), across | class | hulls "
        "| models (source of the dimensions) |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for o in manifest["objects"]:
        dims = " × ".join(f"{1000 * d:.1f}" for d in o["dimensions_m"])
        hulls = sum(line.startswith("o ") for line in (out_dir / o["collision_mesh"]).read_text().splitlines())
        rows.append(
            f"| `{o['name']}` | {dims} | {1000 * o['mass_kg']:g} | {o['lateral_friction']:g} | "
            f"{1000 * o['graspable_width_m']:g}, {across.get(o['name'], '')} | {o['size_class']} | {hulls} | "
            f"{o['description']} |"
        )
    return "\n".join(rows)


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--out", type=Path, default=OUT_DIR, help="output folder (default: %(default)s)")
    parser.add_argument("--only", nargs="+", metavar="NAME",
                        help="regenerate only these objects (the manifest keeps the others' entries)")
    parser.add_argument("--table", action="store_true",
                        help="print the README's object table for the set in --out and exit")
    args = parser.parse_args(argv)
    if args.table:
        print(readme_table(args.out))
        return
    known = [d.name for d in DESIGNS]
    if args.only and not set(args.only) <= set(known):
        parser.error(f"unknown object(s) {sorted(set(args.only) - set(known))}; known: {', '.join(known)}")
    logging.basicConfig(level=logging.INFO, format="%(message)s")
    (args.out / "meshes").mkdir(parents=True, exist_ok=True)
    manifest_path = args.out / MANIFEST_NAME
    previous = {}
    if args.only and manifest_path.exists():
        previous = {o["name"]: o for o in json.loads(manifest_path.read_text())["objects"]}
    started = time.perf_counter()
    objects = []
    for design in DESIGNS:
        if args.only and design.name not in args.only and design.name in previous:
            objects.append(previous[design.name])
        else:
            objects.append(generate(design, args.out))
    manifest = {"name": SET_NAME, "version": MANIFEST_VERSION, "objects": objects}
    manifest_path.write_text(json.dumps(manifest, indent=2) + "\n")
    log.info("wrote %d objects to %s in %.1f s", len(objects), args.out, time.perf_counter() - started)


if __name__ == "__main__":
    main()
