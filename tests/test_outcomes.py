"""The executor's judgement of the outcomes that real physics rarely produces on cue: slipped, dropped,
two objects lifted. A scripted backend (the ``sim.backend`` protocols, no simulator) decides what the
objects do; the executor's own code judges them, exactly as it judges a PyBullet attempt.
"""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest

from grasp_bench.outcome import Outcome
from grasp_bench.robot.description import load_fr3
from grasp_bench.robot.executor import ExecutorConfig, GraspExecutor
from grasp_bench.sim.config import PhysicsConfig
from helpers import top_down_grasp_world

OBJECT_HEIGHT_M = 0.02
RELEASE_AFTER_S = 0.2
"""A slipping object leaves the fingers this long after the hand stopped rising (inside the 0.5 s hold)."""


class ScriptedWorld:
    """Objects that stay on the table, or ride with the closed hand, as the script says."""

    physics = PhysicsConfig()

    def __init__(self, n_objects: int, carried: set[int], pinched: set[int], release: bool, lift_m: float):
        self.z0 = {i: 0.5 * OBJECT_HEIGHT_M for i in range(n_objects)}
        self.z = dict(self.z0)
        self.carried, self.pinched, self.release, self.lift_m = set(carried), set(pinched), release, lift_m
        self.hand = None
        self._steps_at_top = 0

    @property
    def object_indices(self):
        return tuple(sorted(self.z))

    def object_spec(self, index):
        return SimpleNamespace(name=f"object-{index}")

    def object_pose(self, index):
        T = np.eye(4)
        T[:3, 3] = (0.5 + 0.03 * index, 0.0, self.z[index])
        return T

    def objects_touching_table(self):
        return {i for i in self.z if self.z[i] <= self.z0[i] + 1e-9}

    def step(self, n: int = 1):
        for _ in range(n):
            rise = self.hand.rise_m()
            if rise >= self.lift_m - 1e-6:
                self._steps_at_top += 1
            if self.release and self._steps_at_top * self.physics.time_step_s > RELEASE_AFTER_S:
                self.carried.clear()
                self.pinched.clear()
            for i in self.z:
                self.z[i] = self.z0[i] + (rise if i in self.carried else 0.0)

    def update_contacts(self):
        pass

    def settle(self, min_time_s=0.2, timeout_s=None, window_s=0.1):
        return 0.0

    def remove_object(self, index):
        del self.z[index]


class ScriptedHand:
    """A floating hand whose fingers touch the pinched objects once closed."""

    finger_link_ids = ["left", "right"]

    def __init__(self, world: ScriptedWorld):
        self.description = load_fr3()
        self.world = world
        world.hand = self
        self.T = np.eye(4)
        self.closed_at_z = None

    def rise_m(self) -> float:
        return 0.0 if self.closed_at_z is None else max(0.0, self.T[2, 3] - self.closed_at_z)

    def teleport_tcp(self, T):
        self.T = T.copy()

    def command_tcp(self, T):
        self.T = T.copy()

    def tcp_pose(self):
        return self.T.copy()

    def home(self):
        self.closed_at_z = None

    def reset_fingers(self, width_m):
        self.closed_at_z = None

    def command_fingers(self, width_m, force_n, max_speed_mps=0.1):
        self.closed_at_z = self.T[2, 3] if width_m == 0.0 else None

    def finger_width(self):
        return 0.0 if self.closed_at_z is not None else 0.08

    def contacts_with_table(self):
        return []

    def contacts_with_object(self, index):
        touching = self.closed_at_z is not None and index in self.world.pinched
        return [("left", 5.0), ("right", 5.0)] if touching else []


def _attempt(n_objects, carried, pinched, release=False):
    config = ExecutorConfig(mode="floating")
    world = ScriptedWorld(n_objects, carried, pinched, release, config.lift_height_m)
    executor = GraspExecutor(world, ScriptedHand(world), config)
    grasp = top_down_grasp_world(world.object_pose(0), (0.02, 0.02, OBJECT_HEIGHT_M), 0.02, OBJECT_HEIGHT_M)
    return executor.execute(grasp, np.eye(4)), world


@pytest.mark.parametrize("carried, pinched, release, outcome, removed", [
    ({0}, {0}, False, Outcome.SUCCESS, (0,)),                  # the script can succeed: the judge is not rigged
    (set(), {0}, False, Outcome.SLIPPED, ()),                  # between the pads, stayed on the table
    ({0}, {0}, True, Outcome.DROPPED, ()),                     # came up, slid out during the hold
    ({0, 1}, {0}, False, Outcome.DOUBLE, (0, 1)),              # a neighbour came up too
])
def test_each_outcome_is_judged_on_what_the_objects_did(carried, pinched, release, outcome, removed):
    result, world = _attempt(2, carried, pinched, release)
    assert result.outcome is outcome, result
    assert result.object_index == 0 and result.removed == removed
    assert world.object_indices == (0, 1)  # judged, not removed: the env removes what left the table


def test_nothing_between_the_pads_is_an_empty_close():
    result, _ = _attempt(1, carried=set(), pinched=set())
    assert result.outcome is Outcome.EMPTY_CLOSE and result.object_index is None
