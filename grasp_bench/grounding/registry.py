"""Grounder plug-ins: the ``grasp_bench.grounders`` entry-point group, loaded lazily, one at a time.

A package registers a grounder in its ``pyproject.toml`` exactly as a policy::

    [project.entry-points."grasp_bench.grounders"]
    my_vlm = "my_package.grounder:MyVlmGrounder"

``MyVlmGrounder`` builds objects satisfying :class:`~grasp_bench.grounding.base.Grounder`; string
options are converted to its constructor's annotated types by the policies' converter (one rule for
every plug-in). docs/grounding.md describes a VLM grounder's contract.
"""

from __future__ import annotations

import importlib.metadata
from typing import Any

from grasp_bench.errors import ConfigError, PolicyError
from grasp_bench.grounding.base import Grounder

__all__ = ["ENTRY_POINT_GROUP", "available_grounders", "make_grounder"]

ENTRY_POINT_GROUP = "grasp_bench.grounders"

_INSTALL_HINT = ("a plug-in grounder is a package declaring an entry point in group 'grasp_bench.grounders' "
                 "(docs/grounding.md); pip install that package into this environment")


def _entry_points() -> dict[str, importlib.metadata.EntryPoint]:
    # Built from the last to the first, so that the first on sys.path wins, as with imports.
    found = {ep.name: ep for ep in reversed(list(importlib.metadata.entry_points(group=ENTRY_POINT_GROUP)))}
    return dict(sorted(found.items()))


def available_grounders() -> dict[str, str]:
    """Registered grounder names -> ``"module:attr"``, sorted by name. Imports none of them."""
    return {name: ep.value for name, ep in _entry_points().items()}


def make_grounder(name: str, options: dict[str, Any] | None = None) -> Grounder:
    """Load and build the grounder registered as ``name`` with ``options`` (strings or typed values).

    Raises PolicyError for an unknown, unimportable or malformed grounder and ConfigError for a bad option."""
    from grasp_bench.policies.registry import _typed_kwargs  # the plug-ins' shared option converter

    eps = _entry_points()
    if name not in eps:
        raise PolicyError(f"unknown grounder {name!r}; available: {', '.join(eps) or '(none)'}. To add one: "
                          f"{_INSTALL_HINT}")
    ep = eps[name]
    try:
        factory = ep.load()
    except Exception as exc:  # an import error inside a plug-in must name the plug-in
        raise PolicyError(f"grounder {name!r} ({ep.value}) could not be imported: {exc}; install the package "
                          "that provides it and its dependencies") from exc
    try:
        grounder = factory(**_typed_kwargs(f"grounder {name}", factory, dict(options or {})))
    except (ConfigError, PolicyError):
        raise
    except TypeError as exc:
        raise PolicyError(f"grounder {name!r} ({ep.value}) could not be constructed: {exc}") from exc
    if not isinstance(grounder, Grounder):
        raise PolicyError(f"grounder {name!r} ({ep.value}) built a {type(grounder).__name__}, which lacks the "
                          "Grounder protocol's name, requires_privileged, reset(seed) and ground(prompt, observation)")
    return grounder
