"""Settled scenes cached on disk, so a ``reset`` of a scene already dropped once loads its rest poses.

Dropping and settling a scene is deterministic (``scene/clutter.py``: fresh simulator, fixed call
order), and took 10-13 % of a delicate suite's CPU (issue 15), repeated for every policy, checkpoint
and rerun of the same (scene, seed). The cache stores what ``settle_scene`` returns, bit for bit
(float64 poses in an ``.npz``), under a key that hashes everything the settle depends on:

- the SceneSpec (object set name, objects, seed, workspace) and the whole PhysicsConfig, backend
  name included (a SAPIEN-settled scene is another scene);
- the object set's content hash (meshes, collision parts, manifest);
- a code salt: the source of the modules that place, load and simulate the objects (``scene/``'s
  clutter, spec and object-set loader, ``workspace.py``, and ``sim/``'s backend, config and the
  backend's own World module), the versions of numpy, scipy and the backend's
  package, and the machine architecture. Any edit there makes a new key, so a stale entry is never
  read; old entries are simply left unused. The robot and hand modules are left out: they never run
  during a settle, and are edited far more often.

Where: ``$GRASP_BENCH_CACHE/settled-scenes/`` when the variable names a folder, else
``$XDG_CACHE_HOME/grasp-bench/...`` or ``~/.cache/grasp-bench/...``; ``GRASP_BENCH_CACHE=off`` (or
0, false, no, none) switches it off. Writes go to a temporary file renamed into place, so parallel
workers never see half a file; a file that does not load, or whose stored key differs, is ignored
and rewritten. A cache folder that cannot be written only costs the time (a warning is logged).
"""

from __future__ import annotations

import hashlib
import io
import json
import logging
import os
import platform
import tempfile
from dataclasses import asdict, dataclass
from importlib import metadata
from pathlib import Path
from typing import Mapping

import numpy as np

from grasp_bench.scene.clutter import SettledScene, settle_scene
from grasp_bench.scene.object_set import ObjectSet, load_object_set
from grasp_bench.scene.spec import SceneSpec
from grasp_bench.sim.config import PhysicsConfig

__all__ = ["CACHE_ENV_VAR", "SceneCache", "scene_cache_key", "settled_scene"]

log = logging.getLogger(__name__)

CACHE_ENV_VAR = "GRASP_BENCH_CACHE"
"""Environment variable naming the cache root folder, or ``off`` to disable the cache."""
_OFF_VALUES = frozenset({"off", "0", "false", "no", "none"})
FORMAT = "grasp-bench-settled-scene/1"
"""Version of the file layout below; part of the key, so a new layout never reads an old file."""
_SUBDIR = "settled-scenes"

_PACKAGE_ROOT = Path(__file__).resolve().parents[1]
_SETTLE_SOURCES = ("scene/clutter.py", "scene/spec.py", "scene/object_set.py", "workspace.py", "sim/backend.py",
                   "sim/config.py")
"""Modules (relative to the package) whose code decides the settled poses, besides ``sim/*world*.py``."""
_WORLD_MODULES = "sim/*world*.py"
"""Each backend's World (``sim/pybullet_world.py``, ``sim/sapien_world.py``); a backend's key hashes its
own ``sim/BACKEND_world.py``, or all of them where it has none by that name."""
_WORLD_BORROWS = {"sapien": ("sim/pybullet_world.py",)}
"""Other World modules a backend's World takes code from: SapienWorld reuses PyBulletWorld's settle rule,
camera meshes and table constants, so an edit there must invalidate SAPIEN-settled scenes too."""
_BACKEND_DISTRIBUTIONS = {"pybullet": "pybullet", "sapien": "sapien"}
"""Physics backend name -> the PyPI distribution whose version is part of the key."""


def _version(distribution: str) -> str:
    try:
        return metadata.version(distribution)
    except metadata.PackageNotFoundError:
        return "absent"


def _code_salt(backend: str) -> dict:
    """What in the code and the environment decides a settled scene besides its inputs: the source
    hash of the settle path, library versions and the machine architecture."""
    digest = hashlib.sha256()
    own = _PACKAGE_ROOT / "sim" / f"{backend}_world.py"
    worlds = [own] if own.is_file() else sorted(_PACKAGE_ROOT.glob(_WORLD_MODULES))
    worlds += [_PACKAGE_ROOT / rel for rel in _WORLD_BORROWS.get(backend, ())]
    sources = [_PACKAGE_ROOT / rel for rel in _SETTLE_SOURCES] + worlds
    for path in sources:
        digest.update(path.relative_to(_PACKAGE_ROOT).as_posix().encode() + b"\0")
        digest.update(path.read_bytes() if path.is_file() else b"<missing>")
        digest.update(b"\0")
    return {
        "source_sha256": digest.hexdigest(),
        "numpy": np.__version__,
        "scipy": _version("scipy"),
        "backend": _version(_BACKEND_DISTRIBUTIONS.get(backend, backend)),
        "machine": platform.machine(),
    }


