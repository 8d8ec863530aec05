"""Object sets: one loader for the shipped sets and for a user's own folder.

An object set is a folder holding ``manifest.json`` and the files it names::

    {"name": "my_set", "version": 1, "objects": [
        {"name": "cube", "urdf": "cube.urdf", "visual_mesh": "meshes/cube.obj",
         "collision_mesh": "meshes/cube_collision.obj", "mass_kg": 0.02, "lateral_friction": 0.8,
         "spinning_friction": 0.002, "rgba": [0.8, 0.2, 0.2, 1.0], "dimensions_m": [0.03, 0.03, 0.03],
         "graspable_width_m": 0.03, "size_class": "small", "description": "3 cm wooden cube"}]}

* Paths are relative to the set folder (``/`` separators), so a set can be moved or shipped as is.
* ``collision_mesh`` may be omitted: the visual mesh is then used as its own collision mesh. A collision
  OBJ with several ``o`` groups is read by PyBullet as a compound of convex hulls, one per group.
* The URDF's mass should equal ``mass_kg``; this loader does not read URDFs (the physics backends do).
* ``dimensions_m`` are the x, y, z extents of the visual mesh's bounding box in the body frame;
  ``graspable_width_m`` is the narrowest width across which a parallel gripper can hold the object, and
  ``size_class`` must be the class of that width (:func:`size_class_for_width`).
* Unknown keys are an error, so a misspelt optional field is not silently ignored.

Shipped sets live under :func:`grasp_bench.paths.object_sets_dir` (the repository's ``object_sets/``);
``object_sets/README.md`` describes them and how to regenerate the ``delicate`` set.
"""

from __future__ import annotations

import hashlib
import json
import math
import xml.etree.ElementTree as ElementTree
from dataclasses import dataclass
from pathlib import Path, PurePosixPath
from typing import Any

from grasp_bench.errors import ObjectSetError
from grasp_bench.paths import object_sets_dir

__all__ = [
    "ObjectSpec",
    "ObjectSet",
    "load_object_set",
    "list_object_sets",
    "size_class_for_width",
    "MANIFEST_NAME",
    "MANIFEST_VERSION",
    "SIZE_CLASSES",
]

MANIFEST_NAME = "manifest.json"
MANIFEST_VERSION = 1
SIZE_CLASSES = ("small", "medium", "large")
# Upper bounds of the size classes, metres of gripper width (the FineGrasp paper's split: small < 4 cm,
# medium 4-7 cm, large 7-10 cm).
_SIZE_CLASS_LIMITS_M = ((0.04, "small"), (0.07, "medium"), (0.10, "large"))
_MAX_MASS_KG = 10.0

_REQUIRED_FIELDS = (
    "name", "urdf", "visual_mesh", "mass_kg", "lateral_friction", "spinning_friction", "rgba",
    "dimensions_m", "graspable_width_m", "size_class", "description",
)
_OPTIONAL_FIELDS = ("collision_mesh", "parts")
_TOP_LEVEL_FIELDS = ("name", "version", "objects")


@dataclass(frozen=True)
class ObjectSpec:
    """One object of a set, as its manifest describes it. Every path is absolute."""

    name: str
    """Unique name within the set (used in scenes, results and grounding prompts)."""
    urdf: Path
    """Single-link URDF whose link frame is the body frame (origin at the centre of mass)."""
    visual_mesh: Path
    """Visual mesh in the body frame, metres."""
    collision_mesh: Path
    """Collision mesh (convex parts as ``o`` groups), or the visual mesh when the manifest names none."""
    mass_kg: float
    """Mass, kilograms."""
    lateral_friction: float
    """Coulomb friction coefficient of the object's surface (PyBullet multiplies it with the other body's)."""
    spinning_friction: float
    """Torsional friction about the contact normal, PyBullet units (metres)."""
    rgba: tuple[float, float, float, float]
    """Colour, each channel in [0, 1]."""
    dimensions_m: tuple[float, float, float]
    """x, y, z extents of the visual mesh's bounding box in the body frame, metres."""
    graspable_width_m: float
    """Narrowest width across which a parallel gripper can hold the object, metres."""
    size_class: str
    """``small`` / ``medium`` / ``large``: the class of ``graspable_width_m``."""
    description: str
    """One line: the real object it models and where its dimensions come from."""
    parts: tuple[str, ...] = ()
    """Part name of each convex piece (``o`` group) of ``collision_mesh``, in file order ("cap", "tube");
    empty: the object has no named parts (the whole object is one part)."""


