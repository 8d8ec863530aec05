"""A free-floating Franka Hand (no arm), moved by a stiff constraint: the VGN/GIGA benchmark's gripper.

The hand is the FR3 description's own hand subtree (``fr3_hand``, fingers, TCP), so pads, masses and
contacts are the arm mode's, and its fingers are the same ``PyBulletFrankaHand`` model as the arm's.
"""

from __future__ import annotations

import hashlib
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pybullet

from grasp_bench.robot.description import RobotDescription
from grasp_bench.sim.pybullet_franka_hand import PyBulletFrankaHand
from grasp_bench.sim.pybullet_world import PyBulletWorld, matrix_to_pose, pose_to_matrix

HAND_CONSTRAINT_FORCE_N = 300.0
"""Force of the constraint that carries the hand (VGN's Gripper uses 300 N)."""


def hand_urdf(description: RobotDescription) -> Path:
    """A URDF of the hand subtree of ``description`` (root ``hand_link``), written next to its URDF."""
    text = description.urdf_path.read_text(encoding="utf-8")
    out = description.urdf_path.with_name(
        f"franka_hand-{hashlib.sha256(text.encode()).hexdigest()[:16]}.urdf"
    )
    if out.exists():
        return out
    root = ET.fromstring(text)
    keep = {description.hand_link}
    changed = True
    while changed:
        changed = False
        for joint in root.findall("joint"):
            if joint.find("parent").get("link") in keep and joint.find("child").get("link") not in keep:
                keep.add(joint.find("child").get("link"))
                changed = True
    for element in list(root):
        if element.tag == "link" and element.get("name") not in keep:
            root.remove(element)
        elif element.tag == "joint" and element.find("child").get("link") not in keep:
            root.remove(element)
        elif element.tag == "joint" and element.find("parent").get("link") not in keep:
            root.remove(element)
    root.set("name", "franka_hand")
    tmp = out.with_suffix(".tmp")
    tmp.write_text(ET.tostring(root, encoding="unicode"), encoding="utf-8")
    tmp.replace(out)
    return out


class PyBulletFloatingHand(PyBulletFrankaHand):
    """The Franka Hand alone, held by a fixed constraint whose target the executor moves (the
    ``sim.backend.FloatingHand`` protocol)."""

    def __init__(self, world: PyBulletWorld, description: RobotDescription, T_world_home: np.ndarray | None = None):
        self.world = world
        self.description = description
        c = world.client
        if T_world_home is None:
            T_world_home = np.eye(4)
            T_world_home[:3, :3] = np.diag([1.0, -1.0, -1.0])  # pointing down
            T_world_home[:3, 3] = (0.5, 0.0, 0.5)
        self.T_world_home = T_world_home
        position, quaternion = matrix_to_pose(T_world_home)
        self.body_id = c.loadURDF(str(hand_urdf(description)), position, quaternion,
                                  flags=pybullet.URDF_USE_INERTIA_FROM_FILE)
        self._attach_hand(description.hand_link)
        self._T_link_inertial_cached = self._T_link_inertial()
        self._quaternion_of: tuple[bytes, list] | None = None
        position, quaternion = matrix_to_pose(T_world_home @ self._T_link_inertial())
        self.constraint = c.createConstraint(self.body_id, -1, -1, -1, pybullet.JOINT_FIXED, [0, 0, 0],
                                             [0, 0, 0], position, childFrameOrientation=quaternion)
        c.changeConstraint(self.constraint, maxForce=HAND_CONSTRAINT_FORCE_N)
        # The hand frame -> TCP offset, read from the loaded model rather than repeated here.
        self.T_hand_tcp = np.linalg.inv(self._hand_pose()) @ self.link_pose(self.tcp_link_id)
        self._T_tcp_hand = np.linalg.inv(self.T_hand_tcp)
        self.reset_fingers(2 * description.finger_max_m)

    def _T_link_inertial(self) -> np.ndarray:
        info = self.world.client.getDynamicsInfo(self.body_id, -1)
        return pose_to_matrix(info[3], info[4])

    def _hand_pose(self) -> np.ndarray:
        position, quaternion = self.world.client.getBasePositionAndOrientation(self.body_id)
        return pose_to_matrix(position, quaternion) @ np.linalg.inv(self._T_link_inertial())

    def _hand_target(self, T_world_tcp: np.ndarray) -> tuple[list, list]:
        # The constraint pins the base's inertial frame (PyBullet's base frame), not the link frame.
        # The same products as ever, in the same order (bit-identical targets); along a straight line
        # the orientation is constant, so its quaternion (a scipy call, 20x the constraint update) is
        # computed once per orientation.
        T = T_world_tcp @ self._T_tcp_hand @ self._T_link_inertial_cached
        key = T[:3, :3].tobytes()
        if self._quaternion_of is None or self._quaternion_of[0] != key:
            self._quaternion_of = (key, matrix_to_pose(T)[1])
        return list(map(float, T[:3, 3])), list(self._quaternion_of[1])

    def teleport_tcp(self, T_world_tcp: np.ndarray) -> None:
        """Place the hand so its TCP is at ``T_world_tcp`` (no motion simulated)."""
        c = self.world.client
        position, quaternion = self._hand_target(T_world_tcp)
        c.resetBasePositionAndOrientation(self.body_id, position, quaternion)
        c.resetBaseVelocity(self.body_id, [0, 0, 0], [0, 0, 0])
        self.command_tcp(T_world_tcp)

    def command_tcp(self, T_world_tcp: np.ndarray) -> None:
        position, quaternion = self._hand_target(T_world_tcp)
        self.world.client.changeConstraint(self.constraint, position, quaternion, maxForce=HAND_CONSTRAINT_FORCE_N)

    def home(self) -> None:
        self.teleport_tcp(self.T_world_home @ self.T_hand_tcp)
