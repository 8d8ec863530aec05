"""The grasp executor, judged physically in real PyBullet simulations."""

import numpy as np
import pytest

from grasp_bench.grasp import GraspSet
from grasp_bench.outcome import Outcome
from grasp_bench.robot.description import load_fr3
from grasp_bench.robot.executor import OPENING_GRID_M, GraspExecutor, ExecutorConfig
from grasp_bench.robot.kinematics import FR3Kinematics
from grasp_bench.sim.pybullet_hand import PyBulletFloatingHand
from grasp_bench.sim.pybullet_robot import PyBulletRobot
from grasp_bench.sim.pybullet_world import PyBulletWorld
from helpers import grasp_from_above, place_on_table, top_down_grasp_world

IDENTITY = np.eye(4)  # grasps below are given in the world frame: the "camera" is the world


@pytest.fixture(scope="module")
def kinematics():
    return FR3Kinematics(load_fr3())


def make_world(delicate, kinematics, names, xy=((0.5, 0.0),), mode="arm", grip_force_n=None):
    world = PyBulletWorld()
    place_on_table(world, delicate, names, xy)
    if mode == "arm":
        robot = PyBulletRobot(world, kinematics.description)
    else:
        robot = PyBulletFloatingHand(world, kinematics.description)
    config = ExecutorConfig(mode=mode) if grip_force_n is None else ExecutorConfig(mode=mode, grip_force_n=grip_force_n)
    return world, GraspExecutor(world, robot, config, kinematics)


def grasp_on(world, delicate, index, width=None, depth=0.02):
    return grasp_from_above(world, index, width, depth)


@pytest.mark.parametrize("mode", ["arm", "floating"])
@pytest.mark.parametrize("name", ["lip_balm", "aa_battery", "eraser", "marker"])
def test_top_down_grasp_on_an_isolated_object_lifts_it(delicate, kinematics, name, mode):
    world, ex = make_world(delicate, kinematics, [name], mode=mode)
    with world:
        result = ex.execute(grasp_on(world, delicate, 0), IDENTITY)
        assert result.outcome is Outcome.SUCCESS, result
        assert result.object_name == name and result.removed == (0,)
        assert world.object_indices == (0,)  # judged, not removed: what leaves the scene is the env's call


@pytest.mark.parametrize("mode", ["arm", "floating"])
def test_grasp_of_empty_air_is_an_empty_close(delicate, kinematics, mode):
    world, ex = make_world(delicate, kinematics, ["lip_balm"], mode=mode)
    with world:
        T = world.object_pose(0).copy()
        T[1, 3] += 0.12  # 12 cm beside the object
        g = top_down_grasp_world(T, (0.02, 0.02, 0.02), 0.03, 0.03)
        result = ex.execute(g, IDENTITY)
        assert result.outcome is Outcome.EMPTY_CLOSE and result.removed == ()


def test_grasp_driven_into_the_table_fails(delicate, kinematics):
    world, ex = make_world(delicate, kinematics, ["lip_balm"])
    with world:
        g = grasp_on(world, delicate, 0)
        arr = g.array.copy()
        arr[0, 15] = -0.05  # grasp point 5 cm below the table top
        result = ex.execute(GraspSet(arr), IDENTITY)
        assert result.outcome is Outcome.UNREACHABLE and result.removed == ()


def test_grasp_out_of_reach_is_unreachable(delicate, kinematics):
    world, ex = make_world(delicate, kinematics, ["lip_balm"])
    with world:
        T = np.eye(4)
        T[:3, 3] = (1.3, 0.0, 0.02)
        result = ex.execute(top_down_grasp_world(T, (0.02, 0.02, 0.02), 0.02, 0.02), IDENTITY)
        assert result.outcome is Outcome.UNREACHABLE


