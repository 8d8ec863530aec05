"""Generate the ``semantic`` object set: objects with named parts, for the grounding suites (issue 19).

Run from the repository root (needs the ``objects`` extra's manifold3d for the booleans)::

    python benchmarks/generate_semantic_set.py

The FineGrasp paper's semantic-grasping experiments use five objects with distinct parts (a hand cream
with its cap, a cup with its handle, a toy crane with its arm, a tiger figurine with its head, pliers with
two handles) and five object-grounding targets (an orange duck, a green box, a globe, a lip balm, a metal
workpiece) among clutter. This script builds the ones the ``delicate`` set lacks the same way
``object_sets/generate_delicate.py`` builds that set (primitives, lofts and hulls at real size, body frame
at the centre of mass with the resting facet down), with one difference: every object is modelled as a
list of convex pieces, each tagged with the part it belongs to, so the collision mesh holds one ``o``
group per piece (named ``<object>_<part>_NN``) and the manifest's ``parts`` field names the part of each
group in file order. The physics reports which piece a finger touches; the part label says whether
that piece is "the handle of the cup".

The clutter around the targets is the ``delicate`` set, copied byte for byte (its own files stay
untouched, so its content hash does not change); its hand cream tube and pliers are replaced here by the
part-labelled versions of the same shapes. Reruns write byte-identical files (no random step).
"""

from __future__ import annotations

import argparse
import json
import logging
import math
import shutil
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

import numpy as np
import trimesh
from manifold3d import CrossSection, Manifold

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))  # run as a script from anywhere: object_sets/ is a folder of the checkout

from object_sets import generate_delicate as gd  # noqa: E402  (the delicate set's modelling helpers)

from grasp_bench.scene.object_set import MANIFEST_NAME, MANIFEST_VERSION, size_class_for_width  # noqa: E402
from grasp_bench.sensors.materials import IR_MATERIALS_FILE  # noqa: E402

log = logging.getLogger("generate_semantic_set")

SET_NAME = "semantic"
OUT_DIR = REPO / "object_sets" / SET_NAME
DELICATE_DIR = REPO / "object_sets" / "delicate"
IR_MATERIALS = {"cup": "matte", "toy_crane": "matte", "tiger_figurine": "matte", "orange_duck": "matte",
                "green_box": "matte", "globe": "matte", "metal_workpiece": "shiny_metal"}
"""IR class of the new objects (grasp_bench/sensors/materials.py): glazed porcelain, painted plastic, vinyl
and card scatter the projector's pattern diffusely; milled aluminium mirrors it. The two rebuilt delicate
objects keep their classes from the delicate set's file."""
REPLACED = ("hand_cream_tube", "pliers")
"""Delicate objects this set rebuilds with part labels (same shapes, pieces grouped by part)."""

Pieces = list[tuple[str, Manifold]]
"""(part name, convex solid in millimetres) in modelling order."""


def _hull(*solids: Manifold) -> Manifold:
    return Manifold.batch_hull(list(solids))


# --------------------------------------------------------------------------------------------------
# Part objects: each builder returns its convex pieces, tagged with their parts (millimetres).
# --------------------------------------------------------------------------------------------------


def pieces_hand_cream_tube() -> Pieces:
    # The delicate set's 30 ml tube (generate_delicate.build_hand_cream_tube), split at the cap.
    n = 10
    stations = [(t * 86.0, 15.0 + 7.5 * t, 15.0 * (1 - t) + 1.4 * t, 0.0) for t in (i / n for i in range(n + 1))]
    body = gd.loft_x(stations, ring=28)
    crimp = gd.box(85.0, 94.0, -22.8, 22.8, -0.8, 0.8)
    shoulder = gd.lathe([(0.0, -6.0), (9.0, -6.0), (15.0, 0.5), (0.0, 0.5)], 28)
    cap = gd.lathe([(0.0, -26.0), (12.2, -26.0), (13.0, -25.2), (13.0, -5.5), (0.0, -5.5)], 28)
    return [("tube", _hull(body)), ("tube", crimp), ("tube", shoulder), ("cap", cap)]


