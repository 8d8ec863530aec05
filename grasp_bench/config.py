"""The benchmark's settings as one frozen tree: scene, sensor, executor, physics, protocol.

Every default is written once, on its field. The env takes a ``BenchConfig``, ``summary.json`` records
all of it (``to_dict``), and overrides reach any field by its dotted path
(``executor.lift_height_m=0.15``), checked and typed: an unknown key or a value of the wrong type
raises :class:`~grasp_bench.errors.ConfigError` naming the known keys.
"""

from __future__ import annotations

import dataclasses
import difflib
import json
import math
import types
import typing
from collections.abc import Mapping
from dataclasses import dataclass, field

from grasp_bench.errors import ConfigError
from grasp_bench.robot.config import ExecutorConfig
from grasp_bench.sensors.intrinsics import sensor_model_preset
from grasp_bench.sensors.mount import TripodMount
from grasp_bench.sensors.noise import D435NoiseParams, check_sensor_tier, check_tier_backend
from grasp_bench.sim.config import PhysicsConfig

__all__ = ["SHORTHANDS", "BenchConfig", "ProtocolConfig", "SceneConfig", "SensorConfig", "flatten",
           "recorded_settings", "resolve", "with_overrides"]


@dataclass(frozen=True)
class SceneConfig:
    """Which tables are laid out."""

    suite: str = "delicate"
    """A fixed suite ("delicate": 5 scenes of 6 objects) or "pile" (random piles)."""
    object_set: str = "delicate"
    """Object set name or folder of random piles (a fixed suite uses its own set)."""
    pile_size: int = 6
    """Objects per random pile."""

    def __post_init__(self) -> None:
        from grasp_bench.scene.suites import get_suite

        if self.suite != "pile":
            get_suite(self.suite)  # raises SceneError naming the known suites
        if isinstance(self.pile_size, bool) or self.pile_size < 1:
            raise ConfigError(f"scene.pile_size must be a positive int, got {self.pile_size!r}")


@dataclass(frozen=True)
class SensorConfig:
    """The D435 model: image preset, noise tier and its parameters, and where the tripod stands."""

    noise: str = "fast"
    """Sensor noise tier (``noise.SENSOR_TIERS``: "ideal", "fast", ..., "stereo"; "sapien_stereo" needs
    physics.backend=sapien and a GPU)."""
    camera: str = "d435_848x480"
    """Intrinsics preset ("d435_848x480", "graspnet_1280x720")."""
    noise_params: D435NoiseParams = field(default_factory=D435NoiseParams)
    """Parameters of the noise tiers (stereo pixels, metres)."""
    mount: TripodMount = field(default_factory=TripodMount)
    """Camera position and look-at target, world metres."""

    def __post_init__(self) -> None:
        check_sensor_tier(self.noise)
        sensor_model_preset(self.camera)  # raises ConfigError naming the presets


@dataclass(frozen=True)
class ProtocolConfig:
    """The clear-the-table episode's limits (the stop rules themselves live in ``envs/episode.py``)."""

    max_attempts: int | None = None
    """Attempt cap per episode; None: two per object plus two."""
    plan_timeout_s: float = 60.0
    """Seconds one policy call (build, reset or plan) may take before it is stopped and the attempt
    recorded as ``policy_timeout``; generous, since a neural policy's first call on CPU takes seconds."""

    def __post_init__(self) -> None:
        if self.max_attempts is not None and (isinstance(self.max_attempts, bool) or self.max_attempts < 1):
            raise ConfigError(f"protocol.max_attempts must be a positive int or None, got {self.max_attempts!r}")
        if isinstance(self.plan_timeout_s, bool) or not (math.isfinite(self.plan_timeout_s) and self.plan_timeout_s > 0):
            raise ConfigError(f"protocol.plan_timeout_s must be a positive, finite number of seconds, "
                              f"got {self.plan_timeout_s!r}")


@dataclass(frozen=True)
class BenchConfig:
    """Everything that decides what an episode is, apart from the policy and the seeds."""

    scene: SceneConfig = field(default_factory=SceneConfig)
    sensor: SensorConfig = field(default_factory=SensorConfig)
    executor: ExecutorConfig = field(default_factory=ExecutorConfig)
    physics: PhysicsConfig = field(default_factory=PhysicsConfig)
    protocol: ProtocolConfig = field(default_factory=ProtocolConfig)

    def __post_init__(self) -> None:
        check_tier_backend(self.sensor.noise, self.physics.backend)

    def to_dict(self) -> dict:
        """The whole tree as nested JSON-able dicts (tuples as lists)."""
        return json.loads(json.dumps(dataclasses.asdict(self)))

    @classmethod
    def from_dict(cls, tree: Mapping) -> "BenchConfig":
        """The inverse of ``to_dict``; missing fields keep their defaults, unknown keys are an error."""
        return with_overrides(cls(), _dotted(tree))


SHORTHANDS: Mapping[str, str] = types.MappingProxyType({
    "suite": "scene.suite",
    "object_set": "scene.object_set",
    "pile_size": "scene.pile_size",
    "noise": "sensor.noise",
    "camera": "sensor.camera",
    "backend": "physics.backend",
    "executor_mode": "executor.mode",
    "grip_force_n": "executor.grip_force_n",
    "max_attempts": "protocol.max_attempts",
})
"""Flat names of the most used fields: the env's keyword arguments and the keys of summaries written
before the tree existed."""


def _dotted(tree: Mapping, prefix: str = "") -> dict[str, object]:
    out: dict[str, object] = {}
    for key, value in tree.items():
        if isinstance(value, Mapping):
            out.update(_dotted(value, f"{prefix}{key}."))
        else:
            out[f"{prefix}{key}"] = value
    return out


