"""Physics settings shared by the simulation backends."""

from __future__ import annotations

from dataclasses import dataclass

from grasp_bench.errors import ConfigError

BACKENDS = ("pybullet", "sapien")
"""Physics backends: PyBullet (the default, installed with grasp-bench) and SAPIEN 3 / PhysX on the CPU
(the ``sapien`` extra; docs/backends.md)."""
PYBULLET_INERTIAS = ("box", "urdf")
"""Where the PyBullet backend's object moments of inertia come from (PhysicsConfig.pybullet_object_inertia)."""
SAPIEN_INSTALL_HINT = "pip install 'grasp-bench[sapien]' (sapien 3.0, CPU physics; no GPU needed)"


def _installed(module: str) -> bool:
    """Whether ``module`` can be imported, without importing it (``sys.modules[module] = None`` counts
    as absent, as the import system treats it)."""
    import importlib.util
    import sys

    if module in sys.modules:
        return sys.modules[module] is not None
    try:
        return importlib.util.find_spec(module) is not None
    except (ImportError, ValueError):
        return False


@dataclass(frozen=True)
class PhysicsConfig:
    """Solver settings. Defaults are the ones measured stable for 5-100 g objects in a parallel-jaw
    grasp (shared/research/robot_sim.md §3.3: 40/40 random grasps held at these settings)."""

    backend: str = "pybullet"
    """Physics backend that runs the scene: "pybullet" or "sapien" (PhysX on the CPU; docs/backends.md)."""
    time_step_s: float = 1.0 / 240.0
    """Simulation step (s); 240 Hz is PyBullet's default and the VGN/GIGA setting."""
    solver_iterations: int = 150
    """Constraint solver iterations per step (PyBullet's; the stock 50 lets 5 g objects tunnel or be
    ejected). PhysX's TGS solver takes its own counts (``sim/sapien_world.py``)."""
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
    pybullet_object_inertia: str = "box"
    """PyBullet only. "box": the moments PyBullet computes from the collision shape's bounding box when
    ``changeDynamics`` sets the manifest mass (1.5-6x the URDF's for our objects). "urdf": the URDF's
    principal moments, scaled to the manifest mass, as the SAPIEN backend uses them. "box" is the default
    on purpose: with the true moments (down to 2e-7 kg m^2) PyBullet's arm shakes light objects out of
    a centred grasp that PhysX holds (tests/test_object_inertia.py; docs/backends.md)."""

    def __post_init__(self) -> None:
        if self.backend not in BACKENDS:
            raise ConfigError(f"unknown backend {self.backend!r}; available: {', '.join(BACKENDS)}")
        if self.backend == "sapien" and not _installed("sapien"):
            raise ConfigError(f"physics backend 'sapien' needs the sapien package: {SAPIEN_INSTALL_HINT}")
        if self.pybullet_object_inertia not in PYBULLET_INERTIAS:
            raise ConfigError(f"pybullet_object_inertia must be one of {', '.join(PYBULLET_INERTIAS)}, "
                              f"got {self.pybullet_object_inertia!r}")
        for name in ("time_step_s", "solver_iterations", "settle_timeout_s"):
            if not getattr(self, name) > 0:
                raise ConfigError(f"PhysicsConfig.{name} must be positive, got {getattr(self, name)!r}")
