"""The backend interface: the PyBullet and SAPIEN classes provide every member of the protocols the rest uses."""

import typing

import pytest

from grasp_bench.robot.description import load_fr3
from grasp_bench.sim.backend import Arm, FloatingHand, World, make_robot, make_world
from grasp_bench.sim.config import PhysicsConfig


def _members(protocol) -> set[str]:
    names = set()
    for cls in protocol.__mro__:
        if cls in (typing.Protocol, typing.Generic, object):
            continue
        names.update(n for n in vars(cls) if not n.startswith("_"))
        names.update(getattr(cls, "__annotations__", {}))
    return names


def test_the_world_provides_the_world_protocol():
    world = make_world(PhysicsConfig())
    try:
        missing = sorted(n for n in _members(World) if not hasattr(world, n))
        assert missing == []
        assert world.physics == PhysicsConfig()
    finally:
        world.close()


@pytest.mark.parametrize("backend", ["pybullet", "sapien"])
@pytest.mark.parametrize("mode, protocol", [("arm", Arm), ("floating", FloatingHand)])
def test_each_robot_provides_its_protocol_and_one_hand_model(mode, protocol, backend):
    if backend == "sapien":
        pytest.importorskip("sapien")
    world = make_world(PhysicsConfig(backend=backend))
    try:
        assert sorted(n for n in _members(World) if not hasattr(world, n)) == []
        robot = make_robot(world, load_fr3(), mode)
        assert sorted(n for n in _members(protocol) if not hasattr(robot, n)) == []
        world.step(10)
        assert robot.finger_width() == pytest.approx(2 * robot.description.finger_max_m, abs=1e-3)  # held open
        assert robot.contacts_with_table() == []
    finally:
        world.close()
