"""The workspace: the square of table where a scene's objects lie, and the box above it policies crop.

Plain data (numpy only), so a scene, the camera mount, the env and a policy on a real robot's frames all
read the same definition. World frame, z up, table top at z = 0, metres; the FR3 base is at the origin
facing +x. The env carries its scene's workspace in every observation (``Observation.workspace``).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, fields

import numpy as np

from grasp_bench.errors import ConfigError

__all__ = ["Workspace"]


@dataclass(frozen=True)
class Workspace:
    """The benchmark's 0.3 x 0.3 m table square centred at (0.5, 0) and the 15 cm above it where its
    objects lie (VGN/GIGA use a 0.3 m workspace); objects are released over a tighter central square."""

    center_xy: tuple[float, float] = (0.5, 0.0)
    """Centre of the square on the table, world metres."""
    half_extent_m: float = 0.15
    """Half the side of the square that counts as 'on the table', metres."""
    drop_half_extent_m: float = 0.07
    """Half side of the central square in which objects are released, metres: a tight pile, as in the
    paper's scenes."""
    z_min_m: float = 0.002
    """Lowest height above the table that counts as an object, metres (just above the table top, so a
    crop cuts the table away)."""
    z_max_m: float = 0.15
    """Highest height above the table that counts as an object, metres."""

    def __post_init__(self) -> None:
        object.__setattr__(self, "center_xy", tuple(float(c) for c in self.center_xy))
        if len(self.center_xy) != 2:
            raise ConfigError(f"Workspace.center_xy is (x, y) in metres, got {self.center_xy!r}")
        if not (self.half_extent_m > 0 and self.drop_half_extent_m >= 0 and self.z_max_m > self.z_min_m):
            raise ConfigError(
                f"Workspace needs half_extent_m > 0, drop_half_extent_m >= 0 and z_max_m > z_min_m, got {self}"
            )

    @property
    def center(self) -> tuple[float, float, float]:
        """The workspace centre on the table top (z = 0), world metres: where the tripod camera looks."""
        return (self.center_xy[0], self.center_xy[1], 0.0)

    def contains(self, points_world: np.ndarray) -> np.ndarray:
        """Boolean mask over the leading dimensions of (..., 3) world points; NaN points are outside."""
        p = np.asarray(points_world)
        cx, cy = self.center_xy
        h = self.half_extent_m
        with np.errstate(invalid="ignore"):
            return (
                (np.abs(p[..., 0] - cx) <= h)
                & (np.abs(p[..., 1] - cy) <= h)
                & (p[..., 2] > self.z_min_m)
                & (p[..., 2] < self.z_max_m)
            )

    # -- serialisation ---------------------------------------------------------------------------
    def to_dict(self) -> dict:
        """A JSON-able dict (round-trips through ``from_dict``). The crop heights are written only where
        they differ from the defaults: rows written before they joined this type stay byte-identical."""
        d = asdict(self)
        d["center_xy"] = list(self.center_xy)
        for name in ("z_min_m", "z_max_m"):
            if d[name] == _DEFAULTS[name]:
                del d[name]
        return d

    @classmethod
    def from_dict(cls, d: dict) -> Workspace:
        """Inverse of ``to_dict`` (missing keys take their defaults); unknown keys are an error."""
        unknown = set(d) - set(_DEFAULTS)
        if unknown:
            raise ConfigError(f"unknown workspace keys {sorted(unknown)}; expected some of {sorted(_DEFAULTS)}")
        return cls(**d)

    def as_array(self) -> np.ndarray:
        """The fields as one float64 vector ``[cx, cy, half_extent_m, drop_half_extent_m, z_min_m, z_max_m]``
        (the env's Gym observation entry ``"workspace"``); float64, so it round-trips exactly."""
        return np.array([*self.center_xy, self.half_extent_m, self.drop_half_extent_m, self.z_min_m, self.z_max_m])

    @classmethod
    def from_array(cls, values) -> Workspace:
        """Inverse of ``as_array``."""
        v = [float(x) for x in np.asarray(values, dtype=np.float64).reshape(-1)]
        if len(v) != ARRAY_SIZE:
            raise ConfigError(f"a workspace vector has {ARRAY_SIZE} numbers (see Workspace.as_array), got {len(v)}")
        return cls(center_xy=(v[0], v[1]), half_extent_m=v[2], drop_half_extent_m=v[3], z_min_m=v[4], z_max_m=v[5])


_DEFAULTS = {f.name: f.default for f in fields(Workspace)}
ARRAY_SIZE = 6
"""Length of ``Workspace.as_array()``."""
