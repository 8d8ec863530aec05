"""Policy plug-ins: the ``grasp_bench.policies`` entry-point group, loaded lazily, one at a time.

A package registers a policy in its ``pyproject.toml``::

    [project.entry-points."grasp_bench.policies"]
    my_policy = "my_package.my_module:MyPolicy"

``MyPolicy`` is a class (or factory) whose instances satisfy :class:`~grasp_bench.policies.base.Policy`.
Options reach it as typed keyword arguments: if it has a ``config_class`` attribute (a dataclass) the
string options fill that dataclass's fields and the result is passed as ``config=``; otherwise they fill
the annotated keyword parameters of its constructor. A constructor that takes a ``checkpoint`` parameter
receives the checkpoint path.
"""

from __future__ import annotations

import dataclasses
import importlib.metadata
import inspect
import math
import types
import typing
from pathlib import Path
from typing import Any

from grasp_bench.errors import ConfigError, PolicyError
from grasp_bench.policies.base import Policy

__all__ = ["ENTRY_POINT_GROUP", "available_policies", "make_policy"]

ENTRY_POINT_GROUP = "grasp_bench.policies"

_INSTALL_HINT = (
    "a plug-in policy is a package declaring an entry point in group 'grasp_bench.policies' "
    "(pyproject.toml: [project.entry-points.\"grasp_bench.policies\"] my_policy = \"my_pkg.module:MyPolicy\"); "
    "pip install that package into this environment"
)
_TRUE = {"1", "true", "yes", "on"}
_FALSE = {"0", "false", "no", "off"}


def _entry_points() -> dict[str, importlib.metadata.EntryPoint]:
    found: dict[str, importlib.metadata.EntryPoint] = {}
    for ep in importlib.metadata.entry_points(group=ENTRY_POINT_GROUP):
        found.setdefault(ep.name, ep)  # the first on sys.path wins, as with imports
    return dict(sorted(found.items()))


def available_policies() -> dict[str, str]:
    """Registered policy names -> ``"module:attr"``, sorted by name. Imports none of them."""
    return {name: ep.value for name, ep in _entry_points().items()}


def make_policy(name: str, options: dict[str, Any] | None = None, checkpoint: Path | str | None = None) -> Policy:
    """Load and build the policy registered as ``name``.

    ``options`` are ``--policy-arg key=value`` pairs (values as strings, or already typed); each is
    converted to the type its config field or constructor parameter declares. Raises PolicyError for an
    unknown or broken policy and ConfigError for a bad option or an unwanted checkpoint.
    """
    eps = _entry_points()
    if name not in eps:
        names = ", ".join(eps) or "(none)"
        raise PolicyError(f"unknown policy {name!r}; available: {names}. To add one: {_INSTALL_HINT}")
    ep = eps[name]
    try:
        factory = ep.load()
    except Exception as exc:  # an import error inside a plug-in must name the plug-in
        raise PolicyError(
            f"policy {name!r} ({ep.value}) could not be imported: {exc}; install the package that provides "
            "it and its dependencies"
        ) from exc
    kwargs = _typed_kwargs(name, factory, dict(options or {}))
    if checkpoint is not None:
        if "checkpoint" not in _parameters(factory):
            raise ConfigError(
                f"policy {name!r} takes no checkpoint (its constructor has no 'checkpoint' parameter); "
                "drop the checkpoint argument or choose a learned policy"
            )
        kwargs["checkpoint"] = Path(checkpoint)
    try:
        policy = factory(**kwargs)
    except (ConfigError, PolicyError):
        raise
    except TypeError as exc:
        raise PolicyError(f"policy {name!r} ({ep.value}) could not be constructed: {exc}") from exc
    if not isinstance(policy, Policy):
        raise PolicyError(
            f"policy {name!r} ({ep.value}) built a {type(policy).__name__}, which lacks the Policy protocol's "
            "name, requires_privileged, reset(seed) and plan(observation)"
        )
    return policy


# -- option conversion ----------------------------------------------------------------------------
def _parameters(factory) -> dict[str, inspect.Parameter]:
    target = factory.__init__ if inspect.isclass(factory) else factory
    try:
        params = inspect.signature(target).parameters
    except (TypeError, ValueError):
        return {}
    return {
        k: p
        for k, p in params.items()
        if k != "self" and p.kind not in (inspect.Parameter.VAR_POSITIONAL, inspect.Parameter.VAR_KEYWORD)
    }