@pytest.mark.parametrize("mode", ["arm", "floating"])
def test_grasp_that_lands_the_fingers_on_the_object_collides(delicate, kinematics, mode):
    world, ex = make_world(delicate, kinematics, ["earbud_case"], mode=mode)
    with world:
        z0 = world.object_pose(0)[2, 3]
        # 45 mm wide case, hand opened to only 1 + 2 cm: the fingertips come down on its lid.
        result = ex.execute(grasp_on(world, delicate, 0, width=0.01), IDENTITY)
        assert result.outcome is Outcome.COLLISION and result.removed == ()
        ex.retreat()
        assert abs(world.object_pose(0)[2, 3] - z0) < 0.01


@pytest.mark.parametrize("mode", ["arm", "floating"])
def test_a_hand_placed_inside_an_object_collides_at_the_pre_grasp(delicate, kinematics, mode):
    """With a 1 mm stand-off the pre-grasp is the grasp itself, whose fingertips are 2 cm inside the
    earbud case's lid. PyBullet's collision detection reports that overlap at 0 N before any step, so
    the pre-grasp test must count contact points, not forces (docs/backends.md)."""
    world = PyBulletWorld()
    place_on_table(world, delicate, ["earbud_case"], ((0.5, 0.0),))
    robot = (PyBulletRobot if mode == "arm" else PyBulletFloatingHand)(world, kinematics.description)
    ex = GraspExecutor(world, robot, ExecutorConfig(mode=mode, pregrasp_distance_m=0.001), kinematics)
    with world:
        z0 = world.object_pose(0)[2, 3]
        result = ex.execute(grasp_on(world, delicate, 0, width=0.01), IDENTITY)
        assert result.outcome is Outcome.COLLISION, result
        assert result.record["failed_phase"] == "pregrasp", result.record
        ex.retreat()
        assert abs(world.object_pose(0)[2, 3] - z0) < 1e-3  # judged before anything moved


def test_no_grasp_is_recorded(delicate, kinematics):
    world, ex = make_world(delicate, kinematics, ["pen"])
    with world:
        assert ex.execute(GraspSet.empty(), IDENTITY).outcome is Outcome.NO_GRASP


def test_the_best_feasible_grasp_is_executed(delicate, kinematics):
    world, ex = make_world(delicate, kinematics, ["aa_battery"])
    with world:
        good = grasp_on(world, delicate, 0)
        far = good.array.copy()
        far[0, 13] = 1.4  # unreachable, but scored higher
        far[0, 0] = 5.0
        result = ex.execute(GraspSet(np.vstack([far, good.array])), IDENTITY)
        assert result.outcome is Outcome.SUCCESS and result.grasp_rank == 1


@pytest.mark.parametrize("mode", ["arm", "floating"])
def test_a_grip_too_weak_to_hold_the_object_slips(delicate, kinematics, mode):
    # 0.05 N per finger holds a 23 g AA battery between the pads but cannot lift it (0.2 N lifts
    # the lighter eraser and lip balm): the object is judged on what it did, not on the fingers.
    world, weak = make_world(delicate, kinematics, ["aa_battery"], mode=mode, grip_force_n=0.05)
    with world:
        result = weak.execute(grasp_on(world, delicate, 0), IDENTITY)
        assert result.outcome is Outcome.SLIPPED and result.object_name == "aa_battery"
        assert result.removed == ()


def test_widths_a_kernels_last_bits_apart_give_the_same_physics(delicate, kinematics):
    # A network's regressed width differs by up to ~6e-8 m between torch's kernel sets (executor.OPENING_GRID_M);
    # the jaw opening is commanded on a 10 um grid, so the fingers, contacts and outcome are the same bit for bit.
    records = []
    for nudge in (0.0, 3e-8):
        world, ex = make_world(delicate, kinematics, ["aa_battery"])
        with world:
            grasp = grasp_on(world, delicate, 0)
            grasp.array[0, 1] += nudge
            result = ex.execute(grasp, IDENTITY)
            # the object's pose after the lift and hold, at full precision (the rows round theirs)
            records.append((result.outcome, result.record["grasp"]["opening_m"], world.object_pose(0).tobytes()))
    assert records[0][0] is Outcome.SUCCESS
    assert records[0] == records[1]
    assert abs(records[0][1] / OPENING_GRID_M - round(records[0][1] / OPENING_GRID_M)) < 1e-6
