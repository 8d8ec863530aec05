"""The SAPIEN backend (PhysX on the CPU): the protocols, physical grasp tests in both executor modes, the
contact model it shares with the PyBullet backend, same-seed determinism across processes, and the error
where sapien is not installed."""

from __future__ import annotations

import json
import subprocess
import sys
import textwrap

import numpy as np
import pytest

from grasp_bench.errors import ConfigError
from grasp_bench.outcome import Outcome
from grasp_bench.robot.description import load_fr3
from grasp_bench.robot.executor import ExecutorConfig, GraspExecutor
from grasp_bench.sim.backend import make_robot, make_world
from grasp_bench.sim.config import PhysicsConfig
from helpers import grasp_from_above, place_on_table, top_down_grasp_world

pytest.importorskip("sapien")

SAPIEN = PhysicsConfig(backend="sapien")
IDENTITY = np.eye(4)  # grasps below are given in the world frame: the "camera" is the world


@pytest.fixture(scope="module")
def kinematics():
    from grasp_bench.robot.kinematics import FR3Kinematics

    return FR3Kinematics(load_fr3())


def scene(delicate, kinematics, names, mode, xy=((0.5, 0.0),), physics=SAPIEN):
    world = make_world(physics)
    place_on_table(world, delicate, names, xy)
    robot = make_robot(world, kinematics.description, mode)
    return world, GraspExecutor(world, robot, ExecutorConfig(mode=mode), kinematics if mode == "arm" else None)


@pytest.mark.parametrize("mode", ["arm", "floating"])
@pytest.mark.parametrize("name", ["lip_balm", "eraser"])
def test_a_known_good_grasp_lifts_its_object(delicate, kinematics, name, mode):
    world, executor = scene(delicate, kinematics, [name], mode)
    with world:
        result = executor.execute(grasp_from_above(world, 0), IDENTITY)
        assert result.outcome is Outcome.SUCCESS, result
        assert result.object_name == name and result.removed == (0,)
        assert world.object_pose(0)[2, 3] > 0.1  # carried up with the hand


def test_the_die_held_by_the_arm_lifts_with_its_urdf_inertia(delicate, kinematics):
    """The twin of tests/test_object_inertia.py's die grasp: PhysX keeps the 5 g die between the pads with
    the URDF's moments (2e-7 kg m^2), where PyBullet's arm shakes it out unless the moments are inflated."""
    world, executor = scene(delicate, kinematics, ["die"], "arm")
    with world:
        result = executor.execute(grasp_from_above(world, 0, depth=0.013), IDENTITY)
        assert result.outcome is Outcome.SUCCESS, result


@pytest.mark.parametrize("mode", ["arm", "floating"])
def test_a_grasp_of_air_is_an_empty_close(delicate, kinematics, mode):
    world, executor = scene(delicate, kinematics, ["lip_balm"], mode)
    with world:
        T = world.object_pose(0).copy()
        T[1, 3] += 0.12  # 12 cm beside the object
        result = executor.execute(top_down_grasp_world(T, (0.02, 0.02, 0.02), 0.03, 0.03), IDENTITY)
        assert result.outcome is Outcome.EMPTY_CLOSE and result.removed == ()


def test_a_hand_placed_inside_an_object_collides_at_the_pre_grasp(delicate, kinematics):
    """The pre-grasp test of tests/test_executor.py on PhysX: fingertips 2 cm inside the earbud case."""
    world = make_world(SAPIEN)
    place_on_table(world, delicate, ["earbud_case"], ((0.5, 0.0),))
    robot = make_robot(world, kinematics.description, "floating")
    executor = GraspExecutor(world, robot, ExecutorConfig(mode="floating", pregrasp_distance_m=0.001))
    with world:
        result = executor.execute(grasp_from_above(world, 0, width=0.01), IDENTITY)
        assert result.outcome is Outcome.COLLISION and result.record["failed_phase"] == "pregrasp", result


def test_fingers_landing_on_the_object_collide(delicate, kinematics):
    world, executor = scene(delicate, kinematics, ["earbud_case"], "floating")
    with world:
        # 45 mm wide case, hand opened to only 1 + 2 cm: the fingertips come down on its lid.
        assert executor.execute(grasp_from_above(world, 0, width=0.01), IDENTITY).outcome is Outcome.COLLISION


