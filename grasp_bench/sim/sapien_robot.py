"""The FR3 + Franka Hand as a SAPIEN articulation (the ``sim.backend.Arm`` protocol): joint drives on the
shared hand model (``sapien_franka_hand``). Motion planning and grasp judging live in
``grasp_bench.robot.executor``, as for the PyBullet robot.
"""

from __future__ import annotations

import numpy as np

from grasp_bench.robot.description import RobotDescription
from grasp_bench.sim.sapien_franka_hand import SapienFrankaHand, load_articulation
from grasp_bench.sim.sapien_world import SapienWorld, to_pose

ARM_STIFFNESS_NM_PER_RAD = 1e5
"""Arm joint drive stiffness. PhysX drives are implicit, so a stiff drive is stable at 240 Hz; with the
URDF efforts (87 / 12 N m) as force limits it stands in for PyBullet's position motor, a velocity
constraint that removes 30 % of the position error per step (``pybullet_robot.ARM_POSITION_GAIN``)."""
ARM_DAMPING_NMS_PER_RAD = 1.15e3
"""Arm joint drive damping, set so the TCP follows an approach line as PyBullet's arm does (position
gain 0.3 at 240 Hz: each step removes 30 % of the error): within 0.05 mm of it all along the approach
of parity trial 80 (measured; at 1.4e3, the continuous-time estimate dt / 0.3, it trailed by 0.6 mm)."""


class SapienRobot(SapienFrankaHand):
    """A fixed-base FR3 in a SapienWorld; its hand is the shared ``SapienFrankaHand``."""

    def __init__(self, world: SapienWorld, description: RobotDescription, T_world_base: np.ndarray | None = None):
        self.world = world
        self.description = description
        self.T_world_base = np.eye(4) if T_world_base is None else np.asarray(T_world_base, dtype=float)
        self.articulation = load_articulation(world, description.urdf_path, description, fix_root=True)
        self.articulation.set_root_pose(to_pose(world.sapien, self.T_world_base))
        self._attach_hand()
        self.arm_joints = [self.joints[n] for n in description.arm_joints]
        self._arm_index = [self._joint_index[n] for n in description.arm_joints]
        for joint, effort in zip(self.arm_joints, description.arm_limits.effort):
            joint.set_drive_properties(ARM_STIFFNESS_NM_PER_RAD, ARM_DAMPING_NMS_PER_RAD, float(effort))
        self.reset_arm(np.asarray(description.ready_q))
        self.reset_fingers(2 * description.finger_max_m)

    def arm_q(self) -> np.ndarray:
        """The 7 arm joint positions (rad)."""
        return np.asarray(self.articulation.qpos, dtype=np.float64)[self._arm_index]

    def reset_arm(self, q: np.ndarray) -> None:
        """Teleport the arm to ``q`` (rad) and hold it there."""
        self._set_joint_positions(self._arm_index, np.asarray(q, dtype=np.float32))
        self.command_arm(q)

    def command_arm(self, q: np.ndarray, max_velocity: np.ndarray | None = None) -> None:
        """Drive the arm joints towards ``q`` (rad), with the URDF efforts as force limits."""
        for i, (joint, value) in enumerate(zip(self.arm_joints, q)):
            joint.set_drive_target(float(value))
            if max_velocity is not None:
                joint.set_max_velocity(float(max_velocity[i]))
