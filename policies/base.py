"""What a grasp policy is: a ``typing.Protocol``, so a plug-in needs no base class from this package.

A policy turns one :class:`~grasp_bench.observation.Observation` into a ranked
:class:`~grasp_bench.grasp.GraspSet` in the camera frame. It sees only the frame (depth, RGB, intrinsics,
camera pose); a policy that also needs ground truth sets ``requires_privileged = True`` and reads
``observation.privileged``, which the benchmark fills only for such policies.

A policy may also define ``prepare(mesh_paths: tuple[str, ...]) -> None``: the runner calls it once before
the first episode with the visual mesh (OBJ path) of every object the run can place, outside the plan time
limit, for per-object work that would otherwise land in the first plans (the ``labels`` policy's grasp
labels). It is optional, so it is not part of the Protocol below.
"""

from __future__ import annotations

from typing import Protocol, runtime_checkable

from grasp_bench.grasp import GraspSet
from grasp_bench.observation import Observation

__all__ = ["Policy"]


@runtime_checkable
class Policy(Protocol):
    """A grasp planner the benchmark can drive."""

    name: str
    """Short identifier used in result tables (the entry-point name for registered policies)."""
    requires_privileged: bool
    """True when :meth:`plan` reads ``observation.privileged`` (oracles); False for real-sensor policies."""

    def reset(self, seed: int | None) -> None:
        """Start an episode: reseed every random choice (``None``: fresh entropy)."""
        ...

    def plan(self, observation: Observation) -> GraspSet:
        """Grasps for this frame, best first, camera frame; an empty set when nothing is graspable."""
        ...