@pytest.mark.parametrize("name", ["eraser", "die"])
def test_a_closed_hand_grips_with_the_force_cap(delicate, kinematics, name):
    # The finger drives must deliver the executor's 20 N per finger, as PyBullet's do: with PhysX's own
    # joint speed limit a blocked finger delivered 5 N, and SAPIEN's undamped mimic tendon let the grip
    # swing between 11 and 20 N from step to step. The pads stop at the object's width plus the two 1 mm
    # hull margins, for the 5 g die as for the 24 g eraser (PyBullet's pads sink 2-3 mm into the light
    # objects at this force: docs/backends.md).
    world, executor = scene(delicate, kinematics, [name], "floating")
    with world:
        robot = executor.robot
        T = np.eye(4)
        T[:3, :3] = np.diag([1.0, -1.0, -1.0])
        T[:3, 3] = world.object_pose(0)[:3, 3] + (0.0, 0.0, 0.004)
        robot.teleport_tcp(T)
        robot.reset_fingers(0.045)
        robot.command_fingers(0.0, 20.0)
        forces = []
        for _ in range(8):
            world.step(18)
            per_finger = {}
            for link, force in robot.contacts_with_object(0):
                per_finger[link] = per_finger.get(link, 0.0) + force
            forces.append(sorted(per_finger.values()))
        assert np.allclose(forces[-4:], 20.0, atol=2.0), forces  # steady, within 10 % of the cap
        assert robot.finger_width() == pytest.approx(world.object_spec(0).dimensions_m[1] + 0.002, abs=1e-3)


@pytest.mark.parametrize("name", ["die", "key"])
def test_objects_rest_where_pybullet_puts_them(delicate, name):
    # Bullet pads every convex hull with a 1 mm margin; the SAPIEN backend gives hulls the same rest
    # offset, so an object rests at the same height on both engines.
    heights = {}
    for backend in ("pybullet", "sapien"):
        world = make_world(PhysicsConfig(backend=backend))
        with world:
            T = np.eye(4)
            T[:3, 3] = (0.5, 0.0, 0.5 * delicate.get(name).dimensions_m[2] + 0.003)
            world.add_object(0, delicate.get(name), T)
            world.settle()
            heights[backend] = world.object_pose(0)[2, 3]
    assert heights["sapien"] == pytest.approx(heights["pybullet"], abs=2e-4)


def test_a_fresh_world_repeats_an_attempt_bit_for_bit(delicate, kinematics):
    # In one process: the same scene and grasp in two fresh worlds give the same row and the same poses,
    # although the second world is built after another one ran (PhysX's global defaults are set anew).
    def attempt():
        world, executor = scene(delicate, kinematics, ["lip_balm", "eraser", "die"], "floating",
                                xy=((0.5, 0.0), (0.5, 0.06), (0.42, -0.05)))
        with world:
            row = executor.execute(grasp_from_above(world, 1), IDENTITY).to_dict()
            executor.retreat()
            return row, {i: world.object_pose(i).tolist() for i in world.object_indices}

    first = attempt()
    assert first[0]["outcome"] == "success"
    assert attempt() == first


_EPISODE = textwrap.dedent("""
    import json, sys
    import torch
    torch.set_num_threads(1)
    from grasp_bench.envs.clutter_clear import ClutterClearEnv
    from grasp_bench.observation import Observation
    from grasp_bench.policies.registry import make_policy
    from grasp_bench.seeding import env_reset_seed
    env = ClutterClearEnv(suite="delicate", backend="sapien", executor_mode="floating", max_attempts=2)
    policy = make_policy("antipodal")
    rows = {}
    for seed in json.loads(sys.argv[1]):
        obs, info = env.reset(seed=env_reset_seed("delicate", 1, seed), options={"scene": 1})
        policy.reset(info["policy_seed"])
        steps, done = [], False
        while not done:
            obs, _, terminated, truncated, info = env.step(policy.plan(Observation.from_gym(obs, info.get("privileged"))))
            steps.append(info["attempt"])
            done = terminated or truncated
        poses = {str(i): env._world.object_pose(i).tolist() for i in env._world.object_indices}
        rows[str(seed)] = {"attempts": steps, "poses": poses}
    print(json.dumps(rows, sort_keys=True))
""")


def _episodes(tmp_path, seeds) -> dict:
    out = subprocess.run([sys.executable, "-c", _EPISODE, json.dumps(seeds)], cwd=tmp_path, capture_output=True,
                         text=True, timeout=600, check=True)
    return json.loads(out.stdout.strip().splitlines()[-1])