@dataclass(frozen=True)
class ObjectSet:
    """A loaded, validated object set."""

    name: str
    """The set's name from its manifest."""
    root: Path
    """Absolute path of the set folder."""
    objects: tuple[ObjectSpec, ...]
    """The objects in manifest order."""
    content_hash: str
    """sha256 (hex) of the manifest and every file it references, so results can name the exact set."""

    def names(self) -> tuple[str, ...]:
        """Object names in manifest order."""
        return tuple(o.name for o in self.objects)

    def get(self, name: str) -> ObjectSpec:
        """The object called ``name``; raises :class:`ObjectSetError` listing the valid names if absent."""
        for spec in self.objects:
            if spec.name == name:
                return spec
        raise ObjectSetError(
            f"object set {self.name!r} has no object named {name!r}; valid names: {', '.join(self.names())}"
        )


def size_class_for_width(width_m: float) -> str:
    """The size class of a graspable width: small < 0.04 m <= medium < 0.07 m <= large <= 0.10 m."""
    if isinstance(width_m, bool) or not isinstance(width_m, (int, float)) or not math.isfinite(width_m):
        raise ObjectSetError(f"graspable width must be a finite number of metres, got {width_m!r}")
    if width_m <= 0:
        raise ObjectSetError(f"graspable width must be positive, got {width_m} m")
    for limit, size_class in _SIZE_CLASS_LIMITS_M:
        if width_m < limit:
            return size_class
    if width_m <= _SIZE_CLASS_LIMITS_M[-1][0]:
        return "large"
    raise ObjectSetError(
        f"graspable width {width_m} m is beyond the 0.10 m the size classes cover (and the gripper's "
        "opening); give the narrowest width across which a parallel gripper can hold the object, in metres"
    )


def list_object_sets() -> list[str]:
    """Names of the shipped object sets (folders under ``object_sets/`` holding a manifest), sorted."""
    root = object_sets_dir()
    if not root.is_dir():
        return []
    return sorted(p.name for p in root.iterdir() if (p / MANIFEST_NAME).is_file())


