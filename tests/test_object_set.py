"""Object sets: the shipped delicate set's files, the loader's checks, a user's own folder, real drops."""

from __future__ import annotations

import json
import math
import re
import shutil
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pybullet
import pybullet_data
import pytest
import trimesh

from grasp_bench.errors import ObjectSetError
from grasp_bench.paths import object_sets_dir
from grasp_bench.scene.object_set import (
    ObjectSet,
    ObjectSpec,
    list_object_sets,
    load_object_set,
    size_class_for_width,
)

DELICATE = load_object_set("delicate")
NAMES = DELICATE.names()


def _visual_vertices(spec: ObjectSpec) -> np.ndarray:
    return trimesh.load(spec.visual_mesh, force="mesh", process=False).vertices


def _obj_parts(path: Path) -> list[trimesh.Trimesh]:
    """The convex parts of a collision OBJ, one per ``o`` group (as PyBullet reads them)."""
    vertices, groups = [], []
    for line in path.read_text().splitlines():
        if line.startswith("o "):
            groups.append([])
        elif line.startswith("v "):
            vertices.append([float(v) for v in line.split()[1:4]])
        elif line.startswith("f "):
            if not groups:
                groups.append([])
            groups[-1].append([int(i.split("/")[0]) - 1 for i in line.split()[1:]])
    vertices = np.asarray(vertices)
    return [trimesh.Trimesh(vertices, np.asarray(faces)) for faces in groups]


# ------------------------------------------------------------------------------------------------
# The shipped set
# ------------------------------------------------------------------------------------------------


def test_delicate_is_listed_and_holds_18_uniquely_named_objects():
    assert "delicate" in list_object_sets()
    assert list_object_sets() == sorted(list_object_sets())
    assert isinstance(DELICATE, ObjectSet) and DELICATE.name == "delicate"
    assert len(DELICATE.objects) == 18 and len(set(NAMES)) == 18
    assert DELICATE.root == (object_sets_dir() / "delicate").resolve()
    assert re.fullmatch(r"[0-9a-f]{64}", DELICATE.content_hash)
    assert load_object_set("delicate").content_hash == DELICATE.content_hash
    assert load_object_set(object_sets_dir() / "delicate") == DELICATE  # by name or by path: one loader


def test_most_objects_are_small_as_in_the_paper():
    classes = [o.size_class for o in DELICATE.objects]
    assert classes.count("small") >= 12, classes


def test_set_folder_stays_small():
    size = sum(f.stat().st_size for f in DELICATE.root.rglob("*") if f.is_file())
    assert size < 5_000_000


@pytest.mark.parametrize("name", NAMES)
def test_paths_are_absolute_files_inside_the_set(name):
    spec = DELICATE.get(name)
    for path in (spec.urdf, spec.visual_mesh, spec.collision_mesh):
        assert path.is_absolute() and path.is_file() and DELICATE.root in path.parents


@pytest.mark.parametrize("name", NAMES)
def test_dimensions_match_the_visual_mesh_and_the_origin_is_the_centre_of_mass(name):
    spec = DELICATE.get(name)
    mesh = trimesh.load(spec.visual_mesh, force="mesh")
    assert mesh.is_watertight
    np.testing.assert_allclose(mesh.extents, spec.dimensions_m, atol=1e-3)
    assert np.linalg.norm(mesh.center_mass) < 1e-4
    assert len(mesh.faces) < 3000


@pytest.mark.parametrize("name", NAMES)
def test_mass_friction_and_colour_are_realistic(name):
    spec = DELICATE.get(name)
    assert 0.005 <= spec.mass_kg <= 0.1
    assert 0.5 <= spec.lateral_friction <= 1.0
    assert 0.0 < spec.spinning_friction <= 0.01
    assert len(spec.rgba) == 4 and all(0.0 <= c <= 1.0 for c in spec.rgba)
    assert spec.description.strip() and "\n" not in spec.description