def test_the_same_seed_gives_identical_rows_in_two_fresh_processes(tmp_path):
    # Two subprocesses: 10 s at load 3 on 2 cores (46 s at load 8), inside CI's budget for this file.
    # The second process plays another episode first: PhysX's enhanced determinism and a fresh scene per
    # reset make an episode independent of what the process simulated before (evaluate --jobs relies on it).
    alone = _episodes(tmp_path, [1])
    after_another = _episodes(tmp_path, [0, 1])
    assert alone["1"]["attempts"], "the episode made no attempt"
    assert alone["1"] == after_another["1"]


def test_a_missing_sapien_is_a_clear_error(monkeypatch):
    import grasp_bench.sim.sapien_world as sapien_world

    made = PhysicsConfig(backend="sapien")  # checked while sapien is importable
    monkeypatch.setitem(sys.modules, "sapien", None)
    monkeypatch.setitem(sys.modules, "sapien.physx", None)
    with pytest.raises(ConfigError, match=r"pip install 'grasp-bench\[sapien\]'"):
        PhysicsConfig(backend="sapien")
    with pytest.raises(ConfigError, match=r"pip install 'grasp-bench\[sapien\]'"):
        sapien_world.import_sapien()
    with pytest.raises(ConfigError, match=r"pip install 'grasp-bench\[sapien\]'"):
        make_world(made)
    assert PhysicsConfig().backend == "pybullet"  # the default never needs sapien


def test_the_env_and_the_cli_accept_the_sapien_backend():
    from grasp_bench.cli.args import choices_text
    from grasp_bench.config import resolve

    assert resolve(backend="sapien").physics.backend == "sapien"
    assert "sapien" in choices_text("backend")
    with pytest.raises(ConfigError, match="unknown backend"):
        resolve(backend="mujoco")


# -- compare across backends -----------------------------------------------------------------------
def _result(path, backend: str, sapien_version: str | None = "3.0.3"):
    """A hand-written result folder: 5 scenes x 5 seeds of one policy on ``backend``."""
    from grasp_bench.protocol.runner import EPISODES_FILE, SUMMARY_JSON

    path.mkdir(parents=True)
    rows = [{"kind": "episode", "scene": scene, "scene_name": f"delicate-{scene}", "seed": seed,
             "objects_initial": 6, "objects_removed_by_success": 5, "attempts": 7, "successes": 5, "cleared": False,
             "size_classes_present": {"small": 5, "medium": 1, "large": 0},
             "size_classes_removed": {"small": 4, "medium": 1, "large": 0}}
            for scene in range(5) for seed in range(5)]
    (path / EPISODES_FILE).write_text("".join(json.dumps(r) + "\n" for r in rows))
    summary = {"config": {"policy": "antipodal", "suite": "delicate", "seeds": list(range(5)), "scenes": None,
                          "noise": "fast", "camera": "d435_848x480", "executor_mode": "arm", "backend": backend,
                          "pile_size": 6, "checkpoint": None},
               "object_set": {"name": "delicate", "content_hash": "abc123"},
               "versions": {"grasp_bench": "0.1.0", "pybullet": "3.2.7", "sapien": sapien_version}}
    (path / SUMMARY_JSON).write_text(json.dumps(summary))
    return path


def test_compare_refuses_two_backends_unless_asked_and_then_names_them(tmp_path, capsys):
    from grasp_bench.cli import main
    from grasp_bench.cli.compare import EXIT_CANNOT_COMPARE, EXIT_OK
    from grasp_bench.protocol.compare import IncomparableResultsError, compare_results

    pybullet = _result(tmp_path / "pybullet", "pybullet", sapien_version=None)
    sapien = _result(tmp_path / "sapien", "sapien")
    with pytest.raises(IncomparableResultsError, match=r"backend differs.*--vary physics\.backend") as info:
        compare_results([pybullet, sapien])
    assert info.value.field == "backend"
    assert main(["compare", str(pybullet), str(sapien)]) == EXIT_CANNOT_COMPARE
    report = compare_results([pybullet, sapien], vary=["physics.backend"])
    assert report["comparisons"][0]["varied"] == {"physics.backend": ["pybullet", "sapien"]}
    assert report["comparisons"][0]["metrics"]["success_rate"]["difference"] == 0.0
    capsys.readouterr()
    assert main(["compare", str(pybullet), str(sapien), "--vary", "physics.backend"]) == EXIT_OK
    # Two SAPIEN runs must share the engine's version, as two PyBullet runs share PyBullet's.
    older = _result(tmp_path / "older", "sapien", sapien_version="3.0.2")
    with pytest.raises(IncomparableResultsError, match="sapien version"):
        compare_results([sapien, older])
