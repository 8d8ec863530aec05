"""Import PyBullet without its build-time banner (the one module outside the backends that names it)."""

from __future__ import annotations

import contextlib
import os
import sys


def import_pybullet_muted() -> None:
    """Import pybullet with fd 2 on /dev/null: its C code prints ``pybullet build time: ...`` there on
    first import, past Python's ``sys.stderr``. Later imports print nothing; a missing pybullet is left
    for the command that needs it to report."""
    if "pybullet" in sys.modules:
        return
    with contextlib.suppress(Exception):
        sys.stderr.flush()
    saved = os.dup(2)
    devnull = os.open(os.devnull, os.O_WRONLY)
    try:
        os.dup2(devnull, 2)
        import pybullet  # noqa: F401
    except ImportError:
        pass
    finally:
        os.dup2(saved, 2)
        os.close(saved)
        os.close(devnull)
