"""Random grasps near the observed cloud: the benchmark's lower bound.

Centres are random points of the workspace cloud (above the table), approaches uniform over the
directions pointing down (the upper hemisphere of approach origins), in-plane angle, width and depth
uniform, scores uniform: a policy that knows only where the points are.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from grasp_bench.errors import ConfigError
from grasp_bench.grasp import GraspSet, approach_to_rotation
from grasp_bench.observation import Observation
from grasp_bench.pointcloud import workspace_points

__all__ = ["RandomConfig", "RandomPolicy"]


@dataclass(frozen=True)
class RandomConfig:
    """Settings of :class:`RandomPolicy`."""

    num_grasps: int = 50
    """Grasps returned per call (fewer only when the cloud is empty)."""
    min_width: float = 0.01
    """Smallest sampled opening, metres."""
    max_width: float = 0.08
    """Largest sampled opening, metres (Franka Hand stroke)."""
    min_depth: float = 0.01
    """Smallest sampled depth, metres."""
    max_depth: float = 0.03
    """Largest sampled depth, metres."""
    seed: int | None = None
    """Seed used until :meth:`RandomPolicy.reset` is called."""

    def __post_init__(self) -> None:
        if self.num_grasps < 0 or not (0 <= self.min_width <= self.max_width <= 0.1) or not (
            0 <= self.min_depth <= self.max_depth
        ):
            raise ConfigError(f"RandomConfig: need num_grasps >= 0, 0 <= min_width <= max_width <= 0.1 and "
                              f"0 <= min_depth <= max_depth; got {self}")


class RandomPolicy:
    """Uniformly random grasps around the cloud (see the module docstring)."""

    name = "random"
    requires_privileged = False
    config_class = RandomConfig

    def __init__(self, config: RandomConfig | None = None) -> None:
        self.config = config if config is not None else RandomConfig()
        self.reset(self.config.seed)

    def reset(self, seed: int | None) -> None:
        self._rng = np.random.default_rng(seed)

    def plan(self, observation: Observation) -> GraspSet:
        cfg, rng = self.config, self._rng
        pts = workspace_points(observation, observation.workspace)
        n = cfg.num_grasps
        if len(pts) == 0 or n == 0:
            return GraspSet.empty()
        centres = pts[rng.integers(0, len(pts), size=n)]
        # Uniform on the lower half of the unit sphere: z = -U(0, 1), azimuth U(0, 2 pi).
        z = -rng.random(n)
        phi = rng.uniform(0.0, 2 * np.pi, n)
        r = np.sqrt(1.0 - z**2)
        approach = np.stack([r * np.cos(phi), r * np.sin(phi), z], axis=1)
        R = approach_to_rotation(approach, rng.uniform(0.0, np.pi, n))
        world = GraspSet.from_components(
            scores=rng.random(n),
            widths=rng.uniform(cfg.min_width, cfg.max_width, n),
            depths=rng.uniform(cfg.min_depth, cfg.max_depth, n),
            rotations=R,
            translations=centres,
        )
        T_camera_world = np.linalg.inv(np.asarray(observation.T_world_camera, dtype=np.float64))
        return world.sorted().transformed(T_camera_world)
