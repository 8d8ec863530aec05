"""The Gymnasium environments: registration, the env checker, the episode rules, determinism."""

import warnings

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import grasp_bench
from grasp_bench.envs.clutter_clear import PolicyFailure
from grasp_bench.errors import ConfigError
from grasp_bench.grasp import GraspSet
from grasp_bench.observation import Observation
from grasp_bench.scene.spec import SceneSpec
from grasp_bench.seeding import env_reset_seed, policy_seed
from helpers import GroundTruthTopDownPolicy

# Warnings of the env checker that we accept, with the reason for each. None at present: the spaces
# have finite bounds, every observation lies inside them, and sampled actions are valid grasps.
ACCEPTED_WARNINGS: tuple[str, ...] = ()


@pytest.mark.parametrize("env_id", grasp_bench.ENV_IDS)
def test_check_env_passes(env_id):
    env = gym.make(env_id)  # check_env makes its own rgb_array env from the spec for the render check
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        check_env(env.unwrapped)
    unexpected = [str(w.message) for w in caught
                  if not any(a in str(w.message) for a in ACCEPTED_WARNINGS) and issubclass(w.category, UserWarning)]
    assert not unexpected, unexpected
    env.close()


def test_the_observation_carries_the_scenes_workspace_and_info_the_policy_seed():
    env = gym.make("ClutterClear-Delicate-v0", noise="ideal")
    obs, info = env.reset(seed=2, options={"scene": 3})
    assert Observation.from_gym(obs).workspace == SceneSpec.from_dict(info["scene"]).workspace
    assert info["policy_seed"] == policy_seed(3, 2)
    _, info = env.reset(seed=7)  # no scene asked for: scene 7 % 5
    assert info["policy_seed"] == policy_seed(2, 7) and info["scene"]["name"] == "delicate-2"
    env.close()
    env = gym.make("ClutterClear-Delicate-v0", suite="pile", pile_size=2, noise="ideal")
    _, info = env.reset(seed=env_reset_seed("pile", 4, 3))
    assert info["policy_seed"] == policy_seed(4, 3)  # as the runner seeds the policy of pile 4, seed 3
    env.close()


def test_both_make_spellings_work():
    for env_id in ("ClutterClear-Delicate-v0", "grasp_bench:ClutterClear-Delicate-v0"):
        env = gym.make(env_id, noise="ideal", executor_mode="floating")
        assert env.spec.kwargs["noise"] == "ideal" and env.spec.kwargs["executor_mode"] == "floating"
        env.close()


def test_observation_has_no_ground_truth_and_is_seeded():
    env = gym.make("ClutterClear-Delicate-v0")
    obs_a, info_a = env.reset(seed=3, options={"scene": 1})
    assert set(obs_a) == {"depth", "rgb", "K", "T_world_camera", "workspace"}
    assert obs_a["depth"].dtype == np.float32 and (obs_a["depth"] > 0).mean() > 0.5
    obs_b, info_b = env.reset(seed=3, options={"scene": 1})
    assert info_a == info_b
    for key in obs_a:
        assert np.array_equal(obs_a[key], obs_b[key]), key
    obs_c, _ = env.reset(seed=4, options={"scene": 1})
    assert not np.array_equal(obs_a["depth"], obs_c["depth"])
    assert "privileged" not in info_a
    env.close()
    env = gym.make("ClutterClear-Delicate-v0", privileged=True)
    obs_p, info_p = env.reset(seed=3, options={"scene": 1})
    assert np.array_equal(obs_p["depth"], obs_a["depth"])  # asking for ground truth changes no frame
    assert set(info_p["privileged"]["object_poses"]) == set(range(6))
    env.close()


def test_two_failures_in_a_row_truncate():
    env = gym.make("ClutterClear-Delicate-v0")
    env.reset(seed=0, options={"scene": 0})
    _, r, term, trunc, info = env.step(GraspSet.empty())
    assert (r, term, trunc) == (0.0, False, False) and info["attempt"]["outcome"] == "no_grasp_proposed"
    assert info["end_reason"] is None
    _, r, term, trunc, info = env.step(PolicyFailure("ValueError: boom"))
    assert (term, trunc) == (False, True) and info["consecutive_failures"] == 2
    assert info["end_reason"] == "two_consecutive_failures" and info["objects_remaining"] == 6
    assert info["attempt"]["outcome"] == "policy_error" and "boom" in info["attempt"]["detail"]
    env.close()


