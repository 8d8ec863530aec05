"""How the grasp executor filters and runs grasps: plain settings, no simulator or IK import."""

from __future__ import annotations

from dataclasses import dataclass

from grasp_bench.errors import ConfigError

MODES = ("arm", "floating")
MIN_CLEARANCE_RISE = 0.2
"""Smallest downward component of a grasp's unit approach for the table-clearance shift: flatter approaches
would need a long shift back to lift the fingertips and are dropped instead (GraspFilter; the SimGraspNet
labels' ExecutionModel)."""


@dataclass(frozen=True)
class ExecutorConfig:
    """How grasps are filtered and executed. Lengths in metres, times in seconds, forces in newtons."""

    mode: str = "arm"
    """"arm": the FR3 moves by IK; "floating": a free Franka Hand (as VGN/GIGA), no reachability."""
    pregrasp_distance_m: float = 0.10
    """Stand-off of the pre-grasp, back along the approach axis."""
    approach_speed_mps: float = 0.25
    """TCP speed of the straight approach from the pre-grasp (m/s)."""
    lift_height_m: float = 0.12
    """How far the hand rises after closing (m)."""
    lift_speed_mps: float = 0.25
    """TCP speed of the lift (m/s)."""
    hold_time_s: float = 0.5
    """How long the lifted object must stay between the fingers (s)."""
    close_time_s: float = 0.6
    """Simulated time given to the fingers to close (s)."""
    grip_force_n: float = 20.0
    """Force cap per finger. The real hand applies 30-70 N; 10-40 N is stable for 5-100 g objects in
    PyBullet (robot_sim.md §3.2), 20 N held 7/7 test objects with box pads."""
    open_margin_m: float = 0.02
    """The hand opens to the grasp's width plus this margin (capped at the 80 mm stroke) before approach."""
    table_clearance_m: float = 0.001
    """The fingertips must stay this far above the table top."""
    max_clearance_shift_m: float = 0.02
    """Largest shift back along the approach used to lift fingertips clear of the table; a grasp that
    needs more is dropped as reaching into the table."""
    lift_success_m: float = 0.06
    """An object counts as lifted when it rose at least this much and touches no table."""
    collision_force_n: float = 15.0
    """A contact force on the robot above this before closing is a collision (Franka's default
    Cartesian collision thresholds are 20-25 N)."""
    max_candidates: int = 24
    """How many of the top-ranked grasps are checked for feasibility (the best feasible one runs)."""
    settle_after_s: float = 1.0
    """Longest time objects get to come to rest after an attempt."""

    def __post_init__(self) -> None:
        if self.mode not in MODES:
            raise ConfigError(f"executor mode must be one of {MODES}, got {self.mode!r}")
        for name in ("pregrasp_distance_m", "lift_height_m", "grip_force_n", "approach_speed_mps",
                     "lift_speed_mps", "close_time_s"):
            if not getattr(self, name) > 0:
                raise ConfigError(f"ExecutorConfig.{name} must be positive, got {getattr(self, name)!r}")
        if self.lift_success_m >= self.lift_height_m:
            raise ConfigError("lift_success_m must be smaller than lift_height_m")