def flatten(config: BenchConfig) -> dict[str, object]:
    """Every leaf field by its dotted path (``"executor.grip_force_n": 20.0``), JSON-able values."""
    return _dotted(config.to_dict())


def _parse(path: str, hint, value):
    """``value`` (a string from a command line, or a Python/JSON value) as a field of type ``hint``."""
    options = typing.get_args(hint) if isinstance(hint, types.UnionType) or typing.get_origin(hint) is typing.Union else ()
    if options:
        if value is None or (isinstance(value, str) and value.strip().lower() in ("none", "null")):
            if type(None) in options:
                return None
        inner = [t for t in options if t is not type(None)]
        return _parse(path, inner[0], value)
    if typing.get_origin(hint) is tuple:
        items = value
        if isinstance(value, str):
            text = value.strip()
            items = json.loads(text) if text.startswith("[") else [p for p in text.split(",") if p.strip()]
        args = typing.get_args(hint)
        if not isinstance(items, (list, tuple)) or (Ellipsis not in args and len(items) != len(args)):
            raise ConfigError(f"{path} takes {len(args)} comma-separated numbers, got {value!r}")
        return tuple(_parse(path, args[0], v) for v in items)
    try:
        if hint is bool:
            if isinstance(value, bool):
                return value
            if isinstance(value, str) and value.strip().lower() in ("true", "false", "1", "0", "yes", "no"):
                return value.strip().lower() in ("true", "1", "yes")
            raise ValueError
        if hint is int:
            if isinstance(value, bool) or (isinstance(value, float) and not value.is_integer()):
                raise ValueError
            return int(value)
        if hint is float:
            if isinstance(value, bool):
                raise ValueError
            number = float(value)
            if not math.isfinite(number):
                raise ValueError
            return number
        if hint is str:
            if not isinstance(value, str):
                raise ValueError
            return value
    except (TypeError, ValueError):
        raise ConfigError(f"{path} takes a finite {hint.__name__}, got {value!r}") from None
    raise ConfigError(f"{path} has a type ({hint}) that overrides cannot set")


def _replace(node, parts: list[str], value, path: str):
    section = path[: len(path) - len(".".join(parts))].rstrip(".")
    if not dataclasses.is_dataclass(node):
        raise ConfigError(f"unknown config key {path!r}: {section} is a value, not a section")
    names = [f.name for f in dataclasses.fields(node)]
    head = parts[0]
    if head not in names:
        close = difflib.get_close_matches(head, names, n=1)
        hint = f" (did you mean {close[0]!r}?)" if close else ""
        raise ConfigError(f"unknown config key {path!r}{hint}; {section or 'the config'} has: {', '.join(names)}")
    hint = typing.get_type_hints(type(node))[head]
    if len(parts) > 1:
        return dataclasses.replace(node, **{head: _replace(getattr(node, head), parts[1:], value, path)})
    if dataclasses.is_dataclass(hint):
        fields = ", ".join(f"{path}.{f.name}" for f in dataclasses.fields(hint))
        raise ConfigError(f"{path} is a section; set one of its fields: {fields}")
    return dataclasses.replace(node, **{head: _parse(path, hint, value)})


def with_overrides(config: BenchConfig, assignments: Mapping[str, object]) -> BenchConfig:
    """``config`` with fields replaced by dotted path (``{"executor.lift_height_m": "0.15"}``).

    Values may be strings (parsed by the field's type: numbers, true/false, none, comma lists) or
    values of the field's type. Each section re-checks itself, so an out-of-range value raises
    ConfigError too; checks across sections (a tier's backend) run once, on the finished tree, so the
    order of the assignments does not matter."""
    sections = {f.name: getattr(config, f.name) for f in dataclasses.fields(config)}
    for path, value in assignments.items():
        parts = path.split(".")
        if len(parts) > 1 and parts[0] in sections:
            sections[parts[0]] = _replace(sections[parts[0]], parts[1:], value, path)
        else:
            _replace(config, parts, value, path)  # not a section's field: raises naming the known keys
    return dataclasses.replace(config, **sections)


def resolve(tree: BenchConfig | Mapping | None = None, **shorthands) -> BenchConfig:
    """A BenchConfig from a tree (a BenchConfig or its ``to_dict``) and flat ``SHORTHANDS`` keywords
    (None: not given). A keyword and the tree may both set a field only if they agree."""
    unknown = sorted(set(shorthands) - set(SHORTHANDS))
    if unknown:
        raise ConfigError(f"unknown settings {unknown}; known: {', '.join(SHORTHANDS)} (or pass config=...)")
    base = tree if isinstance(tree, BenchConfig) else BenchConfig.from_dict(tree or {})
    given = _dotted(tree) if isinstance(tree, Mapping) else {}
    assignments = {}
    for name, value in shorthands.items():
        path = SHORTHANDS[name]
        if value is None:
            continue
        if path in given and given[path] != value:
            raise ConfigError(f"{name}={value!r} disagrees with the config's {path}={given[path]!r}")
        assignments[path] = value
    return with_overrides(base, assignments)


def recorded_settings(run_config: Mapping, fill_defaults: bool = True) -> dict[str, object]:
    """The dotted settings a summary's ``config`` records. Summaries written before the tree keep flat
    keys (read through ``SHORTHANDS``); ``fill_defaults`` reads a field a summary predates as its
    default. Values are not checked: a summary from another version still reads."""
    if isinstance(run_config.get("bench"), Mapping):
        recorded = _dotted(run_config["bench"])
    else:
        recorded = {SHORTHANDS[k]: v for k, v in run_config.items() if k in SHORTHANDS}
    return {**flatten(BenchConfig()), **recorded} if fill_defaults else recorded
