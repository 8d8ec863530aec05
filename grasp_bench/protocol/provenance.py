"""What a result file records about how it was made: versions, hashes, the commit."""

from __future__ import annotations

import hashlib
import importlib.metadata
import subprocess
from pathlib import Path


def package_version(dist: str) -> str | None:
    try:
        return importlib.metadata.version(dist)
    except importlib.metadata.PackageNotFoundError:
        return None


def git_commit() -> str | None:
    """The commit of the grasp_bench checkout in use, or None for an installed wheel."""
    root = Path(__file__).resolve().parents[2]
    if not (root / ".git").exists():
        return None
    try:
        out = subprocess.run(["git", "-C", str(root), "rev-parse", "HEAD"], capture_output=True, text=True, timeout=5)
    except (OSError, subprocess.SubprocessError):
        return None
    return out.stdout.strip() or None


def file_sha256(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def versions() -> dict:
    return {
        "grasp_bench": package_version("grasp-bench"),
        "pybullet": package_version("pybullet"),
        "numpy": package_version("numpy"),
        "torch": package_version("torch"),
        "open3d": package_version("open3d"),
        "git_commit": git_commit(),
    }