def scene_cache_key(spec: SceneSpec, physics: PhysicsConfig, object_set: ObjectSet) -> tuple[str, str]:
    """The cache key of settling ``spec`` under ``physics``: (sha256 hex used as the file name, the
    canonical JSON it hashes, stored in the file and checked on load)."""
    fields = {
        "format": FORMAT,
        "spec": spec.to_dict(),
        "physics": asdict(physics),
        "object_set_sha256": object_set.content_hash,
        "code": _code_salt(physics.backend),
    }
    text = json.dumps(fields, sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(text.encode()).hexdigest(), text


@dataclass(frozen=True)
class SceneCache:
    """A folder of settled scenes, one ``KEY.npz`` each; ``root=None`` is a disabled cache."""

    root: Path | None
    """Folder holding the files (None: no caching, every call settles)."""

    @classmethod
    def from_environment(cls, environ: Mapping[str, str] | None = None) -> "SceneCache":
        """The cache that ``GRASP_BENCH_CACHE`` (or the XDG default, ``~/.cache/grasp-bench``) names."""
        environ = os.environ if environ is None else environ
        value = environ.get(CACHE_ENV_VAR, "").strip()
        if value.lower() in _OFF_VALUES:
            return cls(None)
        if value:
            base = Path(value).expanduser()
        else:
            xdg = environ.get("XDG_CACHE_HOME", "").strip()
            base = (Path(xdg).expanduser() if xdg else Path.home() / ".cache") / "grasp-bench"
        return cls(base / _SUBDIR)

    def path_for(self, key: str) -> Path:
        """The file of ``key`` (the first value of ``scene_cache_key``)."""
        if self.root is None:
            raise ValueError("a disabled SceneCache has no files")
        return self.root / f"{key}.npz"

    def load(self, key: str, key_text: str, spec: SceneSpec) -> SettledScene | None:
        """The settled scene stored under ``key``, or None when there is none, it does not load (a
        damaged or foreign file) or it was stored under another key text."""
        if self.root is None:
            return None
        path = self.path_for(key)
        try:
            with np.load(path, allow_pickle=False) as data:
                if str(data["key"]) != key_text:
                    raise ValueError("stored under another key")
                names = tuple(str(n) for n in data["object_names"])
                indices = tuple(int(i) for i in data["indices"])
                poses = np.asarray(data["poses"], dtype=np.float64)
                rejected = tuple(int(i) for i in data["rejected"])
                simulated_time_s = float(data["simulated_time_s"])
        except FileNotFoundError:
            return None
        except Exception as exc:  # noqa: BLE001 - any unreadable file is a miss; it is rewritten
            log.warning("ignoring settled-scene cache file %s (%s: %s); it will be rewritten", path,
                        type(exc).__name__, exc)
            return None
        if poses.shape != (len(indices), 4, 4) or len(names) != len(indices):
            log.warning("ignoring settled-scene cache file %s (inconsistent shapes); it will be rewritten", path)
            return None
        return SettledScene(spec=spec, object_names=names, indices=indices,
                            poses=tuple(np.array(p) for p in poses), rejected=rejected,
                            simulated_time_s=simulated_time_s)

    def store(self, key: str, key_text: str, settled: SettledScene) -> None:
        """Write ``settled`` under ``key`` atomically (a temporary file renamed into place); a folder
        that cannot be written is logged and skipped."""
        if self.root is None:
            return
        buffer = io.BytesIO()
        np.savez(
            buffer,
            key=np.array(key_text),
            object_names=np.array(settled.object_names, dtype=str),
            indices=np.array(settled.indices, dtype=np.int64),
            poses=np.array(settled.poses, dtype=np.float64).reshape(len(settled.indices), 4, 4),
            rejected=np.array(settled.rejected, dtype=np.int64),
            simulated_time_s=np.float64(settled.simulated_time_s),
        )
        tmp = None
        try:
            self.root.mkdir(parents=True, exist_ok=True)
            # A unique temporary name per writer: two jobs storing the same scene each rename a whole file.
            fd, tmp = tempfile.mkstemp(prefix=f".{key[:16]}.", suffix=".tmp", dir=self.root)
            with os.fdopen(fd, "wb") as f:
                f.write(buffer.getvalue())
                f.flush()
                os.fsync(f.fileno())
            os.chmod(tmp, 0o644)  # mkstemp's 0600 would hide the file from others sharing the cache
            os.replace(tmp, self.path_for(key))
            tmp = None
        except OSError as exc:
            log.warning("cannot write the settled-scene cache under %s (%s); set %s to a writable folder or "
                        "to 'off'", self.root, exc, CACHE_ENV_VAR)
        finally:
            if tmp is not None:
                try:
                    os.unlink(tmp)
                except OSError:
                    pass


def settled_scene(spec: SceneSpec, physics: PhysicsConfig | None = None, object_set: ObjectSet | None = None,
                  cache: SceneCache | None = None) -> SettledScene:
    """``settle_scene(spec, physics, object_set)``, read from ``cache`` when it holds the scene and
    written to it otherwise (poses in the world frame, metres; bit-identical either way).

    ``cache`` defaults to ``SceneCache.from_environment()`` (``GRASP_BENCH_CACHE``)."""
    physics = physics or PhysicsConfig()
    object_set = object_set or load_object_set(spec.object_set)
    cache = SceneCache.from_environment() if cache is None else cache
    if cache.root is None:
        return settle_scene(spec, physics=physics, object_set=object_set)
    key, key_text = scene_cache_key(spec, physics, object_set)
    cached = cache.load(key, key_text, spec)
    if cached is not None:
        log.debug("settled scene %s from the cache (%s)", spec.name, key[:12])
        return cached
    settled = settle_scene(spec, physics=physics, object_set=object_set)
    cache.store(key, key_text, settled)
    return settled
