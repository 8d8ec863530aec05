"""The FR3 + Franka Hand as a PyBullet body: the arm's joints and drives on the shared hand model.

Motion planning and grasp judging live in ``grasp_bench.robot.executor``; this class only moves joints
and reports link poses and contacts.
"""

from __future__ import annotations

import numpy as np
import pybullet

from grasp_bench.robot.description import RobotDescription
from grasp_bench.sim.pybullet_franka_hand import PyBulletFrankaHand
from grasp_bench.sim.pybullet_world import PyBulletWorld, matrix_to_pose

ARM_POSITION_GAIN = 0.3
ARM_VELOCITY_GAIN = 1.0


class PyBulletRobot(PyBulletFrankaHand):
    """A fixed-base FR3 loaded into a PyBulletWorld (the ``sim.backend.Arm`` protocol); its hand is
    the shared ``PyBulletFrankaHand``."""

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
        joints, links = self._attach_hand(description.base_link)
        self.link_index = links
        self.arm_joint_ids = [joints[n] for n in description.arm_joints]
        self._arm_forces = [float(f) for f in description.arm_limits.effort]
        self._arm_position_gains = [ARM_POSITION_GAIN] * len(self.arm_joint_ids)
        self._arm_velocity_gains = [ARM_VELOCITY_GAIN] * len(self.arm_joint_ids)
        self.hand_link_ids = {links[description.hand_link], self.tcp_link_id, *self.finger_link_ids}
        self.reset_arm(np.asarray(description.ready_q))
        self.reset_fingers(2 * description.finger_max_m)

    # -- state -------------------------------------------------------------------------------------
    def arm_q(self) -> np.ndarray:
        """The 7 arm joint positions (rad)."""
        states = self.world.client.getJointStates(self.body_id, self.arm_joint_ids)
        return np.array([s[0] for s in states])

    # -- teleports (between attempts, never while holding anything) ---------------------------------
    def reset_arm(self, q: np.ndarray) -> None:
        """Teleport the arm to ``q`` (rad) and hold it there."""
        c = self.world.client
        for jid, value in zip(self.arm_joint_ids, q):
            c.resetJointState(self.body_id, jid, float(value), 0.0)
        self.command_arm(q)

    # -- drives ------------------------------------------------------------------------------------
    def command_arm(self, q: np.ndarray, max_velocity: np.ndarray | None = None) -> None:
        """Position-control the arm joints to ``q`` (rad) with the URDF efforts as force limits."""
        limits = self.description.arm_limits
        c = self.world.client
        if max_velocity is None:
            # One call for the seven drives, every step of a motion; the motors get the same settings
            # as seven setJointMotorControl2 calls (target velocity 0, the same gains and forces).
            c.setJointMotorControlArray(
                self.body_id, self.arm_joint_ids, pybullet.POSITION_CONTROL,
                targetPositions=np.asarray(q, dtype=float).tolist(), forces=self._arm_forces,
                positionGains=self._arm_position_gains, velocityGains=self._arm_velocity_gains)
            return
        for i, (jid, value) in enumerate(zip(self.arm_joint_ids, q)):  # per-joint speed caps: no array form
            c.setJointMotorControl2(
                self.body_id,
                jid,
                pybullet.POSITION_CONTROL,
                targetPosition=float(value),
                force=limits.effort[i],
                positionGain=ARM_POSITION_GAIN,
                velocityGain=ARM_VELOCITY_GAIN,
                maxVelocity=float(max_velocity[i]),
            )
