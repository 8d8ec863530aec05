"""Where the shipped data folders live, in a checkout and in an installed wheel alike."""

from __future__ import annotations

import importlib.resources
from pathlib import Path


def robots_dir() -> Path:
    """The installed copy of the repository's ``robots/`` folder."""
    return Path(str(importlib.resources.files("grasp_bench.data.robots")))


def object_sets_dir() -> Path:
    """The installed copy of the repository's ``object_sets/`` folder (one sub-folder per set)."""
    return Path(str(importlib.resources.files("grasp_bench.data.object_sets")))