def pieces_cup() -> Pieces:
    # Porcelain espresso cup: Ø 62 mm, 62 mm tall, 3.5 mm wall on a 5 mm base, a 10 mm thick loop handle.
    r_out, r_in, height, base = 31.0, 27.5, 62.0, 5.0
    segments = 16  # wall pieces: each a hull of a 22.5-degree annulus sector (0.8 mm sag inside)
    pieces: Pieces = [("body", Manifold.cylinder(base, r_out, r_out, 48))]
    for k in range(segments):
        # Each sector reaches 0.01 rad into the next: neighbours that only share a face leave the union
        # open (not watertight) under manifold3d 3.x.
        a0, a1 = 2 * math.pi * k / segments, 2 * math.pi * (k + 1) / segments + 0.01
        corners = [(r * math.cos(a), r * math.sin(a), z)
                   for r in (r_in, r_out) for a in np.linspace(a0, a1, 4) for z in (0.0, height)]
        pieces.append(("body", Manifold.hull_points(np.asarray(corners))))
    # The handle, a C in the x-z plane on the +x side: upper arm, grip, lower arm (8 x 10 mm section).
    pieces += [
        ("handle", gd.box(29.0, 52.0, -5.0, 5.0, 46.0, 54.0)),
        ("handle", gd.box(44.0, 52.0, -5.0, 5.0, 18.0, 54.0)),
        ("handle", gd.box(29.0, 52.0, -5.0, 5.0, 18.0, 26.0)),
    ]
    return pieces


def pieces_toy_crane() -> Pieces:
    # Toy mobile crane (1:50 plastic type): 80 x 34 mm chassis on four wheels, cab and turret, and a
    # 95 mm boom of 10 x 9 mm raised 25 degrees over the front.
    pieces: Pieces = [("body", gd.box(-40.0, 40.0, -15.0, 15.0, 6.0, 18.0))]
    for x in (-26.0, 26.0):
        for y in (-17.0, 17.0):
            wheel = Manifold.cylinder(6.0, 7.0, 7.0, 20).rotate((90.0, 0.0, 0.0)).translate((x, y + 3.0, 7.0))
            pieces.append(("body", wheel))
    pieces.append(("body", gd.box(14.0, 38.0, -14.0, 14.0, 18.0, 36.0)))  # the driver's cab, at the front
    pieces.append(("body", Manifold.cylinder(10.0, 13.0, 13.0, 28).translate((-14.0, 0.0, 18.0))))  # turret
    boom = gd.box(0.0, 95.0, -5.0, 5.0, -4.5, 4.5).rotate((0.0, -25.0, 0.0)).translate((-22.0, 0.0, 33.0))
    pieces.append(("arm", boom))
    return pieces


def pieces_tiger_figurine() -> Pieces:
    # Hand-painted tiger figurine (Schleich type, walking): 112 mm nose to tail, 58 mm to the ears.
    def blob(points, radius):
        return gd.hull_of_spheres(np.asarray(points, float), radius, 12)

    pieces: Pieces = [("body", blob([(-30.0, 0.0, 34.0), (22.0, 0.0, 36.0)], 12.0))]  # torso
    for x in (-30.0, 20.0):
        for y in (-7.0, 7.0):
            pieces.append(("body", blob([(x, y, 4.0), (x, y, 28.0)], 4.0)))  # legs
    pieces.append(("body", blob([(-42.0, 0.0, 38.0), (-56.0, 0.0, 22.0)], 2.5)))  # tail
    pieces.append(("head", blob([(40.0, 0.0, 44.0), (46.0, 0.0, 42.0)], 11.0)))  # head, muzzle
    pieces.append(("head", blob([(37.0, -6.0, 56.0), (37.0, 6.0, 56.0)], 3.0)))  # ears
    return pieces


def pieces_pliers() -> Pieces:
    # The delicate set's mini long-nose pliers (generate_delicate.build_pliers) as head, rivet and two
    # handles; the jaw slit stays in the visual mesh only (0.7 mm, below what the hulls resolve).
    def handle(side: float) -> Manifold:
        section = CrossSection.batch_hull([gd.circle(4.0, -6.0, 3.5 * side, 16), gd.circle(5.5, -74.0, 17.0 * side, 20)])
        return gd.extrude_z(section, -5.0, 5.0)

    nose = gd.extrude_z(CrossSection.batch_hull([gd.circle(6.5, 2.0, 0.0, 24), gd.circle(1.4, 45.0, 0.0, 12)]), -3.5, 3.5)
    joint = gd.extrude_z(gd.circle(9.0, 0.0, 0.0, 32), -3.5, 3.5)
    rivet = Manifold.cylinder(8.4, 3.0, 3.0, 20).translate((0.0, 0.0, -4.2))
    return [("head", nose), ("head", joint), ("head", rivet), ("handle_a", handle(1.0)), ("handle_b", handle(-1.0))]


# --------------------------------------------------------------------------------------------------
# Object-grounding targets the delicate set lacks: one part each (the whole object).
# --------------------------------------------------------------------------------------------------


def pieces_orange_duck() -> Pieces:
    # Bath duck (classic rubber-duck type): 58 x 44 x 52 mm hollow vinyl.
    body = gd.hull_of_spheres(np.array([(-12.0, 0.0, 14.0), (10.0, 0.0, 14.0)]), 14.0, 16).scale((1.0, 1.5, 1.0))
    head = gd.hull_of_spheres(np.array([(12.0, 0.0, 38.0)]), 13.0, 16)
    beak = _hull(gd.box(22.0, 29.0, -6.0, 6.0, 32.0, 37.0))
    tail = _hull(gd.box(-30.0, -24.0, -5.0, 5.0, 16.0, 26.0))
    return [("duck", body), ("duck", head), ("duck", beak), ("duck", tail)]