@pytest.mark.parametrize("name", NAMES)
def test_size_class_follows_the_graspable_width(name):
    spec = DELICATE.get(name)
    assert spec.size_class == size_class_for_width(spec.graspable_width_m)
    # The gripper holds the object across something no wider than its footprint.
    assert spec.graspable_width_m <= max(spec.dimensions_m[:2]) + 1e-9


@pytest.mark.parametrize("name", NAMES)
def test_urdf_agrees_with_the_manifest(name):
    spec = DELICATE.get(name)
    links = ET.parse(spec.urdf).getroot().findall("link")
    assert len(links) == 1
    link = links[0]
    inertial = link.find("inertial")
    assert float(inertial.find("mass").get("value")) == spec.mass_kg
    origin = inertial.find("origin")
    assert [float(v) for v in origin.get("xyz").split()] == [0.0, 0.0, 0.0]
    inertia = inertial.find("inertia")
    assert all(float(inertia.get(k)) > 0 for k in ("ixx", "iyy", "izz"))
    contact = link.find("contact")
    assert float(contact.find("lateral_friction").get("value")) == spec.lateral_friction
    assert float(contact.find("spinning_friction").get("value")) == spec.spinning_friction
    assert float(contact.find("rolling_friction").get("value")) == 0.0
    assert contact.find("stiffness") is None and contact.find("damping") is None
    visual_file = link.find("visual/geometry/mesh").get("filename")
    collision_file = link.find("collision/geometry/mesh").get("filename")
    assert (spec.urdf.parent / visual_file).resolve() == spec.visual_mesh
    assert (spec.urdf.parent / collision_file).resolve() == spec.collision_mesh
    rgba = [float(v) for v in link.find("visual/material/color").get("rgba").split()]
    assert rgba == pytest.approx(spec.rgba)


@pytest.mark.parametrize("name", NAMES)
def test_collision_mesh_is_a_few_convex_parts_covering_the_object(name):
    spec = DELICATE.get(name)
    parts = _obj_parts(spec.collision_mesh)
    assert 1 <= len(parts) <= 16
    for part in parts:
        # Hulls written to the micrometre can miss trimesh's exact is_convex; the volume test cannot.
        assert part.is_convex or part.volume / part.convex_hull.volume > 0.999
    visual = trimesh.load(spec.visual_mesh, force="mesh")
    low, high = np.min([p.bounds[0] for p in parts], axis=0), np.max([p.bounds[1] for p in parts], axis=0)
    # Parts cover the object: their joint box matches the visual box to 1.5 mm (hexagonal proxies of
    # round objects sit up to 0.134 r inside the visual radius).
    np.testing.assert_allclose(low, visual.bounds[0], atol=1.5e-3)
    np.testing.assert_allclose(high, visual.bounds[1], atol=1.5e-3)


# ------------------------------------------------------------------------------------------------
# Physics: every object, dropped 2 cm onto a table, comes to rest lying flat
# ------------------------------------------------------------------------------------------------

TIME_STEP_S = 1.0 / 240.0  # research/robot_sim.md §3: 240 Hz, 150 solver iterations
SETTLE_S = 3.0
REST_WINDOW_S = 0.25


@pytest.fixture(scope="module")
def client():
    cid = pybullet.connect(pybullet.DIRECT)
    yield cid
    pybullet.disconnect(cid)