def load_object_set(name_or_path: str | Path) -> ObjectSet:
    """Load a shipped set by name (e.g. ``"delicate"``) or any folder holding a ``manifest.json``.

    A ``Path`` is always a folder; a string is a shipped set's name if one has that name, else a folder.
    Raises :class:`ObjectSetError` naming the problem and how to fix it.
    """
    root = _resolve_root(name_or_path)
    manifest_path = root / MANIFEST_NAME
    if not manifest_path.is_file():
        raise ObjectSetError(
            f"object set folder {root} has no {MANIFEST_NAME}; add one (format: object_sets/README.md)"
        )
    manifest_bytes = manifest_path.read_bytes()
    try:
        manifest = json.loads(manifest_bytes.decode("utf-8"))
    except (UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise ObjectSetError(f"{manifest_path} is not valid JSON ({exc}); fix the file's syntax") from exc
    set_name, entries = _check_top_level(manifest, manifest_path)
    objects = []
    seen: set[str] = set()
    for index, entry in enumerate(entries):
        spec = _parse_object(entry, index, root, manifest_path)
        if spec.name in seen:
            raise ObjectSetError(f"{manifest_path}: object name {spec.name!r} appears twice; names must be unique")
        seen.add(spec.name)
        objects.append(spec)
    return ObjectSet(
        name=set_name, root=root, objects=tuple(objects), content_hash=_content_hash(manifest_bytes, root, objects)
    )


def _resolve_root(name_or_path: str | Path) -> Path:
    if isinstance(name_or_path, Path):
        candidate = name_or_path
    elif isinstance(name_or_path, str) and name_or_path:
        shipped = object_sets_dir() / name_or_path
        is_bare_name = "/" not in name_or_path and "\\" not in name_or_path and name_or_path not in (".", "..")
        candidate = shipped if is_bare_name and (shipped / MANIFEST_NAME).is_file() else Path(name_or_path)
    else:
        raise ObjectSetError(
            f"object set must be a shipped set name or a folder path, got {name_or_path!r}; "
            f"shipped sets: {', '.join(list_object_sets()) or 'none'}"
        )
    candidate = candidate.expanduser()
    if not candidate.is_dir():
        raise ObjectSetError(
            f"no object set {str(name_or_path)!r}: not a shipped set (shipped: "
            f"{', '.join(list_object_sets()) or 'none'}) and no folder at {candidate.resolve()}"
        )
    return candidate.resolve()


def _check_top_level(manifest: Any, where: Path) -> tuple[str, list]:
    if not isinstance(manifest, dict):
        raise ObjectSetError(f"{where}: the manifest must be a JSON object with keys {', '.join(_TOP_LEVEL_FIELDS)}")
    unknown = sorted(set(manifest) - set(_TOP_LEVEL_FIELDS))
    if unknown:
        raise ObjectSetError(
            f"{where}: unknown key(s) {', '.join(unknown)}; allowed: {', '.join(_TOP_LEVEL_FIELDS)}"
        )
    for key in _TOP_LEVEL_FIELDS:
        if key not in manifest:
            raise ObjectSetError(f"{where}: missing required key {key!r}")
    name, version, entries = manifest["name"], manifest["version"], manifest["objects"]
    if not isinstance(name, str) or not name:
        raise ObjectSetError(f"{where}: 'name' must be a non-empty string, got {name!r}")
    if isinstance(version, bool) or version != MANIFEST_VERSION:
        raise ObjectSetError(
            f"{where}: manifest version {version!r} is not supported; this grasp_bench reads version {MANIFEST_VERSION}"
        )
    if not isinstance(entries, list) or not entries:
        raise ObjectSetError(f"{where}: 'objects' must be a non-empty list of object entries")
    return name, entries


def _parse_object(entry: Any, index: int, root: Path, where: Path) -> ObjectSpec:
    if not isinstance(entry, dict):
        raise ObjectSetError(f"{where}: objects[{index}] must be a JSON object, got {type(entry).__name__}")
    label = f"objects[{index}]" + (f" ({entry['name']!r})" if isinstance(entry.get("name"), str) else "")
    for key in _REQUIRED_FIELDS:
        if key not in entry:
            raise ObjectSetError(f"{where}: {label} is missing required field {key!r}")
    unknown = sorted(set(entry) - set(_REQUIRED_FIELDS) - set(_OPTIONAL_FIELDS))
    if unknown:
        raise ObjectSetError(
            f"{where}: {label} has unknown field(s) {', '.join(unknown)}; allowed: "
            f"{', '.join(_REQUIRED_FIELDS + _OPTIONAL_FIELDS)}"
        )

    def fail(key: str, expected: str) -> ObjectSetError:
        return ObjectSetError(f"{where}: {label} field {key!r} must be {expected}, got {entry[key]!r}")

    def text(key: str) -> str:
        value = entry[key]
        if not isinstance(value, str) or not value.strip():
            raise fail(key, "a non-empty string")
        return value

    def number(key: str) -> float:
        value = entry[key]
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
            raise fail(key, "a finite number")
        return float(value)

    def vector(key: str, length: int) -> tuple[float, ...]:
        value = entry[key]
        if (not isinstance(value, list) or len(value) != length
                or any(isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) for v in value)):
            raise fail(key, f"a list of {length} finite numbers")
        return tuple(float(v) for v in value)

    def path(key: str) -> Path:
        value = text(key)
        relative = PurePosixPath(value)
        if relative.is_absolute() or Path(value).is_absolute():
            raise fail(key, "a path relative to the set folder")
        resolved = root.joinpath(*relative.parts).resolve()
        if not resolved.is_file():
            raise ObjectSetError(f"{where}: {label} {key} file not found: {resolved}; add the file or fix the path")
        return resolved

    name = text("name")
    mass = number("mass_kg")
    if not 0 < mass <= _MAX_MASS_KG:
        raise ObjectSetError(
            f"{where}: {label} mass_kg {mass} is outside (0, {_MAX_MASS_KG:g}] kg; give the mass in kilograms"
        )
    lateral, spinning = number("lateral_friction"), number("spinning_friction")
    if lateral <= 0:
        raise fail("lateral_friction", "a positive number")
    if spinning < 0:
        raise fail("spinning_friction", "a non-negative number")
    rgba = vector("rgba", 4)
    if any(not 0 <= c <= 1 for c in rgba):
        raise fail("rgba", "4 numbers in [0, 1]")
    dimensions = vector("dimensions_m", 3)
    if any(d <= 0 for d in dimensions):
        raise fail("dimensions_m", "3 positive extents in metres")
    width = number("graspable_width_m")
    size_class = text("size_class")
    if size_class not in SIZE_CLASSES:
        raise fail("size_class", f"one of {', '.join(SIZE_CLASSES)}")
    try:
        expected_class = size_class_for_width(width)
    except ObjectSetError as exc:
        raise ObjectSetError(f"{where}: {label}: {exc}") from None
    if size_class != expected_class:
        raise ObjectSetError(
            f"{where}: {label} size_class {size_class!r} does not match graspable_width_m {width} m, which is "
            f"{expected_class!r} (small < 0.04 m, medium < 0.07 m, large <= 0.10 m); fix one of the two"
        )
    visual = path("visual_mesh")
    urdf = path("urdf")
    _check_urdf(urdf, f"{where}: {label}")
    collision = path("collision_mesh") if "collision_mesh" in entry else visual
    parts = _parts(entry, collision, f"{where}: {label}") if "parts" in entry else ()
    return ObjectSpec(
        name=name,
        urdf=urdf,
        visual_mesh=visual,
        collision_mesh=collision,
        mass_kg=mass,
        lateral_friction=lateral,
        spinning_friction=spinning,
        rgba=rgba,  # type: ignore[arg-type]
        dimensions_m=dimensions,  # type: ignore[arg-type]
        graspable_width_m=width,
        size_class=size_class,
        description=text("description"),
        parts=parts,
    )


