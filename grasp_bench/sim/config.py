"""Physics settings shared by the simulation backends."""

from __future__ import annotations

from dataclasses import dataclass

from grasp_bench.errors import ConfigError

BACKENDS = ("pybullet",)
"""Physics backends that are built (the SAPIEN backend is not yet)."""


@dataclass(frozen=True)
class PhysicsConfig:
    """Solver settings. Defaults are the ones measured stable for 5-100 g objects in a parallel-jaw
    grasp (shared/research/robot_sim.md §3.3: 40/40 random grasps held at these settings)."""

    backend: str = "pybullet"
    """Physics backend that runs the scene ("pybullet"; the SAPIEN backend is not built yet)."""
    time_step_s: float = 1.0 / 240.0
    """Simulation step (s); 240 Hz is PyBullet's default and the VGN/GIGA setting."""
    solver_iterations: int = 150
    """Constraint solver iterations per step; the stock 50 lets 5 g objects tunnel or be ejected."""
    gravity_mps2: float = 9.81
    """Gravity along -z (m/s^2)."""
    table_friction: float = 0.5
    """Lateral friction of the table top (VGN/GIGA use 0.5); PyBullet multiplies pair coefficients."""
    rest_linear_speed_mps: float = 0.005
    """An object counts as at rest below this speed (m/s) ..."""
    rest_angular_speed_rps: float = 0.1
    """... and below this angular speed (rad/s)."""
    settle_timeout_s: float = 4.0
    """Longest simulated time spent waiting for a dropped pile to come to rest (s)."""

    def __post_init__(self) -> None:
        if self.backend not in BACKENDS:
            raise ConfigError(f"unknown backend {self.backend!r}; available: {', '.join(BACKENDS)} "
                              "(the SAPIEN backend is not built yet)")
        for name in ("time_step_s", "solver_iterations", "settle_timeout_s"):
            if not getattr(self, name) > 0:
                raise ConfigError(f"PhysicsConfig.{name} must be positive, got {getattr(self, name)!r}")