@pytest.mark.parametrize("name", NAMES)
def test_dropped_object_comes_to_rest_flat_on_the_table(client, name):
    spec = DELICATE.get(name)
    vertices = _visual_vertices(spec)
    pybullet.resetSimulation(physicsClientId=client)
    pybullet.setGravity(0, 0, -9.81, physicsClientId=client)
    pybullet.setTimeStep(TIME_STEP_S, physicsClientId=client)
    pybullet.setPhysicsEngineParameter(numSolverIterations=150, physicsClientId=client)
    pybullet.loadURDF(str(Path(pybullet_data.getDataPath()) / "plane.urdf"), physicsClientId=client)
    start = [0.0, 0.0, -vertices[:, 2].min() + 0.02]
    body = pybullet.loadURDF(str(spec.urdf), start, physicsClientId=client)
    info = pybullet.getDynamicsInfo(body, -1, physicsClientId=client)
    assert info[0] == pytest.approx(spec.mass_kg, rel=1e-9)
    inertial_pos, inertial_orn = info[3], info[4]

    def link_pose():
        # getBasePositionAndOrientation gives the inertial frame; the meshes live in the link frame.
        pos, orn = pybullet.getBasePositionAndOrientation(body, physicsClientId=client)
        inv_pos, inv_orn = pybullet.invertTransform(inertial_pos, inertial_orn)
        pos, orn = pybullet.multiplyTransforms(pos, orn, inv_pos, inv_orn)
        return np.array(pos), np.array(pybullet.getMatrixFromQuaternion(orn)).reshape(3, 3)

    window = round(REST_WINDOW_S / TIME_STEP_S)
    for _ in range(round(SETTLE_S / TIME_STEP_S) - window):
        pybullet.stepSimulation(physicsClientId=client)
    p0, R0 = link_pose()
    for _ in range(window):
        pybullet.stepSimulation(physicsClientId=client)
    p1, R1 = link_pose()
    # Rest from the pose, not getBaseVelocity: PyBullet keeps reporting up to 2 mm/s for some bodies at
    # rest (pen, battery, hair clip) while their pose stays fixed to micrometres.
    speed = np.linalg.norm(p1 - p0) / REST_WINDOW_S
    turn = math.degrees(math.acos(np.clip((np.trace(R0.T @ R1) - 1) / 2, -1, 1))) / REST_WINDOW_S
    assert speed < 1e-3, f"{name} still moves at {1000 * speed:.2f} mm/s after {SETTLE_S} s"
    assert turn < 1.0, f"{name} still turns at {turn:.2f} deg/s after {SETTLE_S} s"
    lowest = (vertices @ R1.T + p1)[:, 2].min()
    assert abs(lowest) < 3e-3, f"{name}'s lowest point rests {1000 * lowest:.2f} mm from the table"
    tilt = math.degrees(math.acos(np.clip(R1[2, 2], -1, 1)))
    assert tilt < 10.0, f"{name} tipped {tilt:.1f} deg out of its body-frame resting pose"
    assert np.linalg.norm(p1[:2] - start[:2]) < 0.02, f"{name} rolled {np.linalg.norm(p1[:2]):.3f} m"


# ------------------------------------------------------------------------------------------------
# A user's own folder, through the same loader
# ------------------------------------------------------------------------------------------------

BOX_URDF = """<?xml version="1.0"?>
<robot name="block">
  <link name="block">
    <contact>
      <lateral_friction value="0.8"/><spinning_friction value="0.002"/><rolling_friction value="0"/>
    </contact>
    <inertial>
      <origin xyz="0 0 0"/><mass value="0.02"/>
      <inertia ixx="3e-6" ixy="0" ixz="0" iyy="3e-6" iyz="0" izz="3e-6"/>
    </inertial>
    <visual><geometry><mesh filename="meshes/block.obj"/></geometry></visual>
    <collision><geometry><mesh filename="meshes/block.obj"/></geometry></collision>
  </link>
</robot>
"""


def _entry(**overrides) -> dict:
    entry = {
        "name": "block",
        "urdf": "block.urdf",
        "visual_mesh": "meshes/block.obj",
        "mass_kg": 0.02,
        "lateral_friction": 0.8,
        "spinning_friction": 0.002,
        "rgba": [0.8, 0.6, 0.3, 1.0],
        "dimensions_m": [0.03, 0.03, 0.03],
        "graspable_width_m": 0.03,
        "size_class": "small",
        "description": "3 cm toy block",
    }
    entry.update(overrides)
    return entry


