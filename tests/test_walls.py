"""The walls of DESIGN.md, read from the source: who may import whom.

Imports are collected statically from every module, lazy (function-level) imports included, so a
wall cannot be crossed behind an ``import`` inside a function.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

# The source tree, not the installed copy: CI installs a wheel, whose grasp_bench/ also holds the
# mapped policies/ and data folders. policies/ installs as grasp_bench.policies (pyproject's
# package-dir); read it where it lies.
REPO = Path(__file__).resolve().parents[1]
PACKAGE = REPO / "grasp_bench"
POLICIES = REPO / "policies"
SIMULATORS = {"pybullet", "pybullet_utils", "sapien"}
"""Top-level modules that are a physics simulator. (``pybullet_data``, a folder of URDFs and meshes,
is data: robot/description.py reads the Panda meshes from it.)"""


def _modules() -> dict[str, Path]:
    """Dotted module name -> file, for the package and the policies folder."""
    found = {}
    for root, prefix in ((PACKAGE, "grasp_bench"), (POLICIES, "grasp_bench.policies")):
        for path in sorted(root.rglob("*.py")):
            parts = path.relative_to(root).with_suffix("").parts
            if parts[-1] == "__init__":
                parts = parts[:-1]
            name = ".".join((prefix, *parts))
            if root == PACKAGE and name.startswith("grasp_bench.policies"):
                continue  # an installed copy's link; policies/ is read from the repo folder
            found[name] = path
    return found


def _imports(path: Path) -> set[str]:
    """Every module a file imports, absolute dotted names."""
    names = set()
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"), filename=str(path))):
        if isinstance(node, ast.Import):
            names.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            names.add(node.module)
            names.update(f"{node.module}.{alias.name}" for alias in node.names)
    return names


MODULES = _modules()


def _within(name: str, package: str) -> bool:
    return name == package or name.startswith(package + ".")


def _crossings(source: str, forbidden: tuple[str, ...]) -> dict[str, list[str]]:
    out = {}
    for name, path in MODULES.items():
        if _within(name, source):
            bad = sorted(i for i in _imports(path) if any(_within(i, f) for f in forbidden))
            if bad:
                out[name] = bad
    return out


def test_the_scan_sees_the_packages():
    assert {"grasp_bench.sim.pybullet_world", "grasp_bench.policies.antipodal", "grasp_bench.protocol.runner"} <= set(MODULES)
    assert "pybullet" in _imports(MODULES["grasp_bench.sim.pybullet_world"])


def test_only_sim_imports_a_simulator():
    offenders = {
        name: sorted(i for i in _imports(path) if i.split(".")[0] in SIMULATORS)
        for name, path in MODULES.items() if not _within(name, "grasp_bench.sim")
    }
    assert {k: v for k, v in offenders.items() if v} == {}


@pytest.mark.parametrize("source, forbidden", [
    # a policy sees only Observations, so the same policy runs on a real robot's frames
    ("grasp_bench.policies", ("grasp_bench.sim", "grasp_bench.envs", "grasp_bench.robot")),
    # the physics backends know neither policies nor the protocol
    ("grasp_bench.sim", ("grasp_bench.protocol", "grasp_bench.policies", "grasp_bench.envs")),
    # the camera does not know the arm or the simulator
    ("grasp_bench.sensors", ("grasp_bench.robot", "grasp_bench.sim", "grasp_bench.envs")),
    # grasps and observations are plain data
    ("grasp_bench.grasp", ("grasp_bench.sim", "grasp_bench.envs", "grasp_bench.robot", "grasp_bench.protocol")),
    ("grasp_bench.observation", ("grasp_bench.sim", "grasp_bench.envs", "grasp_bench.robot")),
    # the episode rules are testable without physics
    ("grasp_bench.envs.episode", ("grasp_bench.sim", "grasp_bench.robot")),
])
def test_design_walls_hold(source, forbidden):
    assert _crossings(source, forbidden) == {}


_TALKS_TO_THE_USER = {"print", "input", "exit", "quit"}
"""Builtins only a command line may call: the library raises and logs (STYLE.md 12)."""
_PRINTS_PENDING: dict[str, str] = {}
"""Modules known to print, each with why it is not fixed yet; the test fails once one is clean, so the list shrinks."""


def _talks_to_the_user(path: Path) -> list[str]:
    found = []
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"), filename=str(path))):
        if not isinstance(node, ast.Call):
            continue
        func = node.func
        if isinstance(func, ast.Name) and func.id in _TALKS_TO_THE_USER:
            found.append(f"{func.id}() line {node.lineno}")
        elif isinstance(func, ast.Attribute) and func.attr == "exit" and getattr(func.value, "id", None) in ("sys", "os"):
            found.append(f"{func.value.id}.exit() line {node.lineno}")
    return found


def test_only_the_cli_package_prints_or_exits():
    offenders = {name: _talks_to_the_user(path) for name, path in MODULES.items()
                 if not _within(name, "grasp_bench.cli") and name not in _PRINTS_PENDING}
    assert {k: v for k, v in offenders.items() if v} == {}
    assert _talks_to_the_user(MODULES["grasp_bench.cli"]), "the scan must see the CLI's own prints"
    for name in _PRINTS_PENDING:
        assert _talks_to_the_user(MODULES[name]), f"{name} no longer prints: drop it from _PRINTS_PENDING"


def test_the_runner_uses_the_public_gym_api_only():
    text = (PACKAGE / "protocol" / "runner.py").read_text(encoding="utf-8")
    assert ".unwrapped" not in text and "._world" not in text and "._suite" not in text
    assert "._frame" not in (PACKAGE / "scene" / "preview.py").read_text(encoding="utf-8")
