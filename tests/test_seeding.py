"""The seed derivations of docs/seeds.md: one module, and the values the committed results were made with."""

import re
from pathlib import Path

import numpy as np
import pytest

from grasp_bench import seeding
from grasp_bench.scene.suites import DELICATE

ROOT = Path(__file__).resolve().parents[1]


@pytest.mark.parametrize(("scene", "seed", "expected"),
                         [(0, 0, 965719370), (1, 0, 2839659554), (0, 1, 1723092703), (4, 2, 3988301473)])
def test_policy_seed_has_the_documented_values(scene, seed, expected):
    assert seeding.policy_seed(scene, seed) == expected
    assert expected == int(np.random.SeedSequence([seed, scene, 0x9011C7]).generate_state(1)[0])


def test_drop_and_reset_seeds_have_the_documented_values():
    assert [DELICATE.scene_spec(k, 0).seed for k in range(5)] == [11, 23, 37, 41, 53]
    assert DELICATE.scene_spec(2, 3).seed == seeding.drop_seed(37, 3) == 37 + 7919 * 3
    assert seeding.env_reset_seed("delicate", 4, 7) == 7
    assert seeding.env_reset_seed("pile", 4, 7) == 7004
    assert seeding.pile_episode(7004) == (4, 7)
    assert seeding.suite_scene(7, 5) == 2


def test_sensor_and_executor_streams_have_the_documented_values():
    assert seeding.sensor_rng(0).random(2).tolist() == [0.2542388198060549, 0.6565256079026514]
    assert seeding.executor_seed(0, 0) == 1501546229
    assert seeding.executor_seed(3, 2) == 1107700090 + 2
    sensor, executor = np.random.SeedSequence([3, 0x5EED]).spawn(2)
    assert seeding.sensor_rng(3).random(3).tolist() == np.random.default_rng(sensor).random(3).tolist()
    assert seeding.executor_seed(3, 0) == int(executor.generate_state(1)[0])


def test_no_seed_is_derived_outside_the_seeding_module():
    keys = re.compile(r"0x5EED|0x90_?11C7|7919\b", re.IGNORECASE)
    offenders = [str(p.relative_to(ROOT)) for folder in ("grasp_bench", "policies") for p in (ROOT / folder).rglob("*.py")
                 if p.name != "seeding.py" and keys.search(p.read_text())]
    assert not offenders, f"seed derivations belong in grasp_bench/seeding.py: {offenders}"
