"""Every seed of an evaluation episode, derived from its two names: the scene index and the evaluation seed.

One episode of the benchmark is ``(scene, seed)``: the scene's index in its suite and the evaluation seed
(``--seeds``, ints >= 0; seed 0 is the canonical layout). The functions below are the only places those
two integers turn into the numbers the scene, the sensor, the executor and the policy draw from
(docs/seeds.md has the table). Each derivation was fixed when the committed results under ``results/``
were made; changing one changes those rows, so they keep their separate shapes here.
"""

from __future__ import annotations

import numpy as np

__all__ = [
    "DROP_SEED_STRIDE",
    "PILE_SCENES_PER_SEED",
    "drop_seed",
    "env_reset_seed",
    "executor_seed",
    "pile_episode",
    "policy_seed",
    "sensor_rng",
    "suite_scene",
]

DROP_SEED_STRIDE = 7919
"""Step of a fixed-suite scene's drop seed per evaluation seed: a prime, so the drop seeds of seeds
0, 1, 2, ... of different scenes stay apart."""
PILE_SCENES_PER_SEED = 1000
"""Random piles: the env's reset seed is ``PILE_SCENES_PER_SEED * seed + scene``; distinct for scenes
below this count."""
_SENSOR_EXECUTOR_KEY = 0x5EED
_POLICY_KEY = 0x90_11C7


def drop_seed(base_seed: int, seed: int) -> int:
    """``SceneSpec.seed`` (the drop poses) of a fixed-suite scene with base seed ``base_seed`` under
    evaluation seed ``seed``: ``base_seed + 7919 * seed``."""
    return int(base_seed) + DROP_SEED_STRIDE * int(seed)


def env_reset_seed(suite: str, scene: int, seed: int) -> int:
    """The seed to pass to ``env.reset`` for episode ``(scene, seed)``: the evaluation seed for a fixed
    suite (the suite derives the drop seed; the scene goes in ``options``), ``1000 * seed + scene`` for
    ``suite == "pile"`` (the reset seed also draws the pile's objects)."""
    return PILE_SCENES_PER_SEED * int(seed) + int(scene) if suite == "pile" else int(seed)


def pile_episode(reset_seed: int) -> tuple[int, int]:
    """``(scene, seed)`` of a random pile's reset seed: the inverse of ``env_reset_seed("pile", ...)``
    for scenes below ``PILE_SCENES_PER_SEED``."""
    return int(reset_seed) % PILE_SCENES_PER_SEED, int(reset_seed) // PILE_SCENES_PER_SEED


def suite_scene(reset_seed: int, n_scenes: int) -> int:
    """The fixed-suite scene a reset without ``options["scene"]`` shows: ``reset_seed % n_scenes``."""
    return int(reset_seed) % int(n_scenes)


def _sensor_and_executor(reset_seed: int) -> list[np.random.SeedSequence]:
    # Two independent children: how many numbers the sensor draws does not shift the executor's stream.
    return np.random.SeedSequence([int(reset_seed), _SENSOR_EXECUTOR_KEY]).spawn(2)


def sensor_rng(reset_seed: int) -> np.random.Generator:
    """The one generator of an episode's sensor noise: the first child of
    ``SeedSequence([reset_seed, 0x5EED]).spawn(2)``."""
    return np.random.default_rng(_sensor_and_executor(reset_seed)[0])


def executor_seed(reset_seed: int, attempt: int) -> int:
    """The executor's seed for attempt ``attempt`` (0-based) of the episode: ``generate_state(1)[0]`` of
    the second child of ``SeedSequence([reset_seed, 0x5EED]).spawn(2)``, plus ``attempt``."""
    return int(_sensor_and_executor(reset_seed)[1].generate_state(1)[0]) + int(attempt)


def policy_seed(scene: int, seed: int) -> int:
    """The seed passed to ``policy.reset`` for episode ``(scene, seed)``:
    ``SeedSequence([seed, scene, 0x9011C7]).generate_state(1)[0]``. The env reports it as
    ``info["policy_seed"]`` after ``reset``, so a plain Gym loop seeds its policy as the runner does."""
    return int(np.random.SeedSequence([int(seed), int(scene), _POLICY_KEY]).generate_state(1)[0])
