"""Seeded clutter generation: drop a SceneSpec's objects onto the table and let them come to rest."""

from __future__ import annotations

from contextlib import closing
from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation

from grasp_bench.errors import SceneError
from grasp_bench.scene.object_set import ObjectSet, load_object_set
from grasp_bench.scene.spec import SceneSpec
from grasp_bench.sim.config import PhysicsConfig
from grasp_bench.sim.backend import World, make_world

MAX_PLACEMENT_ROUNDS = 5
"""How often objects that came to rest off the workspace are dropped again before they are rejected."""
DROP_CLEARANCE_M = 0.01
"""Vertical gap between stacked release poses, so no two objects start interpenetrating."""


@dataclass(frozen=True)
class SettledScene:
    """The outcome of dropping a SceneSpec: object poses at rest (world frame, body frames)."""

    spec: SceneSpec
    object_names: tuple[str, ...]
    """Names of the objects that stayed in the workspace, by scene index (see ``indices``)."""
    indices: tuple[int, ...]
    """Scene index (position in ``spec.objects``) of each kept object."""
    poses: tuple[np.ndarray, ...]
    """4 x 4 world pose of each kept object's body frame."""
    rejected: tuple[int, ...]
    """Scene indices of objects that never came to rest inside the workspace."""
    simulated_time_s: float


def _in_workspace(world: World, index: int, spec: SceneSpec) -> bool:
    # The body origin is the centre of mass; PyBullet's AABBs of mesh hulls are too loose to test on.
    x, y, z = world.object_pose(index)[:3, 3]
    cx, cy = spec.workspace.center_xy
    h = spec.workspace.half_extent_m
    return bool(abs(x - cx) <= h and abs(y - cy) <= h and z > 0.0)


def _release_pose(rng: np.random.Generator, spec: SceneSpec, z_m: float) -> np.ndarray:
    cx, cy = spec.workspace.center_xy
    d = spec.workspace.drop_half_extent_m
    T = np.eye(4)
    T[:3, :3] = Rotation.random(random_state=rng).as_matrix()
    T[:3, 3] = (cx + rng.uniform(-d, d), cy + rng.uniform(-d, d), z_m)
    return T


def _drop(world: World, rng, spec: SceneSpec, object_set: ObjectSet, indices, base_z: float) -> float:
    """Release the given objects stacked above ``base_z`` and settle; returns the simulated time."""
    z = base_z
    for index in indices:
        obj = object_set.get(spec.objects[index])
        radius = 0.5 * float(np.linalg.norm(obj.dimensions_m))  # bounding sphere: clear in any orientation
        z += radius
        world.add_object(index, obj, _release_pose(rng, spec, z))
        z += radius + DROP_CLEARANCE_M
    return world.settle()


def settle_scene(spec: SceneSpec, physics: PhysicsConfig | None = None, object_set: ObjectSet | None = None) -> SettledScene:
    """Drop the spec's objects from seeded random poses into the workspace and simulate until at rest.

    Runs in a fresh simulator with only the table, so the same spec gives bit-identical poses. Objects
    that come to rest off the workspace are dropped again (up to MAX_PLACEMENT_ROUNDS) and otherwise
    rejected.
    """
    object_set = object_set or load_object_set(spec.object_set)
    for name in spec.objects:
        object_set.get(name)  # raises ObjectSetError naming an unknown object before any simulation
    rng = np.random.default_rng(spec.seed)
    with closing(make_world(physics)) as world:
        pending = list(range(len(spec.objects)))
        sim_time = 0.0
        rejected: list[int] = []
        for round_ in range(MAX_PLACEMENT_ROUNDS + 1):
            top = max((world.object_aabb(i)[1][2] for i in world.object_indices), default=0.0)
            sim_time += _drop(world, rng, spec, object_set, pending, base_z=top + DROP_CLEARANCE_M)
            off = [i for i in world.object_indices if not _in_workspace(world, i, spec)]
            for index in off:
                world.remove_object(index)
            if not off:
                break
            if round_ == MAX_PLACEMENT_ROUNDS:
                rejected = off
            pending = off
        kept = world.object_indices
        poses = tuple(world.object_pose(i) for i in kept)
    return SettledScene(
        spec=spec,
        object_names=tuple(spec.objects[i] for i in kept),
        indices=tuple(kept),
        poses=poses,
        rejected=tuple(rejected),
        simulated_time_s=sim_time,
    )


def random_pile_spec(object_set: str, count: int, seed: int, name: str = "") -> SceneSpec:
    """A pile of ``count`` objects drawn (seeded) from a set: distinct names while the set has enough,
    with repeats beyond that. ``object_set`` is a shipped set name or a folder path."""
    loaded = load_object_set(object_set)
    max_count = 2 * len(loaded.objects)
    if not isinstance(count, int) or isinstance(count, bool) or not 1 <= count <= max_count:
        raise SceneError(
            f"a pile needs between 1 and {max_count} objects of set '{loaded.name}' "
            f"(more do not fit the 0.3 m workspace); got {count!r}"
        )
    rng = np.random.default_rng(seed)
    names = sorted(loaded.names())
    picked = rng.permutation(len(names))[:count].tolist()
    while len(picked) < count:
        picked.append(int(rng.integers(len(names))))
    return SceneSpec(
        object_set=str(object_set),
        objects=tuple(names[i] for i in picked),
        seed=seed,
        name=name or f"pile-{count}-seed{seed}",
    )
