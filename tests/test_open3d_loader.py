"""A broken Open3D install surfaces as a SetupError that names the fix, through every lazy import site."""

import importlib.abc
import subprocess
import sys

import numpy as np
import pytest

from grasp_bench.errors import GraspBenchError, SetupError
from grasp_bench.open3d_loader import load_open3d
from grasp_bench.pointcloud import voxel_down_sample


class _BrokenOpen3d(importlib.abc.MetaPathFinder):
    """Fails ``import open3d`` the way the wheel does on a machine without Debian's libusb-1.0-0."""

    def __init__(self, message: str):
        self.message = message

    def find_spec(self, name, path=None, target=None):
        if name == "open3d" or name.startswith("open3d."):
            raise ImportError(self.message)
        return None


def _break_open3d(monkeypatch, message: str) -> None:
    for name in [m for m in sys.modules if m == "open3d" or m.startswith("open3d.")]:
        monkeypatch.delitem(sys.modules, name)
    monkeypatch.setattr(sys, "meta_path", [_BrokenOpen3d(message), *sys.meta_path])


def test_load_open3d_returns_the_module():
    assert load_open3d().__name__ == "open3d"


def test_missing_libusb_names_the_debian_package(monkeypatch):
    _break_open3d(monkeypatch, "libusb-1.0.so.0: cannot open shared object file: No such file or directory")
    with pytest.raises(SetupError, match=r"apt-get install libusb-1.0-0") as info:
        load_open3d()
    assert isinstance(info.value, GraspBenchError)  # the CLI prints it as one line, exit 1


def test_other_import_failures_name_the_reinstall(monkeypatch):
    _break_open3d(monkeypatch, "No module named 'open3d'")
    with pytest.raises(SetupError, match=r"pip install \."):
        load_open3d()


def test_a_lazy_import_site_raises_the_setup_error(monkeypatch):
    _break_open3d(monkeypatch, "libusb-1.0.so.0: cannot open shared object file")
    with pytest.raises(SetupError, match="libusb-1.0-0"):
        voxel_down_sample(np.zeros((4, 3)), 0.01)


def test_the_cli_prints_one_line_without_a_traceback(tmp_path):
    # A fresh interpreter whose open3d import fails as on a machine without libusb; `dataset make`
    # reaches Open3D in its label stage (first in a worker process with --jobs 2, here in-process).
    script = (
        "import importlib.abc, sys\n"
        "class F(importlib.abc.MetaPathFinder):\n"
        "    def find_spec(self, name, path=None, target=None):\n"
        "        if name.split('.')[0] == 'open3d': raise ImportError('libusb-1.0.so.0: cannot open shared object file')\n"
        "sys.meta_path.insert(0, F())\n"
        "from grasp_bench.cli import main\n"
        f"sys.exit(main(['dataset', 'make', '--out', r'{tmp_path / 'd'}', '--scenes', '1', '--views', '1', '--objects', '2',"
        " '--label-points', '16', '--quiet']))\n"
    )
    proc = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=300,
                          cwd=tmp_path)  # not the checkout: CI tests the installed package
    assert proc.returncode == 1, proc.stderr[-2000:]
    assert "Traceback" not in proc.stderr
    assert "apt-get install libusb-1.0-0" in proc.stderr
