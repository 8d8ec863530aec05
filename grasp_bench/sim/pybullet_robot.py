"""The FR3 + Franka Hand as a PyBullet body: joint maps, the finger gear, and low-level drives.

Motion planning and grasp judging live in ``grasp_bench.robot.executor``; this class only moves joints
and reports link poses and contacts.
"""

from __future__ import annotations

import numpy as np
import pybullet

from grasp_bench.robot.description import RobotDescription
from grasp_bench.sim.pybullet_world import PyBulletWorld, matrix_to_pose, pose_to_matrix

FINGER_FRICTION = 1.0
"""Lateral friction of the rubber pads (robot_sim.md §3.3: 1.0; the Gazebo FR3 uses 1.13)."""
FINGER_SPINNING_FRICTION = 0.1
"""Torsional friction at the pads: holds long objects gripped off their centre (robot_sim.md §3.2)."""
ARM_POSITION_GAIN = 0.3
ARM_VELOCITY_GAIN = 1.0


class PyBulletRobot:
    """A fixed-base FR3 loaded into a PyBulletWorld."""

    def __init__(self, world: PyBulletWorld, description: RobotDescription, T_world_base: np.ndarray | None = None):
        self.world = world
        self.description = description
        c = world.client
        base = np.eye(4) if T_world_base is None else np.asarray(T_world_base, dtype=float)
        position, quaternion = matrix_to_pose(base)
        self.T_world_base = base
        self.body_id = c.loadURDF(
            str(description.urdf_path),
            position,
            quaternion,
            useFixedBase=True,
            flags=pybullet.URDF_USE_INERTIA_FROM_FILE,
        )
        joints: dict[str, int] = {}
        links: dict[str, int] = {description.base_link: -1}
        for j in range(c.getNumJoints(self.body_id)):
            info = c.getJointInfo(self.body_id, j)
            joints[info[1].decode()] = j
            links[info[12].decode()] = j
        self.link_index = links
        self.arm_joint_ids = [joints[n] for n in description.arm_joints]
        self.finger_joint_ids = [joints[n] for n in description.finger_joints]
        self.tcp_link_id = links[description.tcp_link]
        self.finger_link_ids = [links[n] for n in description.finger_links]
        self.hand_link_ids = {links[description.hand_link], self.tcp_link_id, *self.finger_link_ids}
        for link in self.finger_link_ids:
            c.changeDynamics(
                self.body_id, link, lateralFriction=FINGER_FRICTION, spinningFriction=FINGER_SPINNING_FRICTION
            )
        # The two finger forces cancel, so nothing centres the fingers on their own; a gear constraint
        # couples them as the real hand's rack does (bullet3 #2101; pybullet's panda_sim_grasp.py).
        gear = c.createConstraint(
            self.body_id,
            self.finger_joint_ids[0],
            self.body_id,
            self.finger_joint_ids[1],
            jointType=pybullet.JOINT_GEAR,
            jointAxis=[1, 0, 0],
            parentFramePosition=[0, 0, 0],
            childFramePosition=[0, 0, 0],
        )
        c.changeConstraint(gear, gearRatio=-1, erp=0.1, maxForce=50)
        self.reset_arm(np.asarray(description.ready_q))
        self.reset_fingers(2 * description.finger_max_m)

    # -- state -------------------------------------------------------------------------------------
    def arm_q(self) -> np.ndarray:
        states = self.world.client.getJointStates(self.body_id, self.arm_joint_ids)
        return np.array([s[0] for s in states])

    def finger_width(self) -> float:
        """Current opening between the pads (m): the sum of the two finger joints."""
        states = self.world.client.getJointStates(self.body_id, self.finger_joint_ids)
        return float(states[0][0] + states[1][0])

    def link_pose(self, link_id: int) -> np.ndarray:
        state = self.world.client.getLinkState(self.body_id, link_id, computeForwardKinematics=True)
        return pose_to_matrix(state[4], state[5])

    def tcp_pose(self) -> np.ndarray:
        """World pose of the TCP (z = approach, y = finger motion)."""
        return self.link_pose(self.tcp_link_id)

    # -- teleports (between attempts, never while holding anything) ---------------------------------
    def reset_arm(self, q: np.ndarray) -> None:
        c = self.world.client
        for jid, value in zip(self.arm_joint_ids, q):
            c.resetJointState(self.body_id, jid, float(value), 0.0)
        self.command_arm(q)

    def reset_fingers(self, width_m: float) -> None:
        c = self.world.client
        half = 0.5 * float(width_m)
        for jid in self.finger_joint_ids:
            c.resetJointState(self.body_id, jid, half, 0.0)
        self.command_fingers(width_m, force_n=20.0)

    # -- drives ------------------------------------------------------------------------------------
    def command_arm(self, q: np.ndarray, max_velocity: np.ndarray | None = None) -> None:
        """Position-control the arm joints to ``q`` (rad) with the URDF efforts as force limits."""
        limits = self.description.arm_limits
        c = self.world.client
        for i, (jid, value) in enumerate(zip(self.arm_joint_ids, q)):
            kwargs = {}
            if max_velocity is not None:
                kwargs["maxVelocity"] = float(max_velocity[i])
            c.setJointMotorControl2(
                self.body_id,
                jid,
                pybullet.POSITION_CONTROL,
                targetPosition=float(value),
                force=limits.effort[i],
                positionGain=ARM_POSITION_GAIN,
                velocityGain=ARM_VELOCITY_GAIN,
                **kwargs,
            )

    def command_fingers(self, width_m: float, force_n: float, max_speed_mps: float = 0.1) -> None:
        """Drive each finger towards ``width_m / 2`` with at most ``force_n`` per finger.

        0.1 m/s is the Franka Hand's closing speed limit (frankx, franka_ros examples)."""
        c = self.world.client
        for jid in self.finger_joint_ids:
            c.setJointMotorControl2(
                self.body_id,
                jid,
                pybullet.POSITION_CONTROL,
                targetPosition=0.5 * float(width_m),
                force=float(force_n),
                maxVelocity=0.5 * max_speed_mps,
            )

    # -- contacts ----------------------------------------------------------------------------------
    def contacts_with(self, body_id: int) -> list[tuple[int, float]]:
        """(robot link id, normal force N) for every contact point between the robot and ``body_id``."""
        return [
            (cp[3], float(cp[9])) for cp in self.world.client.getContactPoints(bodyA=self.body_id, bodyB=body_id)
        ]
