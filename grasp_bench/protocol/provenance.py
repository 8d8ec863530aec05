"""What a result file records about how it was made: versions, hashes, the commit."""

from __future__ import annotations

import functools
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


@functools.lru_cache(maxsize=1)
def source_hash() -> str:
    """sha256 (12 hex digits) of grasp_bench's Python sources and its policies', keyed by their path in the
    package: the same code hashes the same in a checkout (policies/ at the top) and in an installed wheel
    (policies/ mapped into grasp_bench/), so a result made without ``.git`` still names its build."""
    import grasp_bench
    import grasp_bench.policies

    roots = {"": Path(grasp_bench.__file__).parent, "policies/": Path(grasp_bench.policies.__file__).parent}
    files: dict[str, Path] = {}
    for prefix, root in roots.items():
        for path in root.rglob("*.py"):
            rel = path.relative_to(root).as_posix()
            if prefix == "" and rel.startswith("policies/"):
                continue  # a wheel's copy of policies/, read under its own prefix
            if "__pycache__" not in rel:
                files[prefix + rel] = path
    h = hashlib.sha256()
    for name in sorted(files):
        h.update(name.encode() + b"\0" + files[name].read_bytes() + b"\0")
    return h.hexdigest()[:12]


def build_id() -> str:
    """The package version and the sources' hash, e.g. ``0.1.0+src.3f2a9c1b0d4e``."""
    return f"{package_version('grasp-bench')}+src.{source_hash()}"


def file_sha256(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


@functools.lru_cache(maxsize=1)
def cpu_kernels() -> dict:
    """The SIMD kernel sets this machine's numerical libraries dispatch to, e.g. ``{"torch": "AVX2",
    "numpy": ["X86_V3"]}``. Results are bit-reproducible only where these match: an FR3 IK solve in torch
    rounds its last bits differently under other kernels (AVX2 against scalar measured), and a grasp at the
    edge of a slip can then end otherwise (docs/seeds.md, "Same seed, other CPU")."""
    kernels: dict = {}
    try:
        import torch

        kernels["torch"] = torch.backends.cpu.get_cpu_capability()
    except ImportError:
        kernels["torch"] = None
    try:
        from numpy._core import _multiarray_umath as umath

        kernels["numpy"] = [name for name in umath.__cpu_dispatch__ if umath.__cpu_features__.get(name)]
    except (ImportError, AttributeError):  # numpy's private layout moved: record nothing rather than guess
        kernels["numpy"] = None
    return kernels


def command_grids() -> dict:
    """The grids the executor puts its commands on, so that other CPU kernels' last bits do not reach the
    physics: ``ik_answer_rad``, the FR3 IK's joint angles (``kinematics.ANSWER_GRID_RAD``), and ``opening_m``,
    the jaw opening (``executor.OPENING_GRID_M``). Runs recorded before the grids (no such field) solved and
    opened to the kernels' last bits: their marginal grasps need not end as a run made now does, on any
    machine."""
    from grasp_bench.robot.executor import OPENING_GRID_M
    from grasp_bench.robot.kinematics import ANSWER_GRID_RAD

    return {"ik_answer_rad": ANSWER_GRID_RAD, "opening_m": OPENING_GRID_M}


def versions() -> dict:
    return {
        "grasp_bench": package_version("grasp-bench"),
        "pybullet": package_version("pybullet"),
        "sapien": package_version("sapien"),  # the SAPIEN backend's engine, where installed
        "numpy": package_version("numpy"),
        "torch": package_version("torch"),
        "open3d": package_version("open3d"),
        "git_commit": git_commit(),
        "build": build_id(),
        "cpu_kernels": cpu_kernels(),
        "command_grids": command_grids(),
    }
