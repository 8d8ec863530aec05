"""Scenes: seeded clutter generation, the fixed suite, serialisation and bad input."""

import hashlib
import json
import subprocess
import sys

import numpy as np
import pytest

from grasp_bench.errors import ObjectSetError, SceneError
from grasp_bench.scene.clutter import random_pile_spec, settle_scene
from grasp_bench.scene.spec import SceneSpec
from grasp_bench.scene.suites import DELICATE, get_suite
from grasp_bench.sim.backend import populate
from grasp_bench.sim.pybullet_world import PyBulletWorld

POSE_DIGEST = """
import hashlib, sys
import numpy as np
from grasp_bench.scene.suites import DELICATE
from grasp_bench.scene.clutter import settle_scene
s = settle_scene(DELICATE.scene_spec(2, seed=1))
print(hashlib.sha256(np.stack(s.poses).tobytes()).hexdigest())
"""


def test_same_spec_gives_bit_identical_poses_in_fresh_processes(tmp_path):
    # cwd elsewhere: `python -c` puts the cwd on sys.path, and the checkout is not the installed package
    digests = {
        subprocess.run([sys.executable, "-c", POSE_DIGEST], capture_output=True, text=True, check=True,
                       cwd=tmp_path).stdout.split()[-1]
        for _ in range(2)
    }
    assert len(digests) == 1
    here = settle_scene(DELICATE.scene_spec(2, seed=1))
    assert hashlib.sha256(np.stack(here.poses).tobytes()).hexdigest() in digests


def test_different_seeds_give_different_layouts():
    a = settle_scene(DELICATE.scene_spec(0, seed=0))
    b = settle_scene(DELICATE.scene_spec(0, seed=1))
    assert not np.allclose(np.stack(a.poses), np.stack(b.poses))


@pytest.mark.parametrize("scene", range(len(DELICATE.scenes)))
def test_every_delicate_scene_settles_on_the_workspace(scene, delicate):
    settled = settle_scene(DELICATE.scene_spec(scene, seed=0))
    assert settled.rejected == ()
    assert len(settled.indices) == 6
    ws = settled.spec.workspace
    with PyBulletWorld() as world:
        populate(world, settled, delicate)
        world.step(24)
        before = world.object_poses()
        world.step(48)  # 0.2 s: a pile at rest stays put
        for i, pose in zip(settled.indices, settled.poses):
            x, y, z = pose[:3, 3]
            assert abs(x - ws.center_xy[0]) <= ws.half_extent_m and abs(y - ws.center_xy[1]) <= ws.half_extent_m
            assert 0.0 < z < 0.06
            moved = np.linalg.norm(world.object_pose(i)[:3, 3] - before[i][:3, 3])
            assert moved < 2e-3, (settled.object_names[settled.indices.index(i)], moved)
            assert np.linalg.norm(world.object_pose(i)[:3, 3] - pose[:3, 3]) < 5e-3


def test_suite_covers_the_object_set(delicate):
    used = {name for scene in DELICATE.scenes for name in scene}
    assert used == set(delicate.names())
    assert all(len(scene) == 6 for scene in DELICATE.scenes) and len(DELICATE.scenes) == 5


def test_scene_spec_round_trips_through_json():
    spec = DELICATE.scene_spec(3, seed=4)
    again = SceneSpec.from_dict(json.loads(spec.to_json()))
    assert again == spec


def test_random_pile_is_seeded(delicate):
    a = random_pile_spec("delicate", 8, seed=5)
    assert a == random_pile_spec("delicate", 8, seed=5)
    assert a != random_pile_spec("delicate", 8, seed=6)
    assert len(set(a.objects)) == 8


def test_bad_input_gives_one_clear_error():
    with pytest.raises(ObjectSetError, match="no_such_thing"):
        settle_scene(SceneSpec("delicate", ("lip_balm", "no_such_thing"), seed=0))
    with pytest.raises(SceneError, match="between 1 and"):
        random_pile_spec("delicate", 500, seed=0)
    with pytest.raises(SceneError, match="unknown suite"):
        get_suite("nope")
    with pytest.raises(SceneError, match="scenes 0..4"):
        DELICATE.scene_spec(7)
    with pytest.raises(SceneError, match="seed"):
        SceneSpec("delicate", ("pen",), seed=-1)
    with pytest.raises(SceneError, match="unknown SceneSpec keys"):
        SceneSpec.from_dict({"object_set": "delicate", "objects": ["pen"], "seed": 0, "colour": "red"})
