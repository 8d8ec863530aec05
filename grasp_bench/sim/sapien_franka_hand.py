"""The Franka Hand of a SAPIEN articulation, shared by the FR3 (``sapien_robot``) and the floating hand
(``sapien_hand``): the visual-free URDF both load, link and joint maps, pad friction, the finger drives and
their coupling, and the contact queries. One hand model, so both executor modes grip alike (as
``pybullet_franka_hand`` is for the PyBullet backend).
"""

from __future__ import annotations

import hashlib
import os
import tempfile
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np

from grasp_bench.robot.description import RobotDescription
from grasp_bench.sim.pybullet_franka_hand import FINGER_HOLD_FORCE_N  # the same hand model on both engines
from grasp_bench.sim.sapien_world import (MESH_REST_OFFSET_M, PAD_FRICTION_PHYSX, TABLE_NAME, SapienWorld,
                                          to_matrix)

FINGER_POSITION_GAIN = 0.1
"""Share of the remaining finger travel commanded per step (PyBullet's default position gain, which the
PyBullet hand's finger motors use)."""
FINGER_DAMPING_N_S_PER_M = 1e4
"""Gain of the finger drives' velocity tracking: at the closing speed (0.05 m/s) the drive asks for
500 N, so a blocked finger pushes with the full force cap, as PyBullet's velocity motor does."""
FINGER_COUPLING_STIFFNESS_N_PER_M = 1e5
"""Stiffness of the tendon that keeps the fingers symmetric: 0.2 mm of asymmetry under a 20 N imbalance
(the gear in PyBullet's hand caps its force at 50 N)."""
FINGER_COUPLING_DAMPING_N_S_PER_M = 300.0
"""Damping of that tendon, about critical for the fingers and a gripped object swaying together:
SAPIEN's own mimic tendon is undamped, and left the fingers oscillating 0.1 mm at 60 Hz on a gripped
eraser, the grip force swinging between 11 and 20 N (measured)."""
ROBOT_COLLISION_GROUP = 1 << 30
"""A collision-group bit every robot shape carries (SAPIEN ignores a pair sharing a group-2 bit and the
same group-3 id): the PyBullet robot is loaded without self-collision, and so is this one."""
ROBOT_COLLISION_ID = 0x6B3A


_PHYSICS_URDF_FORMAT = "no-visual-material-mimic/1"
"""What ``physics_urdf`` removes; part of the file's name, so a change never reads an old file."""


def physics_urdf(urdf_path: Path) -> Path:
    """A copy of a URDF without ``<visual>``, ``<material>`` and ``<mimic>`` elements, written next to it:
    SAPIEN's loader would build render shapes from the first two, which a CPU-only machine cannot
    create, and an undamped tendon from the mimic (``load_articulation`` couples the fingers itself)."""
    text = Path(urdf_path).read_text(encoding="utf-8")
    digest = hashlib.sha256(f"{_PHYSICS_URDF_FORMAT}\0{text}".encode()).hexdigest()[:12]
    out = Path(urdf_path).with_name(f"{Path(urdf_path).stem}-physics-{digest}.urdf")
    if out.exists():
        return out
    root = ET.fromstring(text)
    for element in list(root):
        if element.tag == "material":
            root.remove(element)
    for link in root.findall("link"):
        for visual in link.findall("visual"):
            link.remove(visual)
    for joint in root.findall("joint"):
        for mimic in joint.findall("mimic"):
            joint.remove(mimic)
    # Write then rename: a concurrent reader (another worker) never sees half a file.
    fd, tmp = tempfile.mkstemp(dir=out.parent, prefix=f".{out.name}.", suffix=".tmp")
    with os.fdopen(fd, "w", encoding="utf-8") as f:
        f.write(ET.tostring(root, encoding="unicode"))
    os.replace(tmp, out)
    return out


def load_articulation(world: SapienWorld, urdf_path: Path, description: RobotDescription, fix_root: bool):
    """Build a URDF's articulation in ``world``, its two fingers coupled by a fixed tendon (q_right =
    q_left), the Franka Hand's rack; PyBullet's backend uses a gear constraint."""
    loader = world.scene.create_urdf_loader()
    loader.fix_root_link = fix_root
    articulation = loader.load(str(physics_urdf(urdf_path)))
    links = {link.name: link for link in articulation.links}
    hand = links[description.hand_link]
    left, right = (links[n] for n in description.finger_links)
    articulation.create_fixed_tendon([hand, left, right], [0.0, -1.0, 1.0], [0.0, -1.0, 1.0], rest_length=0.0,
                                     stiffness=FINGER_COUPLING_STIFFNESS_N_PER_M,
                                     damping=FINGER_COUPLING_DAMPING_N_S_PER_M)
    return articulation


