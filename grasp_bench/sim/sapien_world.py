"""The SAPIEN backend's ``World`` (``sim.backend``): a PhysX CPU scene holding the table and the objects.

SAPIEN 3 simulates with PhysX 5 on the CPU; its renderer needs a Vulkan GPU, so the scene is built from a
``PhysxCpuSystem`` alone and nothing here creates a render object (a visual shape or a render material
would raise "failed to find a rendering device"). The camera keeps grasp-bench's ray caster, fed with the
poses read here (``mesh_instances``).

The same benchmark as the PyBullet backend: the same table, object meshes, committed convex parts,
masses, URDF inertias and friction coefficients, judged by the same executor. Where the two engines
differ in kind, the PhysX settings below make the contact model the one the PyBullet backend has, each
for a reason written beside it; docs/backends.md has the whole list and the parity study behind it.
"""

from __future__ import annotations

import warnings
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from typing import TYPE_CHECKING, NamedTuple

import numpy as np

from grasp_bench.errors import ConfigError
from grasp_bench.sim.config import SAPIEN_INSTALL_HINT, PhysicsConfig
from grasp_bench.sim.pybullet_franka_hand import FINGER_FRICTION
# The simulator-free parts of a world (table geometry, the camera's meshes, the rest rule) are the
# PyBullet world's own methods, reused as they are so that the two backends cannot drift apart.
from grasp_bench.sim.pybullet_world import TABLE_CENTER_XY, TABLE_HALF_EXTENTS, PyBulletWorld

if TYPE_CHECKING:
    from grasp_bench.scene.object_set import ObjectSpec

# -- PhysX settings (docs/backends.md, "SAPIEN settings") ----------------------------------------------
SOLVER_POSITION_ITERATIONS = 30
"""TGS position iterations per step. PhysX's TGS solver converges in far fewer iterations than Bullet's
sequential impulses (PyBullet needs 150, ``PhysicsConfig.solver_iterations``); 20 held 5-100 g objects
in SAPIEN grasp trials (shared/research/robot_sim.md §4), 30 leaves a margin. It is also what a pressed
finger delivers its force through: a closed hand grips with its 20 N cap to within 2 N
(tests/test_sapien_backend.py)."""
SOLVER_VELOCITY_ITERATIONS = 2
"""TGS velocity iterations per step: one more than PhysX's default; not tuned."""
CONTACT_OFFSET_M = 0.004
"""Distance at which PhysX starts generating (speculative) contacts. It must exceed one step of travel:
at 1/240 s a body at 1 m/s (faster than anything but a dropped object moves here) covers 4.2 mm, so
nothing tunnels through the 2 mm key; PhysX's swept CCD needs a per-body flag that SAPIEN 3.0 does not
expose, and speculative contacts make it unnecessary at these speeds."""
MESH_REST_OFFSET_M = 0.001
"""Rest offset of every convex-mesh shape (objects and arm links; boxes get 0). Bullet pads each convex
hull with a 1 mm collision margin, so in the PyBullet backend the 16 mm die rests with its centre at
9.0 mm and the 2 mm key at 1.9 mm; the same offset here gives PhysX the same contact surfaces."""
TOUCH_TOLERANCE_M = 1e-4
"""A contact point counts as touching when it pushes (a positive normal impulse) or when the shapes are
within this of their rest distance. PhysX also reports speculative points up to the contact offset
apart, which PyBullet never reports; a point that pushes may sit a little beyond the rest distance
(0.12 mm for a pad squeezing the lip balm at 15 N, measured)."""
ENHANCED_DETERMINISM = True
"""PhysX's enhanced determinism: a body's result does not depend on which other bodies were added or
removed before it (the env removes lifted objects; the same seed must give the same rows)."""

# -- friction --------------------------------------------------------------------------------------
# PyBullet multiplies the two bodies' coefficients; PhysX averages them (SAPIEN 3.0 exposes no combine
# mode). The PhysX coefficients are chosen so that the pairs a grasp depends on get PyBullet's: for the
# set's commonest object coefficient, MU_REFERENCE (10 of 18 objects), a table of table_friction -
# MU_REFERENCE gives avg = table_friction x mu_object, and at the default table_friction (0.5) the table
# gets 0 and every object exactly PyBullet's 0.5 x mu_object; pads of PAD_FRICTION_PHYSX give the pad-object
# pair PyBullet's 1.0 x mu_object at MU_REFERENCE, and within 0.25 of it for the rest (docs/backends.md).
MU_REFERENCE = 0.5
PAD_FRICTION_PHYSX = 2 * FINGER_FRICTION * MU_REFERENCE - MU_REFERENCE
TABLE_NAME = "grasp_bench/table"
OBJECT_NAME_PREFIX = "grasp_bench/object/"