def _parts(entry: dict, collision: Path, label: str) -> tuple[str, ...]:
    """The ``parts`` field: one non-empty name per ``o`` group of the collision mesh, in file order."""
    value = entry["parts"]
    if not isinstance(value, list) or not value or any(not isinstance(p, str) or not p.strip() for p in value):
        raise ObjectSetError(f"{label} field 'parts' must be a non-empty list of part names, got {value!r}")
    with open(collision, encoding="utf-8") as f:
        groups = sum(1 for line in f if line.startswith("o "))
    if groups != len(value):
        raise ObjectSetError(f"{label} names {len(value)} parts but its collision mesh {collision.name} has "
                             f"{groups} convex pieces ('o' groups); give one part name per piece, in file order")
    return tuple(value)


def _check_urdf(urdf: Path, label: str) -> None:
    """What a physics backend needs of an object's URDF, checked here so a broken file is one error naming
    it (PyBullet prints dozens of lines ending "Cannot load URDF file." without the name): XML with a
    ``<robot>`` root, and every ``<mesh filename>`` it names present (relative to the URDF's folder)."""
    try:
        robot = ElementTree.parse(urdf).getroot()
    except ElementTree.ParseError as exc:
        raise ObjectSetError(f"{label} urdf {urdf} is not valid XML ({exc}); fix the file or regenerate it") from None
    if robot.tag != "robot" or robot.find("link") is None:
        raise ObjectSetError(f"{label} urdf {urdf} has no <robot> with a <link>; it is not a URDF (fix the file)")
    for mesh in robot.iter("mesh"):
        filename = mesh.get("filename", "")
        if not filename or "://" in filename:  # package:// paths are the backend's to resolve
            continue
        if not (urdf.parent / filename).is_file():
            raise ObjectSetError(f"{label} urdf {urdf} names mesh {filename!r}, not found at "
                                 f"{(urdf.parent / filename).resolve()}; add the mesh or fix the filename")


def _content_hash(manifest_bytes: bytes, root: Path, objects: list[ObjectSpec]) -> str:
    """sha256 over the manifest, then each referenced file (sorted by path) as path, size and bytes."""
    digest = hashlib.sha256()
    digest.update(manifest_bytes)
    files = {p for o in objects for p in (o.urdf, o.visual_mesh, o.collision_mesh)}
    for file in sorted(files, key=lambda p: _relative_key(p, root)):
        data = file.read_bytes()
        # The name and length frame each file, so moving bytes between files changes the hash.
        digest.update(f"\0{_relative_key(file, root)}\0{len(data)}\0".encode())
        digest.update(data)
    return digest.hexdigest()


def _relative_key(path: Path, root: Path) -> str:
    try:
        return path.relative_to(root).as_posix()
    except ValueError:  # a file referenced through "../": key by its absolute path
        return path.as_posix()
