"""The PyBullet backend's ``World`` (``sim.backend``): one private physics client holding a table and objects.

The world knows neither policies nor the protocol. It loads bodies, steps physics and answers
questions about poses and contacts; the executor drives the robot through it.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
import pybullet
import trimesh
from pybullet_utils.bullet_client import BulletClient

from grasp_bench.sensors.materials import ir_material_of
from grasp_bench.sensors.raycast import MeshInstance
from grasp_bench.sim.backend import populate  # noqa: F401  (its old home; simgraspnet/scenes.py imports it here)
from grasp_bench.sim.config import PhysicsConfig

if TYPE_CHECKING:
    from grasp_bench.scene.object_set import ObjectSpec

# The table: a static slab whose top face is the world plane z = 0. The FR3 base sits at the
# world origin beside its near edge, as on the paper's set-up.
TABLE_CENTER_XY = (0.55, 0.0)
TABLE_HALF_EXTENTS = (0.40, 0.50, 0.025)
TABLE_RGB = (170, 150, 120)
TABLE_SEGMENT_ID = 0
TABLE_IR_MATERIAL = "matte"  # a painted or wooden table top: diffuse in the near IR


def pose_to_matrix(position, quaternion_xyzw) -> np.ndarray:
    """4 x 4 pose from a position (m) and a PyBullet quaternion (x, y, z, w)."""
    T = np.eye(4)
    T[:3, :3] = np.asarray(pybullet.getMatrixFromQuaternion(quaternion_xyzw)).reshape(3, 3)
    T[:3, 3] = position
    return T


def matrix_to_pose(T: np.ndarray) -> tuple[list[float], list[float]]:
    """Position (m) and quaternion (x, y, z, w) from a 4 x 4 pose."""
    from scipy.spatial.transform import Rotation

    return list(map(float, T[:3, 3])), list(map(float, Rotation.from_matrix(T[:3, :3]).as_quat()))


@dataclass
class _LoadedObject:
    index: int
    spec: ObjectSpec
    body_id: int
    T_inertial_link: np.ndarray  # maps link-frame points into the inertial frame PyBullet reports


class PyBulletWorld:
    """A table with objects in a private PyBullet DIRECT client (no GUI, no global client state)."""

    def __init__(self, physics: PhysicsConfig | None = None):
        self.physics = physics or PhysicsConfig()
        self.client = BulletClient(connection_mode=pybullet.DIRECT)
        self._objects: dict[int, _LoadedObject] = {}
        self._meshes: dict[str, trimesh.Trimesh] = {}
        self._ir_materials: dict[str, str] = {}  # URDF path -> IR class, read once per object
        self._configure()
        self.table_id = self._add_table()

    # -- set-up ------------------------------------------------------------------------------------
    def _configure(self) -> None:
        c = self.client
        c.setGravity(0.0, 0.0, -self.physics.gravity_mps2)
        c.setPhysicsEngineParameter(
            fixedTimeStep=self.physics.time_step_s,
            numSolverIterations=self.physics.solver_iterations,
            deterministicOverlappingPairs=1,
        )

    def _add_table(self) -> int:
        c = self.client
        shape = c.createCollisionShape(pybullet.GEOM_BOX, halfExtents=TABLE_HALF_EXTENTS)
        visual = c.createVisualShape(
            pybullet.GEOM_BOX, halfExtents=TABLE_HALF_EXTENTS, rgbaColor=[v / 255 for v in TABLE_RGB] + [1]
        )
        body = c.createMultiBody(
            baseMass=0.0,
            baseCollisionShapeIndex=shape,
            baseVisualShapeIndex=visual,
            basePosition=[TABLE_CENTER_XY[0], TABLE_CENTER_XY[1], -TABLE_HALF_EXTENTS[2]],
        )
        c.changeDynamics(body, -1, lateralFriction=self.physics.table_friction)
        return body

    def close(self) -> None:
        """Disconnect the physics client (idempotent)."""
        if self.client is not None:
            try:
                self.client.disconnect()
            except pybullet.error:
                pass
            self.client = None

    def __enter__(self) -> "PyBulletWorld":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    # -- objects -----------------------------------------------------------------------------------
    def add_object(self, index: int, spec: ObjectSpec, T_world_object: np.ndarray) -> int:
        """Load object ``spec`` as scene object ``index`` at a world pose (body frame); returns the body id."""
        if index in self._objects:
            raise ValueError(f"scene object index {index} is already loaded")
        position, quaternion = matrix_to_pose(T_world_object)
        c = self.client
        body = c.loadURDF(
            str(spec.urdf), position, quaternion, flags=pybullet.URDF_USE_INERTIA_FROM_FILE
        )
        urdf_mass, _, urdf_moments = c.getDynamicsInfo(body, -1)[:3]
        # The manifest is authoritative for contact parameters (a user's URDF may omit them).
        c.changeDynamics(
            body,
            -1,
            mass=spec.mass_kg,
            lateralFriction=spec.lateral_friction,
            spinningFriction=spec.spinning_friction,
            rollingFriction=0.0,
        )
        if self.physics.pybullet_object_inertia == "urdf" and urdf_mass > 0:
            # Setting the mass made PyBullet replace the file's moments with a bounding-box estimate;
            # put the file's back, scaled to the manifest mass (same principal axes).
            scale = spec.mass_kg / urdf_mass
            c.changeDynamics(body, -1, localInertiaDiagonal=[scale * m for m in urdf_moments])
        info = c.getDynamicsInfo(body, -1)
        T_link_inertial = pose_to_matrix(info[3], info[4])
        self._objects[index] = _LoadedObject(index, spec, body, np.linalg.inv(T_link_inertial))
        return body

    def remove_object(self, index: int) -> None:
        """Take scene object ``index`` out of the world (a lifted object leaves the table)."""
        obj = self._objects.pop(index)
        self.client.removeBody(obj.body_id)

    def set_object_pose(self, index: int, T_world_object: np.ndarray) -> None:
        """Teleport an object (body frame pose) and zero its velocity."""
        obj = self._objects[index]
        T_world_inertial = T_world_object @ np.linalg.inv(obj.T_inertial_link)
        position, quaternion = matrix_to_pose(T_world_inertial)
        self.client.resetBasePositionAndOrientation(obj.body_id, position, quaternion)
        self.client.resetBaseVelocity(obj.body_id, [0, 0, 0], [0, 0, 0])

    @property
    def object_indices(self) -> tuple[int, ...]:
        """Indices of the objects still in the world, ascending."""
        return tuple(sorted(self._objects))

    def object_spec(self, index: int) -> ObjectSpec:
        return self._objects[index].spec

    def object_body(self, index: int) -> int:
        """PyBullet body id of a scene object (internal to the sim layer; never put it in results)."""
        return self._objects[index].body_id

    def object_index_of_body(self, body_id: int) -> int | None:
        for obj in self._objects.values():
            if obj.body_id == body_id:
                return obj.index
        return None

    def object_pose(self, index: int) -> np.ndarray:
        """World pose (4 x 4) of the object's body frame."""
        obj = self._objects[index]
        position, quaternion = self.client.getBasePositionAndOrientation(obj.body_id)
        return pose_to_matrix(position, quaternion) @ obj.T_inertial_link

    def object_poses(self) -> dict[int, np.ndarray]:
        return {i: self.object_pose(i) for i in self.object_indices}

    def object_aabb(self, index: int) -> tuple[np.ndarray, np.ndarray]:
        lo, hi = self.client.getAABB(self._objects[index].body_id)
        return np.asarray(lo), np.asarray(hi)

    # -- stepping ----------------------------------------------------------------------------------
    def step(self, n: int = 1) -> None:
        for _ in range(n):
            self.client.stepSimulation()

    def _pose_vector(self) -> np.ndarray:
        return np.array([self.object_pose(i)[:3, :].ravel() for i in self.object_indices]).reshape(-1, 12)

    def settle(self, min_time_s: float = 0.2, timeout_s: float | None = None, window_s: float = 0.1) -> float:
        """Step until no object moves by more than the rest thresholds within ``window_s`` (checked
        after ``min_time_s``), or until ``timeout_s`` (default ``settle_timeout_s``); returns the
        simulated time (s).

        Rest is judged from pose changes: PyBullet's base velocities of resting hulls read up to
        a few mm/s and tenths of rad/s while the pose stays still to 0.01 mm.
        """
        dt = self.physics.time_step_s
        timeout_s = self.physics.settle_timeout_s if timeout_s is None else timeout_s
        window = max(1, int(round(window_s / dt)))
        max_steps = int(round(timeout_s / dt))
        min_steps = int(round(min_time_s / dt))
        move_tol = self.physics.rest_linear_speed_mps * window * dt
        turn_tol = self.physics.rest_angular_speed_rps * window * dt
        steps = 0
        previous = self._pose_vector()
        while steps < max_steps:
            self.step(window)
            steps += window
            current = self._pose_vector()
            if steps >= min_steps and previous.shape == current.shape:
                moved = np.abs(current[:, [3, 7, 11]] - previous[:, [3, 7, 11]]).max(initial=0.0)
                turned = np.abs(np.delete(current, [3, 7, 11], axis=1) - np.delete(previous, [3, 7, 11], axis=1)).max(initial=0.0)
                if moved < move_tol and turned < turn_tol:
                    break
            previous = current
        return steps * dt

    # -- contacts ----------------------------------------------------------------------------------
    def update_contacts(self) -> None:
        """Recompute contacts without stepping (after a teleport, before asking about contacts)."""
        self.client.performCollisionDetection()

    def objects_touching_table(self) -> set[int]:
        touching = set()
        for contact in self.client.getContactPoints(bodyA=self.table_id):
            index = self.object_index_of_body(contact[2])
            if index is not None:
                touching.add(index)
        return touching

    # -- rendering ---------------------------------------------------------------------------------
    def _visual_mesh(self, spec: ObjectSpec) -> trimesh.Trimesh:
        key = str(spec.visual_mesh)
        if key not in self._meshes:
            self._meshes[key] = trimesh.load(key, force="mesh", process=False)
        return self._meshes[key]

    def _ir_material(self, spec: ObjectSpec) -> str:
        key = str(spec.urdf)
        if key not in self._ir_materials:
            self._ir_materials[key] = ir_material_of(spec)
        return self._ir_materials[key]

    def mesh_instances(self) -> list[MeshInstance]:
        """The table and every object as meshes at their current world poses, for the camera, each with
        its IR material class (the object set's ``ir_materials.json``; read by the material-aware noise
        tiers, ``noise.MATERIAL_TIERS``, and ignored by ``ideal`` and ``fast``).

        Segment ids: the table is 0 and scene object ``i`` is ``i + 1``.
        """
        table = trimesh.creation.box(extents=2 * np.asarray(TABLE_HALF_EXTENTS))
        T_table = np.eye(4)
        T_table[:3, 3] = (TABLE_CENTER_XY[0], TABLE_CENTER_XY[1], -TABLE_HALF_EXTENTS[2])
        instances = [
            MeshInstance(
                vertices=np.asarray(table.vertices),
                triangles=np.asarray(table.faces),
                T_world_body=T_table,
                segment_id=TABLE_SEGMENT_ID,
                rgb=TABLE_RGB,
                ir_material=TABLE_IR_MATERIAL,
            )
        ]
        for index in self.object_indices:
            spec = self.object_spec(index)
            mesh = self._visual_mesh(spec)
            instances.append(
                MeshInstance(
                    vertices=np.asarray(mesh.vertices),
                    triangles=np.asarray(mesh.faces),
                    T_world_body=self.object_pose(index),
                    segment_id=index + 1,
                    rgb=tuple(int(round(255 * v)) for v in spec.rgba[:3]),
                    ir_material=self._ir_material(spec),
                )
            )
        return instances
