"""The settled-scene cache (grasp_bench/scene/cache.py): bit-identical scenes cold and warm, keys that
change with every input, damaged files ignored and rewritten, and a cache that can be switched off."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from grasp_bench.scene import cache as cache_module
from grasp_bench.scene.cache import SceneCache, scene_cache_key, settled_scene
from grasp_bench.scene.clutter import settle_scene
from grasp_bench.scene.spec import SceneSpec
from grasp_bench.sim.config import PhysicsConfig

SPEC = SceneSpec("delicate", ("lip_balm", "key", "pen"), seed=3, name="cache-test")


def _assert_identical(a, b) -> None:
    assert a.spec == b.spec
    assert (a.object_names, a.indices, a.rejected) == (b.object_names, b.indices, b.rejected)
    assert a.simulated_time_s == b.simulated_time_s
    assert len(a.poses) == len(b.poses)
    for p, q in zip(a.poses, b.poses):
        assert p.dtype == q.dtype == np.float64 and p.shape == q.shape == (4, 4)
        assert p.tobytes() == q.tobytes()  # bit for bit, not approximately


@pytest.fixture(scope="module")
def fresh(delicate):
    return settle_scene(SPEC, object_set=delicate)


def test_a_warm_cache_returns_the_settled_scene_bit_for_bit_without_simulating(tmp_path, delicate, fresh, monkeypatch):
    cache = SceneCache(tmp_path / "scenes")
    cold = settled_scene(SPEC, object_set=delicate, cache=cache)
    _assert_identical(cold, fresh)
    key, _ = scene_cache_key(SPEC, PhysicsConfig(), delicate)
    assert cache.path_for(key).is_file()
    assert not list(cache.root.glob("*.tmp")), "the temporary file is renamed into place"

    def no_simulation(*args, **kwargs):
        raise AssertionError("a warm cache must not settle again")

    monkeypatch.setattr(cache_module, "settle_scene", no_simulation)
    warm = settled_scene(SPEC, object_set=delicate, cache=cache)
    _assert_identical(warm, fresh)


@pytest.mark.parametrize("damage", ["garbage", "truncated", "other key"])
def test_a_damaged_cache_file_is_ignored_and_rewritten(tmp_path, delicate, fresh, damage):
    cache = SceneCache(tmp_path)
    key, key_text = scene_cache_key(SPEC, PhysicsConfig(), delicate)
    settled_scene(SPEC, object_set=delicate, cache=cache)
    path = cache.path_for(key)
    good = path.read_bytes()
    if damage == "garbage":
        path.write_bytes(b"not an npz at all")
    elif damage == "truncated":
        path.write_bytes(good[: len(good) // 2])
    else:  # a whole file of another scene under this name (e.g. copied by hand)
        other = replace(SPEC, seed=4)
        other_key, other_text = scene_cache_key(other, PhysicsConfig(), delicate)
        cache.store(other_key, other_text, settle_scene(other, object_set=delicate))
        path.write_bytes(cache.path_for(other_key).read_bytes())
    assert cache.load(key, key_text, SPEC) is None
    _assert_identical(settled_scene(SPEC, object_set=delicate, cache=cache), fresh)
    _assert_identical(cache.load(key, key_text, SPEC), fresh)  # rewritten


def test_the_key_changes_with_every_input_of_the_settle(delicate):
    base, text = scene_cache_key(SPEC, PhysicsConfig(), delicate)
    assert '"backend":"pybullet"' in text and delicate.content_hash in text
    variants = [
        scene_cache_key(replace(SPEC, seed=4), PhysicsConfig(), delicate),
        scene_cache_key(replace(SPEC, objects=("key", "lip_balm", "pen")), PhysicsConfig(), delicate),
        scene_cache_key(SPEC, PhysicsConfig(solver_iterations=100), delicate),
        scene_cache_key(SPEC, PhysicsConfig(table_friction=0.6), delicate),
        scene_cache_key(SPEC, PhysicsConfig(), replace(delicate, content_hash="0" * 64)),
    ]
    assert len({base, *(key for key, _ in variants)}) == len(variants) + 1
    assert scene_cache_key(SPEC, PhysicsConfig(), delicate)[0] == base, "the key is deterministic"


def test_the_key_changes_when_the_settle_code_changes(tmp_path, delicate, monkeypatch):
    base, _ = scene_cache_key(SPEC, PhysicsConfig(), delicate)
    package = Path(cache_module.__file__).resolve().parents[1]
    copy = tmp_path / "grasp_bench"
    for rel in (*cache_module._SETTLE_SOURCES, *(p.relative_to(package).as_posix() for p in package.glob(cache_module._WORLD_MODULES))):
        (copy / rel).parent.mkdir(parents=True, exist_ok=True)
        (copy / rel).write_bytes((package / rel).read_bytes())
    monkeypatch.setattr(cache_module, "_PACKAGE_ROOT", copy)
    assert scene_cache_key(SPEC, PhysicsConfig(), delicate)[0] == base
    clutter = copy / "scene" / "clutter.py"
    clutter.write_text(clutter.read_text() + "\n# a change to the settle\n")
    changed, _ = scene_cache_key(SPEC, PhysicsConfig(), delicate)
    assert changed != base
    world = copy / "sim" / "pybullet_world.py"
    world.write_text(world.read_text() + "\n# a change to the world\n")
    assert scene_cache_key(SPEC, PhysicsConfig(), delicate)[0] not in (base, changed)
    other_backend = copy / "sim" / "sapien_world.py"  # another backend's World: not this key's code
    before = scene_cache_key(SPEC, PhysicsConfig(), delicate)[0]
    other_backend.write_text("# another backend\n")
    assert scene_cache_key(SPEC, PhysicsConfig(), delicate)[0] == before


def test_the_environment_variable_names_the_folder_or_switches_the_cache_off(tmp_path):
    assert SceneCache.from_environment({"GRASP_BENCH_CACHE": str(tmp_path)}).root == tmp_path / "settled-scenes"
    for off in ("off", "OFF", "0", "none", "false"):
        assert SceneCache.from_environment({"GRASP_BENCH_CACHE": off}).root is None
    assert SceneCache.from_environment({"XDG_CACHE_HOME": str(tmp_path)}).root == tmp_path / "grasp-bench" / "settled-scenes"
    assert SceneCache.from_environment({}).root == Path.home() / ".cache" / "grasp-bench" / "settled-scenes"


def test_a_disabled_or_unwritable_cache_still_settles(tmp_path, delicate, fresh, monkeypatch):
    monkeypatch.setenv("GRASP_BENCH_CACHE", "off")
    _assert_identical(settled_scene(SPEC, object_set=delicate), fresh)
    blocker = tmp_path / "a-file"
    blocker.write_text("")
    unwritable = SceneCache(blocker / "scenes")  # mkdir under a file fails, even as root
    _assert_identical(settled_scene(SPEC, object_set=delicate, cache=unwritable), fresh)


def test_an_episode_is_the_same_from_a_cold_and_a_warm_cache(tmp_path, monkeypatch):
    from grasp_bench.envs.clutter_clear import ClutterClearEnv

    monkeypatch.setenv("GRASP_BENCH_CACHE", str(tmp_path))
    frames = []
    for _ in range(2):  # cold, then warm
        env = ClutterClearEnv(suite="delicate", privileged=True, executor_mode="floating")
        try:
            obs, info = env.reset(seed=0, options={"scene": 1})
            frames.append((obs["depth"].tobytes(), obs["rgb"].tobytes(),
                           {i: T.tobytes() for i, T in info["privileged"]["object_poses"].items()}))
        finally:
            env.close()
    assert len(list((tmp_path / "settled-scenes").glob("*.npz"))) == 1
    assert frames[0] == frames[1]
