"""SceneSpec: a plain, serialisable description of one clutter scene."""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass, field

from grasp_bench.errors import ConfigError, SceneError
from grasp_bench.workspace import Workspace

__all__ = ["SceneSpec", "Workspace"]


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
    """Where the objects are dropped and must come to rest (``grasp_bench.workspace``)."""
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
        d["workspace"] = self.workspace.to_dict()
        return d

    @classmethod
    def from_dict(cls, d: dict) -> "SceneSpec":
        """Inverse of ``to_dict``; unknown keys are an error."""
        known = {"object_set", "objects", "seed", "workspace", "name"}
        unknown = set(d) - known
        if unknown:
            raise SceneError(f"unknown SceneSpec keys {sorted(unknown)}; expected {sorted(known)}")
        try:
            workspace = Workspace.from_dict(d.get("workspace", {}))
        except ConfigError as exc:
            raise SceneError(str(exc)) from None
        return cls(
            object_set=d["object_set"],
            objects=tuple(d["objects"]),
            seed=int(d["seed"]),
            workspace=workspace,
            name=d.get("name", ""),
        )

    def to_json(self) -> str:
        return json.dumps(self.to_dict(), indent=2, sort_keys=True)