def test_malformed_action_is_a_failed_attempt_not_a_crash():
    env = gym.make("ClutterClear-Delicate-v0")
    env.reset(seed=0, options={"scene": 0})
    bad = np.full((3, 17), np.nan)
    _, _, _, _, info = env.step(bad)
    assert info["attempt"]["outcome"] == "policy_error" and "NaN" in info["attempt"]["detail"]
    _, _, _, _, info = env.step(np.zeros((2, 5)))
    assert info["attempt"]["outcome"] == "policy_error"
    env.close()


def test_clearing_the_table_terminates(delicate):
    env = gym.make("ClutterClear-Pile-v0", pile_size=1, executor_mode="arm", privileged=True)
    policy = GroundTruthTopDownPolicy(delicate)
    for seed in range(20):  # the first pile whose object the simple test grasp can hold
        obs, info = env.reset(seed=seed)
        name = info["privileged"]["object_names"][0]
        if name in ("lip_balm", "aa_battery", "eraser", "marker", "glue_stick", "small_screwdriver"):
            break
    size_class = delicate.get(name).size_class
    assert info["size_classes_present"][size_class] == 1 and info["end_reason"] is None
    _, reward, terminated, truncated, info = env.step(policy.plan(Observation.from_gym(obs, info["privileged"])))
    assert info["attempt"]["outcome"] == "success", info
    assert (reward, terminated, truncated) == (1.0, True, False)
    assert info["objects_remaining"] == 0 and info["end_reason"] == "cleared"
    assert info["size_class"] == size_class and info["size_classes_removed"][size_class] == 1
    assert info["privileged"]["object_poses"] == {}  # the lifted object left the scene
    env.close()


def test_the_env_takes_the_config_tree_and_its_shorthands():
    env = gym.make("ClutterClear-Delicate-v0", config={"executor": {"mode": "floating", "lift_height_m": 0.15}},
                   noise="ideal")
    config = env.unwrapped.config
    assert (config.executor.mode, config.executor.lift_height_m, config.sensor.noise) == ("floating", 0.15, "ideal")
    env.close()
    with pytest.raises(ConfigError, match="disagrees"):
        gym.make("ClutterClear-Pile-v0", config={"scene": {"suite": "delicate"}})


def test_bad_env_arguments_are_clear_errors():
    with pytest.raises(ConfigError, match="noise tier"):
        gym.make("ClutterClear-Delicate-v0", noise="perfect")
    with pytest.raises(ConfigError, match="backend"):
        gym.make("ClutterClear-Delicate-v0", backend="mujoco")
    with pytest.raises(ConfigError, match="executor mode"):
        gym.make("ClutterClear-Delicate-v0", executor_mode="teleport")
    env = gym.make("ClutterClear-Delicate-v0")
    with pytest.raises(ConfigError, match="unknown reset options"):
        env.reset(seed=0, options={"scenario": 1})


def test_no_frame_is_rendered_after_the_last_attempt(monkeypatch):
    """The step that ends an episode (here truncated: two failures in a row) renders nothing: its
    observation is the last frame the policy saw; every step before it renders the next frame."""
    from grasp_bench.envs.clutter_clear import ClutterClearEnv

    env = ClutterClearEnv(suite="delicate", executor_mode="floating")
    captures = []
    capture = type(env.camera).capture  # a frozen dataclass: count the calls on its class
    monkeypatch.setattr(type(env.camera), "capture", lambda *a, **k: captures.append(1) or capture(*a, **k))
    try:
        env.reset(seed=0, options={"scene": 0})
        obs, _, _, truncated, _ = env.step(PolicyFailure("first"))
        assert not truncated and len(captures) == 2
        last, _, _, truncated, _ = env.step(PolicyFailure("second"))
        assert truncated and len(captures) == 2
        assert np.array_equal(last["depth"], obs["depth"]) and last["depth"] is not obs["depth"]
    finally:
        env.close()
