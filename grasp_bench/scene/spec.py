"""SceneSpec: a plain, serialisable description of one clutter scene."""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass, field

from grasp_bench.errors import SceneError


@dataclass(frozen=True)
class Workspace:
    """The square on the table where objects are dropped and must come to rest (world frame, metres)."""

    center_xy: tuple[float, float] = (0.5, 0.0)
    """Workspace centre on the table (m); the FR3 base is at the world origin facing +x."""
    half_extent_m: float = 0.15
    """Half side of the 0.3 m square that counts as 'on the table' (VGN/GIGA use a 0.3 m workspace)."""
    drop_half_extent_m: float = 0.07
    """Half side of the square in which objects are released: a tight pile, as in the paper's scenes."""


@dataclass(frozen=True)
class SceneSpec:
    """Which objects (by name, from which object set) are dropped, and the seed of their drop poses.

    The same spec always produces bit-identical settled poses (fresh simulator, fixed call order).
    """

    object_set: str
    """Shipped set name (e.g. "delicate") or a folder path with a manifest.json."""
    objects: tuple[str, ...]
    """Object names, in drop order; a name may repeat."""
    seed: int
    """Seed of the drop poses (int >= 0)."""
    workspace: Workspace = field(default_factory=Workspace)
    name: str = ""
    """Human-readable label, e.g. "delicate-3"."""

    def __post_init__(self) -> None:
        if not isinstance(self.seed, int) or isinstance(self.seed, bool) or self.seed < 0:
            raise SceneError(f"SceneSpec.seed must be an int >= 0, got {self.seed!r}")
        if len(self.objects) == 0:
            raise SceneError("a SceneSpec needs at least one object")
        object.__setattr__(self, "objects", tuple(self.objects))

    def to_dict(self) -> dict:
        """A JSON-able dict (round-trips through ``from_dict``)."""
        d = asdict(self)
        d["objects"] = list(self.objects)
        d["workspace"]["center_xy"] = list(self.workspace.center_xy)
        return d

    @classmethod
    def from_dict(cls, d: dict) -> "SceneSpec":
        """Inverse of ``to_dict``; unknown keys are an error."""
        known = {"object_set", "objects", "seed", "workspace", "name"}
        unknown = set(d) - known
        if unknown:
            raise SceneError(f"unknown SceneSpec keys {sorted(unknown)}; expected {sorted(known)}")
        ws = d.get("workspace", {})
        bad_ws = set(ws) - {"center_xy", "half_extent_m", "drop_half_extent_m"}
        if bad_ws:
            raise SceneError(f"unknown workspace keys {sorted(bad_ws)}")
        workspace = Workspace(**{**ws, **({"center_xy": tuple(ws["center_xy"])} if "center_xy" in ws else {})})
        return cls(
            object_set=d["object_set"],
            objects=tuple(d["objects"]),
            seed=int(d["seed"]),
            workspace=workspace,
            name=d.get("name", ""),
        )

    def to_json(self) -> str:
        return json.dumps(self.to_dict(), indent=2, sort_keys=True)
