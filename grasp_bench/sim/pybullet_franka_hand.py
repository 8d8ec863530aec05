"""The Franka Hand of a loaded PyBullet body, shared by the FR3 (``pybullet_robot``) and the floating hand
(``pybullet_hand``): joint and link maps, pad friction, the finger gear, finger drives and contact queries.

One model of the hand, so the arm mode and the floating mode grip with the same pads and forces.
"""

from __future__ import annotations

import numpy as np
import pybullet

from grasp_bench.robot.description import RobotDescription
from grasp_bench.sim.pybullet_world import PyBulletWorld, pose_to_matrix

FINGER_FRICTION = 1.0
"""Lateral friction of the rubber pads (robot_sim.md §3.3: 1.0; the Gazebo FR3 uses 1.13)."""
FINGER_SPINNING_FRICTION = 0.1
"""Torsional friction at the pads: holds long objects gripped off their centre (robot_sim.md §3.2)."""
FINGER_HOLD_FORCE_N = 20.0
"""Force cap of the finger drives that hold a teleported opening (the open hand between attempts, and
at load, before any executor exists). Equal to the default ``executor.grip_force_n`` but a separate
setting: a grip force set by the user applies to the close only, as it always has."""
GEAR_ERP = 0.1
GEAR_MAX_FORCE_N = 50.0
"""Error reduction and force of the finger gear (pybullet's panda_sim_grasp.py uses the same)."""


class PyBulletFrankaHand:
    """The hand part of a PyBullet body; subclasses load the body and call ``_attach_hand``."""

    world: PyBulletWorld
    description: RobotDescription
    body_id: int

    def _attach_hand(self, root_link: str) -> tuple[dict[str, int], dict[str, int]]:
        """Map joint and link names to PyBullet indices (``root_link`` is the base, -1), give the pads
        their friction and couple the fingers; returns (joints, links) by name."""
        c = self.world.client
        joints: dict[str, int] = {}
        links: dict[str, int] = {root_link: -1}
        for j in range(c.getNumJoints(self.body_id)):
            info = c.getJointInfo(self.body_id, j)
            joints[info[1].decode()] = j
            links[info[12].decode()] = j
        description = self.description
        self.finger_joint_ids = [joints[n] for n in description.finger_joints]
        self.finger_link_ids = [links[n] for n in description.finger_links]
        self.tcp_link_id = links[description.tcp_link]
        self._link_ids = dict(links)
        for link in self.finger_link_ids:
            c.changeDynamics(self.body_id, link, lateralFriction=FINGER_FRICTION,
                             spinningFriction=FINGER_SPINNING_FRICTION)
        # The two finger forces cancel, so nothing centres the fingers on their own; a gear constraint
        # couples them as the real hand's rack does (bullet3 #2101; pybullet's panda_sim_grasp.py).
        gear = c.createConstraint(self.body_id, self.finger_joint_ids[0], self.body_id, self.finger_joint_ids[1],
                                  jointType=pybullet.JOINT_GEAR, jointAxis=[1, 0, 0],
                                  parentFramePosition=[0, 0, 0], childFramePosition=[0, 0, 0])
        c.changeConstraint(gear, gearRatio=-1, erp=GEAR_ERP, maxForce=GEAR_MAX_FORCE_N)
        return joints, links

    # -- state -------------------------------------------------------------------------------------
    def link_pose(self, link_id: int) -> np.ndarray:
        """World pose (4 x 4) of a link frame of the body."""
        state = self.world.client.getLinkState(self.body_id, link_id, computeForwardKinematics=True)
        return pose_to_matrix(state[4], state[5])

    def link_poses(self) -> dict[str, np.ndarray]:
        """World pose (4 x 4) of every URDF link frame of the body, by link name (read-only: for
        recordings and the viewer camera). The base link's frame is its inertial frame (what PyBullet
        reports) moved back by the URDF's inertial offset."""
        c = self.world.client
        poses = {}
        for name, link in self._link_ids.items():
            if link == -1:
                position, quaternion = c.getBasePositionAndOrientation(self.body_id)
                info = c.getDynamicsInfo(self.body_id, -1)
                poses[name] = pose_to_matrix(position, quaternion) @ np.linalg.inv(pose_to_matrix(info[3], info[4]))
            else:
                poses[name] = self.link_pose(link)
        return poses

    def tcp_pose(self) -> np.ndarray:
        """World pose of the TCP (z = approach, y = finger motion)."""
        return self.link_pose(self.tcp_link_id)

    def finger_width(self) -> float:
        """Current opening between the pads (m): the sum of the two finger joints."""
        states = self.world.client.getJointStates(self.body_id, self.finger_joint_ids)
        return float(states[0][0] + states[1][0])

    # -- fingers -----------------------------------------------------------------------------------
    def reset_fingers(self, width_m: float) -> None:
        """Teleport the fingers to an opening of ``width_m`` and hold it (between attempts only)."""
        for jid in self.finger_joint_ids:
            self.world.client.resetJointState(self.body_id, jid, 0.5 * float(width_m), 0.0)
        self.command_fingers(width_m, force_n=FINGER_HOLD_FORCE_N)

    def command_fingers(self, width_m: float, force_n: float, max_speed_mps: float = 0.1) -> None:
        """Drive each finger towards ``width_m / 2`` with at most ``force_n`` per finger.

        0.1 m/s is the Franka Hand's closing speed limit (frankx, franka_ros examples)."""
        for jid in self.finger_joint_ids:
            self.world.client.setJointMotorControl2(
                self.body_id, jid, pybullet.POSITION_CONTROL, targetPosition=0.5 * float(width_m),
                force=float(force_n), maxVelocity=0.5 * max_speed_mps)

    # -- contacts ----------------------------------------------------------------------------------
    def contacts_with(self, body_id: int) -> list[tuple[int, float]]:
        """(robot link id, normal force N) for every contact point between the robot and ``body_id``."""
        return [(cp[3], float(cp[9])) for cp in self.world.client.getContactPoints(bodyA=self.body_id, bodyB=body_id)]

    def contacts_with_table(self) -> list[tuple[int, float]]:
        """``contacts_with`` the table."""
        return self.contacts_with(self.world.table_id)

    def contacts_with_object(self, index: int) -> list[tuple[int, float]]:
        """``contacts_with`` scene object ``index``."""
        return self.contacts_with(self.world.object_body(index))

    def contact_pieces_with_object(self, index: int) -> list[tuple[int, float, int]]:
        """(robot link id, normal force N, convex piece) of every contact point with scene object ``index``;
        the piece is the index of the ``o`` group of its collision mesh that the point lies on
        (``scene.pieces``: PyBullet reports no child-shape index for a compound, so it is found from
        the contact point in the body frame)."""
        from grasp_bench.scene.pieces import load_convex_pieces

        spec = self.world.object_spec(index)
        if not hasattr(self, "_pieces"):
            self._pieces: dict = {}  # collision mesh path -> ConvexPieces, read once per object kind
        if spec.collision_mesh not in self._pieces:
            self._pieces[spec.collision_mesh] = load_convex_pieces(spec.collision_mesh)
        points = self.world.client.getContactPoints(bodyA=self.body_id, bodyB=self.world.object_body(index))
        if not points:
            return []
        T_body_world = np.linalg.inv(self.world.object_pose(index))
        on_object = np.array([cp[6] for cp in points], float) @ T_body_world[:3, :3].T + T_body_world[:3, 3]
        pieces = self._pieces[spec.collision_mesh].piece_of(on_object)
        return [(cp[3], float(cp[9]), int(piece)) for cp, piece in zip(points, pieces)]