def import_sapien():
    """The ``sapien`` module, imported quietly; a ConfigError naming the extra to install when it is
    absent. (On a machine without Vulkan, sapien warns at import that it falls back to its own libvulkan;
    rendering is never used here, so the warning is noise.)"""
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            import sapien
            import sapien.physx  # noqa: F401
    except ImportError as exc:
        raise ConfigError(f"physics backend 'sapien' needs the sapien package: {SAPIEN_INSTALL_HINT}") from exc
    return sapien


def to_pose(sapien, T: np.ndarray):
    """A sapien.Pose from a 4 x 4 matrix (SAPIEN stores float32 poses)."""
    return sapien.Pose(np.asarray(T, dtype=np.float64))


def to_matrix(pose) -> np.ndarray:
    """4 x 4 float64 matrix of a sapien.Pose."""
    return np.asarray(pose.to_transformation_matrix(), dtype=np.float64)


def urdf_inertia(urdf_path) -> tuple[float, np.ndarray, np.ndarray]:
    """(mass kg, 3 x 3 inertia tensor about the centre of mass, 4 x 4 inertial frame in the link frame)
    of a single-link URDF's ``<inertial>``."""
    from scipy.spatial.transform import Rotation

    inertial = ET.parse(urdf_path).getroot().find("link/inertial")
    mass = float(inertial.find("mass").get("value"))
    i = {k: float(inertial.find("inertia").get(k, 0.0)) for k in ("ixx", "ixy", "ixz", "iyy", "iyz", "izz")}
    tensor = np.array([[i["ixx"], i["ixy"], i["ixz"]], [i["ixy"], i["iyy"], i["iyz"]], [i["ixz"], i["iyz"], i["izz"]]])
    origin = inertial.find("origin")
    T = np.eye(4)
    if origin is not None:
        T[:3, 3] = [float(v) for v in origin.get("xyz", "0 0 0").split()]
        T[:3, :3] = Rotation.from_euler("xyz", [float(v) for v in origin.get("rpy", "0 0 0").split()]).as_matrix()
    return mass, tensor, T


def configure_physx(physics: PhysicsConfig) -> None:
    """Set SAPIEN's process-wide PhysX defaults, read when a system, shape or body is created; every
    world sets them first, so no world depends on what another set before it."""
    sapien = import_sapien()
    physx = sapien.physx
    physx.set_scene_config(gravity=[0.0, 0.0, -physics.gravity_mps2], bounce_threshold=2.0, enable_pcm=True,
                           enable_tgs=True, enable_ccd=False, enable_enhanced_determinism=ENHANCED_DETERMINISM,
                           enable_friction_every_iteration=True, cpu_workers=0)
    physx.set_body_config(solver_position_iterations=SOLVER_POSITION_ITERATIONS,
                          solver_velocity_iterations=SOLVER_VELOCITY_ITERATIONS)
    physx.set_shape_config(contact_offset=CONTACT_OFFSET_M, rest_offset=0.0)


class _Touch(NamedTuple):
    """One touching contact point of the last step, between bodies ``a`` and ``b`` (names)."""

    a: str
    b: str
    force_n: float
    position_world: np.ndarray
    """(3,), m: the point PhysX reports."""
    shape_a: object
    shape_b: object


@dataclass
class _LoadedObject:
    index: int
    spec: ObjectSpec
    entity: object
    body: object  # PhysxRigidDynamicComponent
    shapes: tuple
    """Its collision shapes, piece k of the collision mesh as shape k (holding these wrappers keeps the
    ones contacts report identical to them)."""


