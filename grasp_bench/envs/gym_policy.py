"""A grasp policy callable on the ClutterClear Gym observation dict: ``action = policy(obs, info)``.

Policies plan on an :class:`~grasp_bench.observation.Observation`; a plain Gymnasium loop holds the
observation dict. ``GymPolicy`` converts (``Observation.from_gym``, with ``info["privileged"]`` for
oracles) and returns the plan as an N x 17 array, an element of the env's ``GraspRows`` action space.
Seed it the way ``grasp-bench evaluate`` does with ``reset(info["policy_seed"])`` after each env reset.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np

from grasp_bench.observation import Observation


class GymPolicy:
    """Wraps a policy (anything with ``reset(seed)`` and ``plan(Observation) -> GraspSet``)."""

    def __init__(self, policy: Any):
        self.policy = policy

    @property
    def requires_privileged(self) -> bool:
        """Whether the wrapped policy needs ground truth (make the env with ``privileged=True``)."""
        return bool(getattr(self.policy, "requires_privileged", False))

    def reset(self, seed: int | None) -> None:
        """Start an episode; pass the env's ``info["policy_seed"]`` to reproduce the benchmark's runs."""
        self.policy.reset(seed)

    def __call__(self, obs: Mapping[str, np.ndarray], info: Mapping[str, Any] | None = None) -> np.ndarray:
        """The policy's grasps for one observation dict, as an N x 17 float64 array (camera frame)."""
        observation = Observation.from_gym(obs, (info or {}).get("privileged"))
        return self.policy.plan(observation).array
