"""One snapshot of the simulated scene, read through the backend protocols: what a recording shows.

Reading it changes nothing in the simulation (poses and the contacts of the last step), so an attempt
watched step by step runs exactly as one that is not (tests/test_recording.py holds the rows equal).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from grasp_bench.sim.backend import Robot, World

__all__ = ["SimState", "read_sim_state"]


@dataclass(frozen=True, eq=False)
class SimState:
    """World-frame poses (4 x 4, metres) and finger contacts at one instant of an attempt."""

    object_poses: dict[int, np.ndarray]
    """Body-frame pose of each object still in the world, by scene index."""
    object_names: dict[int, str]
    link_poses: dict[str, np.ndarray]
    """Every robot link frame, by URDF link name."""
    finger_width_m: float
    finger_contacts: dict[str, list[tuple[int, float]]]
    """"left" / "right": (scene index, normal force N) of each contact point of that finger with an object."""


def read_sim_state(world: World, robot: Robot) -> SimState:
    """The snapshot of ``world`` and ``robot`` now (read-only)."""
    indices = world.object_indices
    left, right = robot.finger_link_ids
    contacts: dict[str, list[tuple[int, float]]] = {"left": [], "right": []}
    for index in indices:
        for link, force in robot.contacts_with_object(index):
            side = "left" if link == left else "right" if link == right else None
            if side is not None:
                contacts[side].append((int(index), float(force)))
    return SimState(object_poses={i: world.object_pose(i) for i in indices},
                    object_names={i: world.object_spec(i).name for i in indices},
                    link_poses=robot.link_poses(), finger_width_m=float(robot.finger_width()),
                    finger_contacts=contacts)
