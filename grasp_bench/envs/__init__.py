"""Gymnasium registration of the grasp-bench environments (run on ``import grasp_bench``)."""

from __future__ import annotations

import gymnasium as gym

ENV_IDS = ("ClutterClear-Delicate-v0", "ClutterClear-Pile-v0")


def register_envs() -> None:
    """Register every env id once; importing grasp_bench calls this (Gymnasium 1.x reads no plug-ins)."""
    entry = "grasp_bench.envs.clutter_clear:ClutterClearEnv"
    if "ClutterClear-Delicate-v0" not in gym.registry:
        gym.register(id="ClutterClear-Delicate-v0", entry_point=entry, kwargs={"suite": "delicate"})
    if "ClutterClear-Pile-v0" not in gym.registry:
        gym.register(id="ClutterClear-Pile-v0", entry_point=entry, kwargs={"suite": "pile"})
