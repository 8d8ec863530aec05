"""What the rest of grasp-bench may ask of a physics backend: the ``World`` and ``Robot`` protocols.

The executor, the scene settler and the env are written against these; ``sim/pybullet_*.py`` and
``sim/sapien_*.py`` implement them, and ``make_world`` / ``make_robot`` pick one by
``PhysicsConfig.backend``. Nothing outside ``grasp_bench/sim/`` imports a simulator: body ids, clients
and link indices stay behind this interface. Units: metres, seconds, newtons; poses are 4 x 4 world-frame
matrices of body frames.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Protocol

import numpy as np

from grasp_bench.sim.config import PhysicsConfig

if TYPE_CHECKING:
    from grasp_bench.robot.description import RobotDescription
    from grasp_bench.scene.object_set import ObjectSpec
    from grasp_bench.sensors.raycast import MeshInstance

__all__ = ["Arm", "FloatingHand", "Robot", "World", "contact_pieces", "make_robot", "make_world", "populate"]


class World(Protocol):
    """A table (top face at z = 0) with scene objects, keyed by their scene index."""

    physics: PhysicsConfig

    @property
    def object_indices(self) -> tuple[int, ...]:
        """Indices of the objects still in the world, ascending."""

    def add_object(self, index: int, spec: ObjectSpec, T_world_object: np.ndarray) -> object:
        """Load ``spec`` as scene object ``index`` at a world pose (body frame)."""

    def remove_object(self, index: int) -> None:
        """Take scene object ``index`` out of the world."""

    def set_object_pose(self, index: int, T_world_object: np.ndarray) -> None:
        """Teleport an object (body frame pose) and zero its velocity."""

    def object_spec(self, index: int) -> ObjectSpec:
        """The object-set entry scene object ``index`` was loaded from."""

    def object_pose(self, index: int) -> np.ndarray:
        """World pose (4 x 4) of the object's body frame."""

    def object_poses(self) -> dict[int, np.ndarray]:
        """``object_pose`` of every object still in the world."""

    def object_aabb(self, index: int) -> tuple[np.ndarray, np.ndarray]:
        """World axis-aligned bounds (lower, upper corner) of an object's collision shape."""

    def step(self, n: int = 1) -> None:
        """Advance physics by ``n`` steps of ``physics.time_step_s``."""

    def settle(self, min_time_s: float = 0.2, timeout_s: float | None = None, window_s: float = 0.1) -> float:
        """Step until the objects rest (or ``timeout_s``); returns the simulated time (s)."""

    def update_contacts(self) -> None:
        """Recompute contacts without stepping (after a teleport, before asking about contacts)."""

    def objects_touching_table(self) -> set[int]:
        """Scene indices of the objects in contact with the table."""

    def mesh_instances(self) -> list[MeshInstance]:
        """The table (segment 0) and each object (segment index + 1) as meshes, for the camera."""

    def close(self) -> None:
        """Release the simulator (idempotent)."""


class Robot(Protocol):
    """A Franka Hand in a World, on the FR3 or floating: what judging a grasp needs."""

    description: RobotDescription
    finger_link_ids: list
    """Opaque ids of the left and right finger links, as ``contacts_with_*`` report them."""

    def tcp_pose(self) -> np.ndarray:
        """World pose of the TCP (z = approach, y = finger motion)."""

    def link_poses(self) -> dict[str, np.ndarray]:
        """World pose (4 x 4) of every link frame, by URDF link name (recordings and the viewer camera
        only; the executor never asks)."""

    def reset_fingers(self, width_m: float) -> None:
        """Teleport the fingers to an opening of ``width_m`` and hold it."""

    def command_fingers(self, width_m: float, force_n: float, max_speed_mps: float = 0.1) -> None:
        """Drive the fingers towards ``width_m`` with at most ``force_n`` per finger."""

    def finger_width(self) -> float:
        """Current opening between the pads (m)."""

    def contacts_with_table(self) -> list[tuple[object, float]]:
        """(robot link id, normal force N) of every contact point with the table."""

    def contacts_with_object(self, index: int) -> list[tuple[object, float]]:
        """(robot link id, normal force N) of every contact point with scene object ``index``."""


class Arm(Robot, Protocol):
    """The FR3 on a fixed base: joint-space teleports and position control."""

    T_world_base: np.ndarray

    def arm_q(self) -> np.ndarray:
        """The 7 arm joint positions (rad)."""

    def reset_arm(self, q: np.ndarray) -> None:
        """Teleport the arm to ``q`` (rad) and hold it."""

    def command_arm(self, q: np.ndarray, max_velocity: np.ndarray | None = None) -> None:
        """Position-control the arm towards ``q`` (rad)."""


class FloatingHand(Robot, Protocol):
    """A free Franka Hand carried by a stiff constraint (VGN/GIGA's gripper)."""

    def teleport_tcp(self, T_world_tcp: np.ndarray) -> None:
        """Place the hand so its TCP is at ``T_world_tcp`` (no motion simulated)."""

    def command_tcp(self, T_world_tcp: np.ndarray) -> None:
        """Move the carrying constraint's target so the TCP goes towards ``T_world_tcp``."""

    def home(self) -> None:
        """Teleport the hand back to its home pose above the table."""


def contact_pieces(robot: Robot, index: int) -> list[tuple[object, float, int]]:
    """(robot link id or name, normal force N, convex piece index) of every contact point between the robot
    and scene object ``index``: the optional ``Robot.contact_pieces_with_object`` (the piece is the ``o``
    group of the object's collision mesh the point lies on; ``scene.pieces``), which part judging needs.
    Both built-in backends have it (PyBullet finds the piece from the point, SAPIEN reads PhysX's shape);
    a robot without it raises ConfigError naming them."""
    method = getattr(robot, "contact_pieces_with_object", None)
    if method is None:
        from grasp_bench.errors import ConfigError

        raise ConfigError(f"{type(robot).__name__} does not report which convex piece a contact touches, which "
                          "judging a part grasp needs; run the grounding suites with physics.backend=pybullet "
                          "or physics.backend=sapien")
    return method(index)


def make_world(physics: PhysicsConfig | None = None) -> World:
    """An empty world (the table only) of ``physics.backend``. The simulator is imported here, lazily:
    a missing sapien raises ConfigError naming ``pip install 'grasp-bench[sapien]'``."""
    physics = physics or PhysicsConfig()
    if physics.backend == "sapien":
        from grasp_bench.sim.sapien_world import SapienWorld

        return SapienWorld(physics)
    from grasp_bench.sim.pybullet_world import PyBulletWorld

    return PyBulletWorld(physics)


def make_robot(world: World, description: RobotDescription, mode: str) -> Robot:
    """The robot of executor ``mode`` ("arm": the FR3; "floating": a free hand) in ``world``, of the
    world's own backend."""
    if world.physics.backend == "sapien":
        if mode == "arm":
            from grasp_bench.sim.sapien_robot import SapienRobot

            return SapienRobot(world, description)
        from grasp_bench.sim.sapien_hand import SapienFloatingHand

        return SapienFloatingHand(world, description)
    if mode == "arm":
        from grasp_bench.sim.pybullet_robot import PyBulletRobot

        return PyBulletRobot(world, description)
    from grasp_bench.sim.pybullet_hand import PyBulletFloatingHand

    return PyBulletFloatingHand(world, description)


def populate(world: World, settled, object_set) -> None:
    """Load a SettledScene's objects into ``world`` at their rest poses (scene indices preserved)."""
    for index, name, pose in zip(settled.indices, settled.object_names, settled.poses):
        world.add_object(index, object_set.get(name), pose)