def pieces_green_box() -> Pieces:
    # Small folding card box (jewellery / tea-sample type): 65 x 38 x 28 mm.
    return [("box", gd.box(-32.5, 32.5, -19.0, 19.0, 0.0, 28.0))]


def pieces_globe() -> Pieces:
    # Mini desk globe: Ø 60 mm ball on a Ø 44 mm weighted foot with a 10 mm stem.
    ball = Manifold.sphere(30.0, 32).translate((0.0, 0.0, 44.0))
    stem = Manifold.cylinder(12.0, 4.0, 4.0, 16).translate((0.0, 0.0, 4.0))
    foot = Manifold.cylinder(5.0, 22.0, 20.0, 32)
    return [("globe", ball), ("globe", stem), ("globe", foot)]


def pieces_metal_workpiece() -> Pieces:
    # Milled aluminium step block (a fixture part): 50 x 30 mm, 10 mm base and a 20 mm-long 22 mm step.
    return [("workpiece", gd.box(-25.0, 25.0, -15.0, 15.0, 0.0, 10.0)),
            ("workpiece", gd.box(5.0, 25.0, -15.0, 15.0, 10.0, 22.0))]


@dataclass(frozen=True)
class PartDesign:
    name: str
    build: Callable[[], Pieces]
    mass_kg: float | None
    """None: volume x ``density_g_cm3`` of the modelled solid."""
    lateral_friction: float
    rgba: tuple[float, float, float, float]
    graspable_width_m: float
    description: str
    density_g_cm3: float | None = None
    labelled: bool = True
    """False: the pieces are one part (the whole object) and the manifest names no parts."""


# Masses: typical retail weights, or volume x material density where the description says so. Friction
# as the delicate set (research/robot_sim.md §3): hard smooth plastic and metal 0.4-0.5, textured or
# painted plastic 0.6-0.7, glazed porcelain 0.5, card 0.6, soft vinyl 0.8.
DESIGNS: tuple[PartDesign, ...] = (
    PartDesign("hand_cream_tube", pieces_hand_cream_tube, 0.040, 0.6, (0.94, 0.91, 0.82, 1.0), 0.026,
               "30 ml hand cream tube (the delicate set's shape): Ø 26 mm screw cap, 120 mm long; ~40 g full; parts cap, tube"),
    PartDesign("cup", pieces_cup, None, 0.5, (0.92, 0.92, 0.95, 1.0), 0.010,
               "Porcelain espresso cup: Ø 62 x 62 mm, 3.5 mm wall, 10 mm loop handle; mass = volume x 2.4 g/cm3; "
               "parts body, handle", density_g_cm3=2.4),
    PartDesign("toy_crane", pieces_toy_crane, 0.065, 0.6, (0.95, 0.75, 0.05, 1.0), 0.010,
               "Toy mobile crane (1:50 plastic type): 80 x 34 mm chassis, 95 mm boom 10 x 9 mm raised 25 deg; ~65 g; "
               "parts body, arm"),
    PartDesign("tiger_figurine", pieces_tiger_figurine, 0.045, 0.7, (0.90, 0.50, 0.10, 1.0), 0.022,
               "Tiger figurine (Schleich type): 112 mm long, 58 mm tall, Ø 22 mm head; ~45 g painted PVC; parts body, head"),
    PartDesign("pliers", pieces_pliers, 0.070, 0.8, (0.70, 0.06, 0.06, 1.0), 0.011,
               "Mini long-nose pliers (the delicate set's shape): 125 mm, 11 mm dipped grips; ~70 g; "
               "parts head, handle_a (+y), handle_b (-y)"),
    PartDesign("orange_duck", pieces_orange_duck, 0.018, 0.8, (1.00, 0.50, 0.05, 1.0), 0.026,
               "Orange bath duck (rubber-duck type): 58 x 44 x 52 mm hollow vinyl, ~18 g", labelled=False),
    PartDesign("green_box", pieces_green_box, 0.022, 0.6, (0.15, 0.60, 0.20, 1.0), 0.038,
               "Green folding card box (tea-sample type): 65 x 38 x 28 mm, ~22 g", labelled=False),
    PartDesign("globe", pieces_globe, 0.060, 0.5, (0.20, 0.45, 0.85, 1.0), 0.060,
               "Mini desk globe: Ø 60 mm ball on a Ø 44 mm foot, 74 mm tall, ~60 g", labelled=False),
    PartDesign("metal_workpiece", pieces_metal_workpiece, None, 0.4, (0.70, 0.72, 0.75, 1.0), 0.030,
               "Milled aluminium step block: 50 x 30 x 22 mm; mass = volume x 2.70 g/cm3", density_g_cm3=2.70,
               labelled=False),
)