def _write_set(folder: Path, objects: list[dict] | None = None, **top) -> Path:
    (folder / "meshes").mkdir(parents=True, exist_ok=True)
    trimesh.creation.box(extents=(0.03, 0.03, 0.03)).export(folder / "meshes" / "block.obj")
    (folder / "block.urdf").write_text(BOX_URDF)
    manifest = {"name": "my_set", "version": 1, "objects": objects if objects is not None else [_entry()]}
    manifest.update(top)
    (folder / "manifest.json").write_text(json.dumps(manifest))
    return folder


def test_user_folder_loads_through_the_same_function(tmp_path):
    folder = _write_set(tmp_path / "my_set")
    by_path = load_object_set(folder)
    assert load_object_set(str(folder)) == by_path
    assert by_path.name == "my_set" and by_path.names() == ("block",) and by_path.root == folder.resolve()
    spec = by_path.get("block")
    # No collision_mesh in the manifest: the visual mesh doubles as the collision mesh.
    assert spec.collision_mesh == spec.visual_mesh == folder.resolve() / "meshes" / "block.obj"
    assert spec.urdf.is_absolute() and spec.rgba == (0.8, 0.6, 0.3, 1.0) and spec.dimensions_m == (0.03,) * 3
    mesh = trimesh.load(spec.visual_mesh, force="mesh")
    np.testing.assert_allclose(mesh.extents, spec.dimensions_m, atol=1e-3)


def test_content_hash_covers_every_referenced_file(tmp_path):
    folder = _write_set(tmp_path / "my_set")
    before = load_object_set(folder).content_hash
    moved = shutil.copytree(folder, tmp_path / "elsewhere")
    assert load_object_set(moved).content_hash == before  # relative paths: the folder can move
    with (folder / "meshes" / "block.obj").open("a") as f:
        f.write("# edited\n")
    assert load_object_set(folder).content_hash != before
    (moved / "block.urdf").write_text(BOX_URDF.replace('value="0.8"', 'value="0.9"'))
    assert load_object_set(moved).content_hash != before


def test_size_class_boundaries():
    assert size_class_for_width(0.0086) == "small"
    assert size_class_for_width(0.0399) == "small"
    assert size_class_for_width(0.04) == "medium"
    assert size_class_for_width(0.0699) == "medium"
    assert size_class_for_width(0.07) == "large"
    assert size_class_for_width(0.10) == "large"
    for bad in (0.0, -0.01, 0.1001, float("nan"), "0.03", True):
        with pytest.raises(ObjectSetError, match="graspable width"):
            size_class_for_width(bad)


# ------------------------------------------------------------------------------------------------
# Bad input: every problem is an ObjectSetError that names it
# ------------------------------------------------------------------------------------------------


def test_unknown_object_name_lists_the_valid_names():
    with pytest.raises(ObjectSetError, match=r"no object named 'spork'.*lip_balm.*teaspoon"):
        DELICATE.get("spork")


def test_unknown_set_name_or_missing_folder(tmp_path):
    with pytest.raises(ObjectSetError, match=r"no object set 'no_such_set'.*shipped: .*delicate"):
        load_object_set("no_such_set")
    with pytest.raises(ObjectSetError, match="no folder at"):
        load_object_set(tmp_path / "missing")


def test_folder_without_manifest(tmp_path):
    with pytest.raises(ObjectSetError, match=r"has no manifest\.json"):
        load_object_set(tmp_path)


def test_missing_mesh_file_names_the_path(tmp_path):
    folder = _write_set(tmp_path / "s")
    (folder / "meshes" / "block.obj").unlink()
    with pytest.raises(ObjectSetError, match=r"visual_mesh file not found: .*meshes/block\.obj"):
        load_object_set(folder)


def test_missing_urdf_names_the_path(tmp_path):
    folder = _write_set(tmp_path / "s", [_entry(urdf="nope.urdf")])
    with pytest.raises(ObjectSetError, match=r"urdf file not found: .*nope\.urdf"):
        load_object_set(folder)


