"""A free-floating Franka Hand (no arm) carried by a stiff 6-DoF drive: the VGN/GIGA gripper on SAPIEN.

The hand is the FR3 description's own hand subtree (the file ``pybullet_hand.hand_urdf`` writes), so pads,
masses and contacts are the arm mode's, and the fingers are the same ``SapienFrankaHand`` model.
"""

from __future__ import annotations

import numpy as np

from grasp_bench.robot.description import RobotDescription
from grasp_bench.sim.pybullet_hand import HAND_CONSTRAINT_FORCE_N, hand_urdf
from grasp_bench.sim.sapien_franka_hand import SapienFrankaHand, load_articulation
from grasp_bench.sim.sapien_world import SapienWorld, to_pose

HAND_STIFFNESS_N_PER_M = 1e5
"""Linear stiffness of the carrying drive: 3 mm of give at the 300 N cap (PyBullet's constraint is rigid
up to its cap, ``pybullet_hand.HAND_CONSTRAINT_FORCE_N``, which this drive shares)."""
HAND_DAMPING_N_S_PER_M = 1800.0
"""Linear damping of the carrying drive (overdamped): the hand follows a line at 0.25 m/s 4.2 mm behind
its target, as PyBullet's constraint does (its error reduction 0.2 per step leaves v dt 0.8 / 0.2 =
4.17 mm, measured on both). At 500 (critical) the SAPIEN hand ran 3.4 mm ahead of PyBullet's, and the
executor, which watches for collisions only until the line's end, then saw fingertip contacts that
PyBullet's hand made 0.1 s later, unwatched: 9 of 90 floating grasps differed by that alone."""
HAND_ANGULAR_STIFFNESS_NM_PER_RAD = 1e3
"""Angular stiffness of the carrying drive: 3 mrad under a 3 N m torque (30 N at a fingertip)."""
HAND_ANGULAR_DAMPING_NMS_PER_RAD = 2.0


class SapienFloatingHand(SapienFrankaHand):
    """The Franka Hand alone, held by a drive whose target the executor moves (the
    ``sim.backend.FloatingHand`` protocol)."""

    def __init__(self, world: SapienWorld, description: RobotDescription, T_world_home: np.ndarray | None = None):
        self.world = world
        self.description = description
        if T_world_home is None:
            T_world_home = np.eye(4)
            T_world_home[:3, :3] = np.diag([1.0, -1.0, -1.0])  # pointing down
            T_world_home[:3, 3] = (0.5, 0.0, 0.5)
        self.T_world_home = T_world_home
        self.articulation = load_articulation(world, hand_urdf(description), description, fix_root=False)
        self._attach_hand()
        physx = world.sapien.physx
        root = self.articulation.root
        self.drive = physx.PhysxDriveComponent(root)
        root.entity.add_component(self.drive)
        for axis in ("x", "y", "z"):
            getattr(self.drive, f"set_drive_property_{axis}")(HAND_STIFFNESS_N_PER_M, HAND_DAMPING_N_S_PER_M,
                                                              HAND_CONSTRAINT_FORCE_N)
        self.drive.set_drive_property_slerp(HAND_ANGULAR_STIFFNESS_NM_PER_RAD, HAND_ANGULAR_DAMPING_NMS_PER_RAD,
                                            HAND_CONSTRAINT_FORCE_N)
        # The hand frame -> TCP offset: the URDF's fixed TCP joint (PhysX computes link poses only
        # inside a step, so the loaded model cannot be asked before one).
        self.T_hand_tcp = np.eye(4)
        self.T_hand_tcp[2, 3] = description.tcp_offset_m
        self._T_tcp_hand = np.linalg.inv(self.T_hand_tcp)
        self.teleport_tcp(T_world_home @ self.T_hand_tcp)
        self.reset_fingers(2 * description.finger_max_m)

    def teleport_tcp(self, T_world_tcp: np.ndarray) -> None:
        """Place the hand so its TCP is at ``T_world_tcp`` (no motion simulated)."""
        pose = to_pose(self.world.sapien, T_world_tcp @ self._T_tcp_hand)
        self.articulation.set_root_pose(pose)
        self.articulation.set_root_linear_velocity([0.0, 0.0, 0.0])
        self.articulation.set_root_angular_velocity([0.0, 0.0, 0.0])
        self.drive.set_drive_target(pose)

    def command_tcp(self, T_world_tcp: np.ndarray) -> None:
        self.drive.set_drive_target(to_pose(self.world.sapien, T_world_tcp @ self._T_tcp_hand))

    def home(self) -> None:
        self.teleport_tcp(self.T_world_home @ self.T_hand_tcp)