# --------------------------------------------------------------------------------------------------
# Files
# --------------------------------------------------------------------------------------------------


def generate(design: PartDesign, out_dir: Path) -> dict:
    """Write one object's meshes and URDF; returns its manifest entry."""
    pieces = design.build()
    visual_mm = gd.union(*(solid for _, solid in pieces))
    design_mesh = gd.to_trimesh(visual_mm)
    hulls_design = [gd.to_trimesh(solid).convex_hull for _, solid in pieces]
    support = trimesh.util.concatenate(hulls_design)
    transform = gd.body_frame(design_mesh, support)
    mesh = gd.in_frame(design_mesh, transform)
    if len(mesh.faces) > gd.MAX_VISUAL_FACES:
        raise RuntimeError(f"{design.name}: {len(mesh.faces)} visual faces, more than {gd.MAX_VISUAL_FACES}")
    hulls = [gd.in_frame(h, transform) for h in hulls_design]
    counters: dict[str, int] = {}
    groups = []
    for (part, _), hull in zip(pieces, hulls):
        k = counters.get(part, 0)
        counters[part] = k + 1
        groups.append((f"{design.name}_{part}_{k:02d}", hull))
    meshes = out_dir / "meshes"
    (meshes / f"{design.name}.obj").write_text(gd.obj_text([(design.name, mesh)], f"{design.name}: visual mesh"))
    (meshes / f"{design.name}_collision.obj").write_text(gd.obj_text(
        groups, f"{design.name}: {len(groups)} convex piece(s), one 'o' group each, named object_part_NN"))
    mass = design.mass_kg
    if mass is None:
        mass = round(float(mesh.volume) * 1e6 * design.density_g_cm3 / 1000.0, 4)  # m^3 -> cm^3 -> kg
    urdf = gd.urdf_text(_AsDelicate(design, mass), mesh)
    (out_dir / f"{design.name}.urdf").write_text(urdf.replace("object_sets/generate_delicate.py",
                                                              "benchmarks/generate_semantic_set.py"))
    extents = mesh.bounds[1] - mesh.bounds[0]
    entry = {
        "name": design.name,
        "urdf": f"{design.name}.urdf",
        "visual_mesh": f"meshes/{design.name}.obj",
        "collision_mesh": f"meshes/{design.name}_collision.obj",
        "mass_kg": mass,
        "lateral_friction": design.lateral_friction,
        "spinning_friction": gd.SPINNING_FRICTION,
        "rgba": list(design.rgba),
        "dimensions_m": [round(float(e), 6) for e in extents],
        "graspable_width_m": design.graspable_width_m,
        "size_class": size_class_for_width(design.graspable_width_m),
        "description": design.description,
    }
    if design.labelled:
        entry["parts"] = [part for part, _ in pieces]
    log.info("%-16s %4d faces, %2d pieces, %.1f g", design.name, len(mesh.faces), len(groups), 1000 * mass)
    return entry


@dataclass(frozen=True)
class _AsDelicate:
    """The fields ``generate_delicate.urdf_text`` reads, for a PartDesign with its final mass."""

    design: PartDesign
    mass_kg: float

    def __getattr__(self, name):
        return getattr(self.design, name)


def copy_delicate(out_dir: Path) -> list[dict]:
    """Copy the delicate objects this set does not rebuild (files byte for byte); their manifest entries."""
    manifest = json.loads((DELICATE_DIR / MANIFEST_NAME).read_text())
    entries = []
    for entry in manifest["objects"]:
        if entry["name"] in REPLACED:
            continue
        for key in ("urdf", "visual_mesh", "collision_mesh"):
            if key in entry:
                shutil.copyfile(DELICATE_DIR / entry[key], out_dir / entry[key])
        entries.append(entry)
    return entries


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--out", type=Path, default=OUT_DIR, help="output folder (default: %(default)s)")
    args = parser.parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(message)s")
    (args.out / "meshes").mkdir(parents=True, exist_ok=True)
    objects = [generate(design, args.out) for design in DESIGNS] + copy_delicate(args.out)
    manifest = {"name": SET_NAME, "version": MANIFEST_VERSION, "objects": objects}
    materials = json.loads((DELICATE_DIR / IR_MATERIALS_FILE).read_text())
    materials["materials"] = {**materials["materials"], **IR_MATERIALS}
    (args.out / IR_MATERIALS_FILE).write_text(json.dumps(materials, indent=2) + "\n")
    (args.out / MANIFEST_NAME).write_text(json.dumps(manifest, indent=2) + "\n")
    log.info("wrote %d objects to %s", len(objects), args.out)


if __name__ == "__main__":
    main()
