"""Gymnasium registration of the grasp-bench environments (run on ``import grasp_bench``).

``max_episode_steps`` (Gymnasium's ``TimeLimit``) is the default attempt cap of the largest table an
id lays out, ``envs.episode.default_attempt_cap`` (two per object plus two): 6 objects for the
delicate suite, 36 for a pile of the delicate set (``scene.clutter.random_pile_spec``'s limit). The env
applies its own cap first (``protocol.max_attempts``, default the same rule on the table's actual
objects), so the TimeLimit never cuts a default episode short; with a larger ``max_attempts`` pass
``max_episode_steps=`` (or -1) to ``gym.make`` too. Written as numbers so that registering imports
nothing heavy; ``tests/test_gym_api.py`` holds them equal to the rule.
"""

from __future__ import annotations

import gymnasium as gym
from gymnasium.envs.registration import WrapperSpec

ENV_IDS = ("ClutterClear-Delicate-v0", "ClutterClear-Pile-v0")

MAX_EPISODE_STEPS = {"ClutterClear-Delicate-v0": 14, "ClutterClear-Pile-v0": 74}
"""The registered TimeLimit of each id: ``default_attempt_cap(6)`` and ``default_attempt_cap(36)``."""

GROUNDED_ENV_IDS = ("GroundedGrasp-Object-v0", "GroundedGrasp-Part-v0")
"""The semantic-grasping trials (``envs.grounded``): one grasp per episode, so a TimeLimit of 1."""

_GUARD = WrapperSpec("ResetFailureGuard", "grasp_bench.envs.reset_guard:ResetFailureGuard", {})


def register_envs() -> None:
    """Register every env id once; importing grasp_bench calls this (Gymnasium 1.x reads no plug-ins)."""
    entry = "grasp_bench.envs.clutter_clear:ClutterClearEnv"
    for env_id, suite in zip(ENV_IDS, ("delicate", "pile"), strict=True):
        if env_id not in gym.registry:
            gym.register(id=env_id, entry_point=entry, kwargs={"suite": suite},
                         max_episode_steps=MAX_EPISODE_STEPS[env_id], additional_wrappers=(_GUARD,))
    for env_id, suite in zip(GROUNDED_ENV_IDS, ("object-grounding", "part-grounding"), strict=True):
        if env_id not in gym.registry:
            gym.register(id=env_id, entry_point="grasp_bench.envs.grounded:GroundedGraspEnv", kwargs={"suite": suite},
                         max_episode_steps=1, additional_wrappers=(_GUARD,))