class SapienFrankaHand:
    """The hand part of a SAPIEN articulation; subclasses load it and call ``_attach_hand``."""

    world: SapienWorld
    description: RobotDescription
    articulation: object

    def _attach_hand(self) -> None:
        """Name maps, pad friction, self-collision off, no gravity on the robot, finger drives."""
        description = self.description
        self.links = {link.name: link for link in self.articulation.links}
        self.joints = {joint.name: joint for joint in self.articulation.active_joints}
        self._joint_index = {joint.name: i for i, joint in enumerate(self.articulation.active_joints)}
        self.finger_joints = [self.joints[n] for n in description.finger_joints]
        self._finger_index = [self._joint_index[n] for n in description.finger_joints]
        self.finger_link_ids = list(description.finger_links)
        self.link_names = set(self.links)
        pad = self.world.material(PAD_FRICTION_PHYSX)
        for name, link in self.links.items():
            mesh = False
            for shape in link.collision_shapes:
                groups = list(shape.collision_groups)
                shape.set_collision_groups([groups[0], groups[1], groups[2] | ROBOT_COLLISION_GROUP, ROBOT_COLLISION_ID])
                if name in self.finger_link_ids:
                    shape.set_physical_material(pad)
                if type(shape).__name__ == "PhysxCollisionShapeConvexMesh":
                    shape.set_rest_offset(MESH_REST_OFFSET_M)  # Bullet's hull margin (sapien_world)
                    mesh = True
            # The FR3's controller compensates gravity and VGN's constraint carries the hand: neither
            # sags. Gravity on the fingers would only add 0.3 N to the 20 N drives.
            link.set_disable_gravity(True)
            self.world.register_body(name, MESH_REST_OFFSET_M if mesh else 0.0)
        self.world.robot_links |= self.link_names
        for joint in self.articulation.active_joints:
            joint.set_friction(0.0)  # PhysX's default joint friction (0.05); PyBullet's motors have none
        # The finger drives are PyBullet's position motor: a velocity target of POSITION_GAIN x the error
        # per step, capped at the closing speed, tracked with at most the force cap. PhysX's own joint
        # speed limit is not used: it clips the drive inside the solver's sub-steps, and a finger pushing
        # an object at a 20 N cap then delivers 5 N (measured; docs/backends.md).
        self._finger_command = (2 * description.finger_max_m, FINGER_HOLD_FORCE_N, 0.1)
        self.world.before_step.append(self._servo_fingers)

    # -- state -------------------------------------------------------------------------------------
    def link_pose(self, name: str) -> np.ndarray:
        """World pose (4 x 4) of a link frame."""
        return to_matrix(self.links[name].entity_pose)

    def link_poses(self) -> dict[str, np.ndarray]:
        """World pose (4 x 4) of every URDF link frame, by link name (recordings only)."""
        return {name: self.link_pose(name) for name in self.links}

    def tcp_pose(self) -> np.ndarray:
        """World pose of the TCP (z = approach, y = finger motion)."""
        return self.link_pose(self.description.tcp_link)

    def finger_width(self) -> float:
        """Current opening between the pads (m): the sum of the two finger joints."""
        q = self.articulation.qpos
        return float(q[self._finger_index[0]] + q[self._finger_index[1]])

    # -- fingers -----------------------------------------------------------------------------------
    def _set_joint_positions(self, indices: list[int], values) -> None:
        q = np.array(self.articulation.qpos, dtype=np.float32)
        v = np.array(self.articulation.qvel, dtype=np.float32)
        q[indices] = values
        v[indices] = 0.0
        self.articulation.set_qpos(q)
        self.articulation.set_qvel(v)

    def reset_fingers(self, width_m: float) -> None:
        """Teleport the fingers to an opening of ``width_m`` and hold it (between attempts only)."""
        self._set_joint_positions(self._finger_index, [0.5 * float(width_m)] * 2)
        self.command_fingers(width_m, force_n=FINGER_HOLD_FORCE_N)

    def command_fingers(self, width_m: float, force_n: float, max_speed_mps: float = 0.1) -> None:
        """Drive each finger towards ``width_m / 2`` with at most ``force_n`` per finger and at most
        ``max_speed_mps / 2`` per finger (0.1 m/s of opening: the Franka Hand's speed limit)."""
        self._finger_command = (float(width_m), float(force_n), float(max_speed_mps))
        for joint in self.finger_joints:
            joint.set_drive_properties(0.0, FINGER_DAMPING_N_S_PER_M, float(force_n))
        self._servo_fingers()

    def _servo_fingers(self) -> None:
        """Before every step: each finger's velocity target from its remaining travel."""
        width, _, speed = self._finger_command
        q = self.articulation.qpos
        gain = FINGER_POSITION_GAIN / self.world.physics.time_step_s
        for joint, index in zip(self.finger_joints, self._finger_index):
            v = gain * (0.5 * width - float(q[index]))
            joint.set_drive_velocity_target(max(-0.5 * speed, min(0.5 * speed, v)))

    # -- contacts ----------------------------------------------------------------------------------
    def contacts_with_table(self) -> list[tuple[str, float]]:
        """(link name, normal force N) of every touching point between the robot and the table."""
        return self.world.contacts_between(self.link_names, TABLE_NAME)

    def contacts_with_object(self, index: int) -> list[tuple[str, float]]:
        """(link name, normal force N) of every touching point between the robot and object ``index``."""
        return self.world.contacts_between(self.link_names, self.world.object_name(index))

    def contact_pieces_with_object(self, index: int) -> list[tuple[str, float, int]]:
        """(link name, normal force N, convex piece) of every touching point with scene object ``index``;
        the piece is the index of the ``o`` group of its collision mesh that the point is on. PhysX
        reports it (each group is its own shape, ``SapienWorld.add_object``), so it needs no look-up;
        tests/test_part_judging.py checks that it agrees with ``scene.pieces``' look-up from the
        point, which the PyBullet hand uses."""
        touches = self.world.contact_pieces_between(self.link_names, index)
        return [(link, force, piece) for link, force, piece, _ in touches]