def _hints(obj) -> dict[str, Any]:
    try:
        return typing.get_type_hints(obj)
    except Exception:  # unresolvable annotations: fall back to the raw ones
        return dict(getattr(obj, "__annotations__", {}))


def _typed_kwargs(name: str, factory, options: dict[str, Any]) -> dict[str, Any]:
    options = {str(k).replace("-", "_"): v for k, v in options.items()}
    config_class = getattr(factory, "config_class", None)
    if config_class is not None and dataclasses.is_dataclass(config_class):
        hints = _hints(config_class)
        fields = {f.name: hints.get(f.name, str) for f in dataclasses.fields(config_class) if f.init}
        values = _convert_all(name, fields, options)
        try:
            return {"config": config_class(**values)}
        except ConfigError:
            raise
        except (TypeError, ValueError) as exc:
            raise ConfigError(f"policy {name!r}: invalid options {options}: {exc}") from exc
    params = _parameters(factory)
    target = factory.__init__ if inspect.isclass(factory) else factory
    hints = _hints(target)
    fields = {
        k: hints.get(k, type(p.default) if p.default not in (inspect.Parameter.empty, None) else str)
        for k, p in params.items()
        if k != "checkpoint"
    }
    return _convert_all(name, fields, options)


def _convert_all(name: str, fields: dict[str, Any], options: dict[str, Any]) -> dict[str, Any]:
    out = {}
    for key, raw in options.items():
        if key not in fields:
            valid = ", ".join(sorted(fields)) or "(none)"
            raise ConfigError(f"policy {name!r} has no option {key!r}; valid options: {valid}")
        tp = fields[key]
        try:
            out[key] = _convert(raw, tp)
        except (TypeError, ValueError):
            raise ConfigError(
                f"policy {name!r}: option {key}={raw!r} must be {_type_name(tp)}"
            ) from None
    return out


def _type_name(tp) -> str:
    origin = typing.get_origin(tp)
    if origin in (typing.Union, types.UnionType):
        return " or ".join(_type_name(a) for a in typing.get_args(tp))
    if tp is type(None):
        return "None"
    if tp is bool:
        return "a bool (true/false)"
    if origin is tuple:
        return "a comma-separated tuple of " + ", ".join(_type_name(a) for a in typing.get_args(tp) if a is not Ellipsis)
    if origin is typing.Literal:
        return "one of " + ", ".join(repr(a) for a in typing.get_args(tp))
    label = getattr(tp, "__name__", str(tp))
    return f"{'an' if label[:1] in 'aeiou' else 'a'} {label}"


def _convert(raw: Any, tp):
    origin = typing.get_origin(tp)
    if origin in (typing.Union, types.UnionType):
        args = typing.get_args(tp)
        if type(None) in args and (raw is None or (isinstance(raw, str) and raw.strip().lower() in ("none", "null"))):
            return None
        for arg in args:
            if arg is type(None):
                continue
            try:
                return _convert(raw, arg)
            except (TypeError, ValueError):
                continue
        raise ValueError(raw)
    if origin is typing.Literal:
        for arg in typing.get_args(tp):
            if raw == arg or (isinstance(raw, str) and raw == str(arg)):
                return arg
        raise ValueError(raw)
    if origin is tuple:
        args = typing.get_args(tp)
        items = [s.strip() for s in raw.split(",")] if isinstance(raw, str) else list(raw)
        if len(args) == 2 and args[1] is Ellipsis:
            return tuple(_convert(item, args[0]) for item in items)
        if len(items) != len(args):
            raise ValueError(raw)
        return tuple(_convert(item, a) for item, a in zip(items, args))
    if not isinstance(raw, str):
        if tp is float and isinstance(raw, (int, float)) and not isinstance(raw, bool) and math.isfinite(raw):
            return float(raw)
        if isinstance(tp, type) and isinstance(raw, tp) and not (tp is int and isinstance(raw, bool)):
            return raw
        raise TypeError(raw)
    text = raw.strip()
    if tp is bool:
        if text.lower() in _TRUE:
            return True
        if text.lower() in _FALSE:
            return False
        raise ValueError(raw)
    if tp is int:
        return int(text)
    if tp is float:
        value = float(text)
        if not math.isfinite(value):  # nan and inf are no setting (issue 13: refused everywhere)
            raise ValueError(raw)
        return value
    if tp is str or tp is Any:
        return raw
    if tp is Path:
        return Path(text)
    raise TypeError(f"no conversion from a string to {tp!r}")
