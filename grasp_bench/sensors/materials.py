"""IR material classes: how a surface looks to the D435's 850 nm emitter and imagers.

A class is what the sensor tiers need to know about a surface: its diffuse IR reflectance (the stereo
tier's image brightness), a specular share (the stereo tier's highlight), and, for the analytic tiers that
never render an IR image, the extra dropout and disparity noise that stand in for both.

Visible colour is a poor guide to 850 nm reflectance (many dyes are transparent in the near IR; carbon
black absorbs), so an object's class is data: the shipped sets name one per object in ``ir_materials.json``
beside their manifest (see :func:`load_ir_materials`). An instance without one falls back to
:func:`material_from_rgb` (near-black -> ``dark``, anything else -> ``matte``).

Why a separate file and not a manifest field: the object set's ``content_hash`` covers the manifest's bytes
and every committed result records it, so a manifest edit would make every committed run incomparable
with new ones (``grasp-bench compare`` and ``--resume`` refuse) although nothing the physics sees changed.
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from types import MappingProxyType

import numpy as np

from grasp_bench.errors import ConfigError

__all__ = [
    "IR_MATERIALS",
    "IR_MATERIAL_NAMES",
    "IR_MATERIALS_FILE",
    "IRMaterial",
    "instance_materials",
    "ir_material_of",
    "load_ir_materials",
    "material_from_rgb",
    "material_index_map",
    "material_table",
]

IR_MATERIALS_FILE = "ir_materials.json"


@dataclass(frozen=True)
class IRMaterial:
    """One IR material class."""

    name: str
    """Class name, as written in ``ir_materials.json``."""
    reflectance: float
    """Diffuse (Lambertian) IR reflectance at 850 nm, 0-1: scales the dot pattern and ambient light."""
    specular: float
    """Share of the returned light in a mirror-like lobe, 0-1: where the lobe points at an imager the IR
    image saturates and carries no pattern (stereo tier)."""
    subsurface: float
    """Share of the light scattered under the surface before it leaves (stereo tier): it spreads each dot
    into a uniform glow, so the pattern loses that share of its contrast."""
    dropout_prob: float
    """Analytic tiers: probability that a pixel of this material returns nothing, in patches (the stereo
    tier gets its holes from matching instead)."""
    extra_noise_px: float
    """Analytic tiers: extra disparity noise std, px, added in quadrature to the unit's subpixel noise."""

    def __post_init__(self) -> None:
        for name in ("reflectance", "specular", "subsurface", "dropout_prob"):
            value = getattr(self, name)
            if not (math.isfinite(value) and 0.0 <= value <= 1.0):
                raise ConfigError(f"IRMaterial.{name} must lie in [0, 1], got {value!r}")
        if not (math.isfinite(self.extra_noise_px) and self.extra_noise_px >= 0):
            raise ConfigError(f"IRMaterial.extra_noise_px must be >= 0, got {self.extra_noise_px!r}")


# Reflectances follow research/depth_sim.md §6 (diffuse plastic 0.6-0.9, black rubber 0.05-0.15, "metal
# 0.2 plus a specular saturation lobe or random dropout"). The analytic tiers' dropout and extra noise are
# set by hand to the holes of §5 (0.2% of matte pixels away from edges on the real AnyGrasp frames) and
# to issue 17's report that dark, shiny and IR-absorbing surfaces lose "a few percent" and more; they are
# not measurements.
_MATERIALS = (
    IRMaterial("matte", reflectance=0.75, specular=0.0, subsurface=0.0, dropout_prob=0.002, extra_noise_px=0.0),
    IRMaterial("dark", reflectance=0.05, specular=0.0, subsurface=0.0, dropout_prob=0.25, extra_noise_px=0.06),
    IRMaterial("shiny_metal", reflectance=0.2, specular=0.6, subsurface=0.0, dropout_prob=0.15,
               extra_noise_px=0.08),
    # Translucent plastics (a BIC Cristal barrel, a toothbrush handle) scatter the dots under the surface.
    IRMaterial("translucent", reflectance=0.3, specular=0.1, subsurface=0.7, dropout_prob=0.08,
               extra_noise_px=0.15),
)

IR_MATERIALS: Mapping[str, IRMaterial] = MappingProxyType({m.name: m for m in _MATERIALS})
"""The classes by name; index order (for per-pixel maps) is :data:`IR_MATERIAL_NAMES`."""
IR_MATERIAL_NAMES: tuple[str, ...] = tuple(IR_MATERIALS)


def check_material(name: str) -> IRMaterial:
    """The class called ``name``; ConfigError naming the classes otherwise."""
    try:
        return IR_MATERIALS[name]
    except (KeyError, TypeError):
        raise ConfigError(
            f"unknown IR material {name!r}; choose one of: {', '.join(IR_MATERIAL_NAMES)}"
        ) from None


