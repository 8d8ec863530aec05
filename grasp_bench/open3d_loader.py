"""Open3D, imported on first use with an error that says how to fix a broken install.

Open3D's Linux wheel links the system's libusb-1.0 at import time; where the Debian package is missing,
the bare ImportError surfaces from deep inside a sensor or a worker process and names only a ``.so``."""

from __future__ import annotations

from types import ModuleType

from grasp_bench.errors import SetupError


def load_open3d() -> ModuleType:
    """The ``open3d`` module; raises :class:`SetupError` naming the missing package if it cannot load."""
    try:
        import open3d  # lazy: open3d takes most of a second to import
    except ImportError as exc:
        raise SetupError(open3d_import_hint(exc)) from exc
    return open3d


def open3d_import_hint(exc: ImportError) -> str:
    """A one-paragraph message for an ImportError raised by ``import open3d``."""
    if "libusb" in str(exc):
        return (f"Open3D cannot load the system library libusb-1.0 ({exc}). Install it with "
                "`sudo apt-get install libusb-1.0-0` (Debian/Ubuntu; README.md lists the system packages).")
    return (f"Open3D cannot be imported ({exc}). Reinstall grasp-bench into this environment "
            "(`.venv/bin/pip install .`), which installs the open3d wheel it needs.")