def test_malformed_json(tmp_path):
    folder = _write_set(tmp_path / "s")
    (folder / "manifest.json").write_text('{"name": "s", "objects": [')
    with pytest.raises(ObjectSetError, match="not valid JSON"):
        load_object_set(folder)


@pytest.mark.parametrize("field", ["mass_kg", "urdf", "size_class", "description"])
def test_missing_field_names_the_field_and_the_object(tmp_path, field):
    entry = _entry()
    del entry[field]
    folder = _write_set(tmp_path / "s", [entry])
    with pytest.raises(ObjectSetError, match=rf"objects\[0\] \('block'\) is missing required field '{field}'"):
        load_object_set(folder)


@pytest.mark.parametrize(
    "overrides, message",
    [
        ({"mass_kg": "20 g"}, r"'mass_kg' must be a finite number"),
        ({"mass_kg": True}, r"'mass_kg' must be a finite number"),
        ({"mass_kg": 0.0}, r"outside \(0, 10\] kg"),
        ({"mass_kg": 12.0}, r"outside \(0, 10\] kg"),
        ({"rgba": [1, 0, 0]}, r"'rgba' must be a list of 4 finite numbers"),
        ({"rgba": [1, 0, 0, 2]}, r"'rgba' must be 4 numbers in \[0, 1\]"),
        ({"dimensions_m": [0.03, 0.03, -0.03]}, r"'dimensions_m' must be 3 positive extents"),
        ({"lateral_friction": 0}, r"'lateral_friction' must be a positive number"),
        ({"size_class": "tiny"}, r"'size_class' must be one of small, medium, large"),
        ({"size_class": "medium"}, r"size_class 'medium' does not match graspable_width_m 0.03 m"),
        ({"graspable_width_m": 0.5, "size_class": "large"}, r"beyond the 0.10 m"),
        ({"name": 7}, r"'name' must be a non-empty string"),
        ({"visual_mesh": "/abs/block.obj"}, r"must be a path relative to the set folder"),
        ({"colour": "red"}, r"unknown field\(s\) colour"),
    ],
)
def test_wrong_values_name_the_problem(tmp_path, overrides, message):
    folder = _write_set(tmp_path / "s", [_entry(**overrides)])
    with pytest.raises(ObjectSetError, match=message):
        load_object_set(folder)


def test_duplicate_names(tmp_path):
    folder = _write_set(tmp_path / "s", [_entry(), _entry()])
    with pytest.raises(ObjectSetError, match="'block' appears twice"):
        load_object_set(folder)


@pytest.mark.parametrize(
    "top, message",
    [
        ({"version": 2}, "version 2 is not supported"),
        ({"objects": []}, "'objects' must be a non-empty list"),
        ({"extra": 1}, r"unknown key\(s\) extra"),
    ],
)
def test_bad_top_level(tmp_path, top, message):
    folder = _write_set(tmp_path / "s", **top)
    with pytest.raises(ObjectSetError, match=message):
        load_object_set(folder)


# ------------------------------------------------------------------------------------------------
# Regeneration (slow: runs coacd)
# ------------------------------------------------------------------------------------------------


@pytest.mark.slow
def test_regeneration_reproduces_the_committed_files(tmp_path):
    pytest.importorskip("coacd")
    pytest.importorskip("manifold3d")
    import importlib.util
    import sys

    script = DELICATE.root.parent / "generate_delicate.py"
    module_spec = importlib.util.spec_from_file_location("generate_delicate", script)
    generator = importlib.util.module_from_spec(module_spec)
    sys.modules["generate_delicate"] = generator  # dataclasses resolve annotations through sys.modules
    try:
        module_spec.loader.exec_module(generator)
        generator.main(["--out", str(tmp_path)])
    finally:
        del sys.modules["generate_delicate"]
    assert load_object_set(tmp_path).content_hash == DELICATE.content_hash