class SapienWorld:
    """A table with objects in a private PhysX CPU scene (no render system)."""

    def __init__(self, physics: PhysicsConfig | None = None):
        self.physics = physics or PhysicsConfig()
        self.sapien = import_sapien()
        physx = self.sapien.physx
        configure_physx(self.physics)
        self.system = physx.PhysxCpuSystem()
        self.system.set_timestep(self.physics.time_step_s)
        self.scene = self.sapien.Scene([self.system])
        self._objects: dict[int, _LoadedObject] = {}
        self._meshes: dict = {}
        self._ir_materials: dict[str, str] = {}
        self._materials: dict[float, object] = {}
        self._rest_offsets: dict[str, float] = {TABLE_NAME: 0.0}
        """Rest offset of each body by name (one value per body: a body's shapes share it)."""
        self._contacts: list | None = None
        self.robot_links: set[str] = set()
        """Names of the robot's link bodies (the robot registers them; contacts are told apart by name)."""
        self.before_step: list = []
        """Called before every physics step (the robot's finger servo), in order."""
        self._add_table()

    # -- set-up ------------------------------------------------------------------------------------
    def material(self, friction: float):
        """One shared PhysX material per coefficient (static = dynamic, no restitution)."""
        if friction not in self._materials:
            self._materials[friction] = self.sapien.physx.PhysxMaterial(friction, friction, 0.0)
        return self._materials[friction]

    def _add_table(self) -> None:
        physx = self.sapien.physx
        body = physx.PhysxRigidStaticComponent()
        friction = max(0.0, self.physics.table_friction - MU_REFERENCE)  # see "friction" above
        body.attach(physx.PhysxCollisionShapeBox(list(TABLE_HALF_EXTENTS), self.material(friction)))
        body.name = TABLE_NAME
        entity = self.sapien.Entity()
        entity.name = TABLE_NAME
        entity.add_component(body)
        entity.set_pose(self.sapien.Pose([TABLE_CENTER_XY[0], TABLE_CENTER_XY[1], -TABLE_HALF_EXTENTS[2]]))
        self.scene.add_entity(entity)

    def register_body(self, name: str, rest_offset_m: float) -> None:
        """Record a body's rest offset (the robot calls this for its links)."""
        self._rest_offsets[name] = rest_offset_m

    def close(self) -> None:
        """Drop the scene (idempotent); PhysX frees it with the last reference."""
        self._objects.clear()
        self._contacts = None
        self.before_step.clear()
        self.scene = None
        self.system = None

    def __enter__(self) -> "SapienWorld":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    # -- objects -----------------------------------------------------------------------------------
    def add_object(self, index: int, spec: ObjectSpec, T_world_object: np.ndarray):
        """Load ``spec`` as scene object ``index`` at a world pose (body frame); returns its body.

        Collision: one convex shape per ``o`` group of the committed decomposition (as PyBullet reads
        it). Mass from the manifest; inertia from the URDF (principal axes and moments, scaled to the
        manifest's mass), set explicitly: SAPIEN's own estimate clamps every moment at 1e-6 kg m^2, 5x
        the die's."""
        if index in self._objects:
            raise ValueError(f"scene object index {index} is already loaded")
        physx = self.sapien.physx
        name = f"{OBJECT_NAME_PREFIX}{index}"
        shapes = physx.PhysxCollisionShapeConvexMesh.load_multiple(
            str(spec.collision_mesh), [1.0, 1.0, 1.0], self.material(float(spec.lateral_friction)))
        body = physx.PhysxRigidDynamicComponent()
        for shape in shapes:
            shape.set_rest_offset(MESH_REST_OFFSET_M)
            body.attach(shape)
        mass, tensor, T_link_inertial = urdf_inertia(spec.urdf)
        moments, axes = np.linalg.eigh(tensor * (spec.mass_kg / mass))
        if np.linalg.det(axes) < 0:
            axes[:, 2] = -axes[:, 2]
        T_link_principal = T_link_inertial.copy()
        T_link_principal[:3, :3] = T_link_inertial[:3, :3] @ axes
        body.set_mass(float(spec.mass_kg))
        body.set_cmass_local_pose(to_pose(self.sapien, T_link_principal))
        body.set_inertia([float(m) for m in moments])
        body.name = name
        entity = self.sapien.Entity()
        entity.name = name
        entity.add_component(body)
        entity.set_pose(to_pose(self.sapien, T_world_object))
        self.scene.add_entity(entity)
        self._rest_offsets[name] = MESH_REST_OFFSET_M
        self._objects[index] = _LoadedObject(index, spec, entity, body, tuple(shapes))
        return body

    def remove_object(self, index: int) -> None:
        """Take scene object ``index`` out of the world."""
        obj = self._objects.pop(index)
        self.scene.remove_entity(obj.entity)

    def set_object_pose(self, index: int, T_world_object: np.ndarray) -> None:
        """Teleport an object (body frame pose) and zero its velocity."""
        obj = self._objects[index]
        obj.entity.set_pose(to_pose(self.sapien, T_world_object))
        obj.body.set_linear_velocity([0.0, 0.0, 0.0])
        obj.body.set_angular_velocity([0.0, 0.0, 0.0])

    @property
    def object_indices(self) -> tuple[int, ...]:
        """Indices of the objects still in the world, ascending."""
        return tuple(sorted(self._objects))

    def object_spec(self, index: int) -> ObjectSpec:
        return self._objects[index].spec

    def object_pose(self, index: int) -> np.ndarray:
        """World pose (4 x 4) of the object's body frame."""
        return to_matrix(self._objects[index].entity.pose)

    object_poses = PyBulletWorld.object_poses

    def object_aabb(self, index: int) -> tuple[np.ndarray, np.ndarray]:
        """Tight world bounds of the object's convex parts."""
        box = np.asarray(self._objects[index].body.compute_global_aabb_tight(), dtype=np.float64)
        return box[0], box[1]

    # -- stepping ----------------------------------------------------------------------------------
    def step(self, n: int = 1) -> None:
        for _ in range(n):
            for hook in self.before_step:
                hook()
            self.scene.step()
        self._contacts = None

    _pose_vector = PyBulletWorld._pose_vector
    settle = PyBulletWorld.settle

    # -- contacts ----------------------------------------------------------------------------------
    def update_contacts(self) -> None:
        """Recompute contacts without moving anything: PhysX finds contacts only inside a step, so one
        step is taken and the state it changed (poses, velocities, joint positions and drive targets)
        is put back; its contacts stay readable until the next step. PhysX's solver caches are not put
        back, so the steps after differ in their last bits from steps without the probe: the same on
        every run all the same."""
        state = self.system.pack()
        for hook in self.before_step:
            hook()
        self.scene.step()
        self._contacts = None
        self._read_contacts()
        self.system.unpack(state)

    def _read_contacts(self) -> list[_Touch]:
        """Every touching contact point of the last step."""
        if self._contacts is None:
            dt = self.physics.time_step_s
            points = []
            for contact in self.system.get_contacts():
                a, b = (body.name for body in contact.bodies)
                shape_a, shape_b = contact.shapes
                rest = self._rest_offsets.get(a, 0.0) + self._rest_offsets.get(b, 0.0)
                for point in contact.points:
                    force = abs(float(np.dot(point.impulse, point.normal))) / dt
                    if force > 0.0 or point.separation <= rest + TOUCH_TOLERANCE_M:
                        points.append(_Touch(a, b, force, np.asarray(point.position, dtype=np.float64),
                                             shape_a, shape_b))
            self._contacts = points
        return self._contacts

    def _touches_between(self, names_a: set[str], name_b: str):
        """(name in ``names_a``, the touch, the shape of ``name_b`` it is on) of every touching point between
        those bodies and ``name_b``."""
        for touch in self._read_contacts():
            if touch.b == name_b and touch.a in names_a:
                yield touch.a, touch, touch.shape_b
            elif touch.a == name_b and touch.b in names_a:
                yield touch.b, touch, touch.shape_a

    def contacts_between(self, names_a: set[str], name_b: str) -> list[tuple[str, float]]:
        """(name in ``names_a``, normal force N) of every touching point between those bodies and ``name_b``."""
        return [(name, touch.force_n) for name, touch, _ in self._touches_between(names_a, name_b)]

    def contact_pieces_between(self, names_a: set[str], index: int) -> list[tuple[str, float, int, np.ndarray]]:
        """(name in ``names_a``, normal force N, convex piece, contact point in the object's body frame (3,),
        m) of every touching point between those bodies and scene object ``index``. The piece is the one
        PhysX reports: each ``o`` group of the collision mesh is its own shape (``add_object``)."""
        obj = self._objects[index]
        T_body_world = np.linalg.inv(self.object_pose(index))
        out = []
        for name, touch, shape in self._touches_between(names_a, obj.body.name):
            piece = next((k for k, own in enumerate(obj.shapes) if own is shape), None)
            if piece is None:  # would mean the wrappers were rebuilt: say so rather than guess a piece
                raise RuntimeError(f"PhysX reported a contact on a shape that is none of object {index}'s pieces")
            out.append((name, touch.force_n, piece, T_body_world[:3, :3] @ touch.position_world + T_body_world[:3, 3]))
        return out

    def object_name(self, index: int) -> str:
        """The body name of scene object ``index`` (internal to the sim layer)."""
        return self._objects[index].body.name

    def objects_touching_table(self) -> set[int]:
        touching = set()
        for touch in self._read_contacts():
            a, b = touch.a, touch.b
            other = b if a == TABLE_NAME else a if b == TABLE_NAME else None
            if other is not None and other.startswith(OBJECT_NAME_PREFIX):
                index = int(other[len(OBJECT_NAME_PREFIX):])
                if index in self._objects:
                    touching.add(index)
        return touching

    # -- rendering ---------------------------------------------------------------------------------
    _visual_mesh = PyBulletWorld._visual_mesh
    _ir_material = PyBulletWorld._ir_material
    mesh_instances = PyBulletWorld.mesh_instances