def material_table(attr: str) -> np.ndarray:
    """float32 array of one :class:`IRMaterial` field, indexed like :data:`IR_MATERIAL_NAMES` (so that
    ``material_table("reflectance")[index_map]`` is a per-pixel image)."""
    return np.array([getattr(IR_MATERIALS[n], attr) for n in IR_MATERIAL_NAMES], dtype=np.float32)


def material_from_rgb(rgb: Sequence[float]) -> str:
    """Fallback class from a 0-255 base colour: near-black (every channel < 15% of full scale) is
    ``dark`` (carbon-black plastics absorb in the near IR), anything else ``matte``."""
    return "dark" if max(float(c) for c in rgb) < 0.15 * 255 else "matte"


def material_index_map(
    segmentation: np.ndarray, materials_by_segment: Mapping[int, str], background: str = "matte"
) -> np.ndarray:
    """H x W uint8 index into :data:`IR_MATERIAL_NAMES` for a segmentation image (-1 = nothing hit:
    gets ``background``, which no tier reads, since such pixels have no depth)."""
    background_index = IR_MATERIAL_NAMES.index(check_material(background).name)
    if not materials_by_segment:
        return np.full(segmentation.shape, background_index, np.uint8)
    ids = np.array(sorted(materials_by_segment), dtype=np.int64)
    if ids[0] < 0:
        raise ConfigError(f"segment ids must be >= 0 (-1 marks the background), got {int(ids[0])}")
    # A table indexed by segment id + 1 (slot 0 is the background's -1, the last slot every id above the
    # largest listed): one gather instead of a search per pixel.
    lut = np.full(int(ids[-1]) + 3, background_index, np.uint8)
    lut[ids + 1] = [IR_MATERIAL_NAMES.index(check_material(materials_by_segment[int(i)]).name) for i in ids]
    index = np.clip(segmentation, -1, ids[-1] + 1)
    index += 1
    return lut[index]


def instance_materials(instances, segmentation: np.ndarray) -> np.ndarray:
    """The per-pixel material index map of a frame rendered from ``instances`` (``MeshInstance`` values):
    each instance's ``ir_material``, or :func:`material_from_rgb` of its colour."""
    by_segment = {int(i.segment_id): (i.ir_material or material_from_rgb(i.rgb)) for i in instances}
    return material_index_map(segmentation, by_segment)


def _read_materials_file(path: Path) -> dict:
    """The ``materials`` table of one ``ir_materials.json``, its format and class names checked."""
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except json.JSONDecodeError as exc:
        raise ConfigError(f"{path} is not valid JSON ({exc}); fix its syntax") from exc
    if (not isinstance(data, dict) or data.get("version") != 1 or not isinstance(data.get("materials"), dict)
            or set(data) - {"version", "materials", "comment"}):
        raise ConfigError(f"{path} must be {{\"version\": 1, \"materials\": {{object name: class}}}} "
                          "(plus an optional \"comment\")")
    for name, cls in data["materials"].items():
        try:
            check_material(cls)
        except ConfigError as exc:
            raise ConfigError(f"{path}: {name}: {exc}") from None
    return data["materials"]


def ir_material_of(spec) -> str:
    """The IR class of one ``ObjectSpec`` (what a physics backend hands the camera): the entry for
    ``spec.name`` in the ``ir_materials.json`` of its set, the nearest folder above ``spec.urdf`` that holds
    the set's ``manifest.json``; :func:`material_from_rgb` of its colour where there is none.

    Reads the file on every call: a backend keeps the answer per object it loads."""
    from grasp_bench.scene.object_set import MANIFEST_NAME  # lazy: scene/ is above sensors/

    for folder in Path(spec.urdf).resolve().parents:
        if (folder / MANIFEST_NAME).is_file():
            path = folder / IR_MATERIALS_FILE
            if path.is_file():
                listed = _read_materials_file(path).get(spec.name)
                if listed:
                    return listed
            break
    return material_from_rgb([255 * c for c in spec.rgba[:3]])


def load_ir_materials(object_set) -> dict[str, str]:
    """Object name -> IR material class for a loaded ``ObjectSet``, from its ``ir_materials.json``
    (``{"version": 1, "materials": {"name": "class", ...}}``); objects it does not list, and every object
    of a set without the file, get :func:`material_from_rgb` of their colour."""
    path = Path(object_set.root) / IR_MATERIALS_FILE
    listed: dict = {}
    if path.is_file():
        listed = _read_materials_file(path)
        unknown = sorted(set(listed) - set(object_set.names()))
        if unknown:
            raise ConfigError(f"{path} names object(s) not in set {object_set.name!r}: {', '.join(unknown)}")
    out = {}
    for spec in object_set.objects:
        out[spec.name] = listed.get(spec.name) or material_from_rgb([255 * c for c in spec.rgba[:3]])
    return out
