"""The settings tree: one default per field, typed overrides, clear errors, the round trip."""

import pytest

from grasp_bench.config import SHORTHANDS, BenchConfig, flatten, recorded_settings, resolve, with_overrides
from grasp_bench.errors import ConfigError, GraspBenchError


def test_the_tree_round_trips_through_its_dict():
    config = with_overrides(BenchConfig(), {"executor.lift_height_m": "0.15", "sensor.mount.eye": "0.7,0,0.45",
                                            "sensor.noise_params.occlusion_holes": "false",
                                            "protocol.max_attempts": "5"})
    assert config.executor.lift_height_m == 0.15 and config.sensor.mount.eye == (0.7, 0.0, 0.45)
    assert config.sensor.noise_params.occlusion_holes is False and config.protocol.max_attempts == 5
    assert BenchConfig.from_dict(config.to_dict()) == config
    assert with_overrides(config, {"protocol.max_attempts": "none"}).protocol.max_attempts is None


def test_every_shorthand_names_a_field_of_the_tree():
    assert set(SHORTHANDS.values()) <= set(flatten(BenchConfig()))


@pytest.mark.parametrize("assignment, message", [
    ({"executor.lift_hight_m": "1"}, "did you mean 'lift_height_m'"),
    ({"robot.mode": "arm"}, "the config has: scene, sensor, executor, physics, protocol"),
    ({"executor.mode.kind": "x"}, "executor.mode is a value, not a section"),
    ({"executor.max_candidates": "2.5"}, "executor.max_candidates takes a finite int"),
    ({"executor.grip_force_n": "nan"}, "finite float"),
    ({"executor.grip_force_n": True}, "finite float"),
    ({"sensor.mount.eye": "1,2"}, "takes 3 comma-separated numbers"),
    ({"sensor.noise": "perfect"}, "noise tier"),
    ({"physics.backend": "mujoco"}, "backend"),
    ({"scene.suite": "huge"}, "unknown suite"),
    ({"protocol.max_attempts": "0"}, "positive int"),
])
def test_bad_overrides_are_clear_errors(assignment, message):
    with pytest.raises(GraspBenchError, match=message):
        with_overrides(BenchConfig(), assignment)


def test_shorthands_and_the_tree_must_agree():
    assert resolve({"sensor": {"noise": "ideal"}}, noise="ideal").sensor.noise == "ideal"
    with pytest.raises(ConfigError, match="disagrees"):
        resolve({"sensor": {"noise": "ideal"}}, noise="fast")
    with pytest.raises(ConfigError, match="unknown settings"):
        resolve(None, nosie="fast")


def test_summaries_from_before_the_tree_read_through_the_shorthands():
    legacy = {"policy": "x", "suite": "delicate", "noise": "ideal", "grip_force_n": 30.0}
    settings = recorded_settings(legacy)
    assert settings["sensor.noise"] == "ideal" and settings["executor.grip_force_n"] == 30.0
    assert settings["executor.lift_height_m"] == BenchConfig().executor.lift_height_m
    assert recorded_settings(legacy, fill_defaults=False) == {
        "scene.suite": "delicate", "sensor.noise": "ideal", "executor.grip_force_n": 30.0}
