"""The Gym API a user drives: the action space, obs dict <-> Observation, policies on the obs dict,
seeds that reproduce ``grasp-bench evaluate``, Gymnasium's wrappers and vector envs, and API errors."""

import json
import pickle

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.vector.utils import batch_space, iterate

import grasp_bench
from grasp_bench.config import BenchConfig, with_overrides
from grasp_bench.envs import MAX_EPISODE_STEPS
from grasp_bench.envs.action_space import GraspRows
from grasp_bench.envs.clutter_clear import PolicyFailure
from grasp_bench.envs.episode import default_attempt_cap
from grasp_bench.envs.gym_policy import GymPolicy
from grasp_bench.errors import GraspBenchError
from grasp_bench.grasp import MAX_WIDTH_M, GraspSet
from grasp_bench.observation import Observation
from grasp_bench.policies.registry import make_policy
from grasp_bench.protocol.runner import EPISODES_FILE, RunConfig, read_rows, run_suite
from grasp_bench.seeding import env_reset_seed
from grasp_bench.sensors.mount import TripodMount


def _space(**kwargs) -> GraspRows:
    return GraspRows(TripodMount().T_world_camera, **kwargs)


# -- the action space (no physics) -----------------------------------------------------------------
def test_samples_are_valid_grasps_in_the_camera_frame_and_seeded():
    space = _space()
    space.seed(3)
    samples = [space.sample() for _ in range(20)]
    for s in samples:
        assert s.dtype == np.float64 and s.ndim == 2 and s.shape[1] == 17 and 1 <= len(s) <= 8
        assert space.contains(s)
        assert np.all((s[:, 1] >= 0) & (s[:, 1] <= MAX_WIDTH_M))
        world = GraspSet(s).transformed(TripodMount().T_world_camera)
        assert np.all(world.translations[:, 2] > 0) and np.all(world.rotations[:, 2, 0] <= 0)  # above, down
    space.seed(3)
    assert all(np.array_equal(a, space.sample()) for a in samples)
    assert space.sample(mask=0).shape == (0, 17) and len(space.sample(mask=30)) == 30


def test_contains_is_the_envs_own_check():
    space = _space()
    space.seed(0)
    rows = space.sample(mask=5)
    assert space.contains(rows) and space.contains(GraspSet(rows)) and space.contains(np.zeros((0, 17)))
    assert rows in space
    bad_rotation = rows.copy()
    bad_rotation[0, 4:13] = 0.5
    too_wide = rows.copy()
    too_wide[2, 1] = 0.2
    for bad in (bad_rotation, too_wide, np.full((3, 17), np.nan), np.zeros((2, 5)), "grasps", None):
        assert not space.contains(bad)
    assert not _space(max_grasps=4).contains(rows) and _space(max_grasps=5).contains(rows)


def test_the_space_batches_pickles_and_round_trips_json():
    space = _space()
    batched = batch_space(space, 2)
    assert isinstance(batched, gym.spaces.Tuple) and all(s == space for s in batched)
    actions = batched.sample()
    assert [a.shape[1] for a in iterate(batched, actions)] == [17, 17]
    assert pickle.loads(pickle.dumps(space)) == space
    samples = [space.sample(), space.sample(mask=0)]
    back = space.from_jsonable(json.loads(json.dumps(space.to_jsonable(samples))))
    assert all(np.array_equal(a, b) for a, b in zip(samples, back, strict=True))


def test_registered_time_limits_are_the_default_attempt_cap_of_the_largest_table():
    from grasp_bench.scene.clutter import random_pile_spec
    from grasp_bench.errors import SceneError

    assert MAX_EPISODE_STEPS["ClutterClear-Delicate-v0"] == default_attempt_cap(6)
    random_pile_spec("delicate", 36, 0)
    with pytest.raises(SceneError):
        random_pile_spec("delicate", 37, 0)
    assert MAX_EPISODE_STEPS["ClutterClear-Pile-v0"] == default_attempt_cap(36)
    for env_id in grasp_bench.ENV_IDS:
        assert gym.spec(env_id).max_episode_steps == MAX_EPISODE_STEPS[env_id]


def test_the_runner_leaves_the_attempt_cap_to_the_env():
    from grasp_bench.protocol.runner import make_env

    bench = with_overrides(BenchConfig(), {"protocol.max_attempts": 30})
    env = make_env(RunConfig(policy="antipodal", bench=bench))
    wrapper = env
    while isinstance(wrapper, gym.Wrapper):
        assert not isinstance(wrapper, gym.wrappers.TimeLimit)  # 30 > the spec's 14
        wrapper = wrapper.env
    env.close()


# -- the env with real frames ----------------------------------------------------------------------
def test_a_sampled_action_is_executed_and_the_obs_dict_round_trips():
    env = gym.make("ClutterClear-Delicate-v0", executor_mode="floating", noise="ideal", render_mode="rgb_array")
    obs, info = env.reset(seed=0, options={"scene": 0})
    back = Observation.from_gym(obs).to_gym()
    assert set(back) == set(obs) and all(np.array_equal(back[k], obs[k]) and back[k].dtype == obs[k].dtype
                                         for k in obs)
    assert env.observation_space.contains(back)
    frame = env.render()  # the viewer camera's frame (robot included), not the policy's camera
    assert frame.shape == (360, 640, 3) and frame.dtype == np.uint8 and frame.std() > 0
    env.action_space.seed(0)
    _, _, _, _, info = env.step(env.action_space.sample())
    assert info["attempt"]["outcome"] not in ("policy_error", "no_grasp_proposed"), info["attempt"]
    env.close()


def _gym_loop_rows(env, policy: GymPolicy, scene: int, seed: int) -> list[dict]:
    """What a plain Gym loop sees of one benchmark episode, as the runner's attempt rows hold it."""
    obs, info = env.reset(seed=env_reset_seed("delicate", scene, seed), options={"scene": scene})
    policy.reset(info["policy_seed"])
    steps, done = [], False
    while not done:
        obs, _, terminated, truncated, info = env.step(policy(obs, info))
        steps.append({**info["attempt"], "size_class": info["size_class"], "objects_remaining": info["objects_remaining"]})
        done = terminated or truncated
    return steps


def _attempt_rows(rows: list[dict], scene: int, seed: int, keys) -> list[dict]:
    return [{k: r[k] for k in keys} for r in rows if r["kind"] == "attempt" and (r["scene"], r["seed"]) == (scene, seed)]


GYM_BENCH = with_overrides(BenchConfig(), {"protocol.max_attempts": 3})
"""The registered env's arm and sensor, three attempts an episode: enough to cross a removal."""


@pytest.fixture(scope="module")
def runner_rows(tmp_path_factory) -> dict[str, list[dict]]:
    """The runner's rows on this machine, per policy: `random` scene 0 seed 0, `antipodal` seeds 0 and 1.
    (Committed rows are bit-exact only on the CPU kernels they were recorded on: docs/seeds.md.)"""
    rows = {}
    for name, seeds in (("random", (0,)), ("antipodal", (0, 1))):
        out = tmp_path_factory.mktemp(f"runner-{name}")
        run_suite(make_policy(name), RunConfig(policy=name, seeds=seeds, scenes=(0,), bench=GYM_BENCH), out)
        rows[name] = read_rows(out / EPISODES_FILE)
    return rows


@pytest.mark.parametrize("policy_name", ["random", "antipodal"])  # one stochastic, one deterministic
def test_a_plain_gym_loop_reproduces_the_runners_rows(policy_name, runner_rows):
    env = gym.make("ClutterClear-Delicate-v0", config=GYM_BENCH.to_dict())
    steps = _gym_loop_rows(env, GymPolicy(make_policy(policy_name)), scene=0, seed=0)
    env.close()
    rows = runner_rows[policy_name]
    keys = [k for k in steps[0] if k in next(r for r in rows if r["kind"] == "attempt")]
    assert len(steps) >= 2 and _attempt_rows(rows, 0, 0, keys) == [{k: s[k] for k in keys} for s in steps]


def test_record_episode_statistics_and_the_time_limit():
    env = gym.wrappers.RecordEpisodeStatistics(gym.make("ClutterClear-Delicate-v0", executor_mode="floating"))
    env.reset(seed=0, options={"scene": 0})
    env.step(GraspSet.empty().array)
    _, _, _, truncated, info = env.step(PolicyFailure("stop"))
    assert truncated and info["episode"]["l"] == 2 and info["episode"]["r"] == 0.0
    env.close()
    env = gym.make("ClutterClear-Delicate-v0", executor_mode="floating", max_episode_steps=1)
    env.reset(seed=0, options={"scene": 0})
    assert env.step(np.zeros((0, 17)))[3]  # the TimeLimit truncates after one step
    env.close()


def test_record_video_needs_moviepy():
    try:
        import moviepy  # noqa: F401
    except ImportError:
        with pytest.raises(gym.error.DependencyNotInstalled, match="moviepy"):
            gym.wrappers.RecordVideo(gym.make("ClutterClear-Delicate-v0", render_mode="rgb_array"), "/tmp/unused")
        return
    pytest.skip("moviepy installed: RecordVideo is covered by the recording tests")


# -- vector envs -----------------------------------------------------------------------------------
VECTOR_KEYS = ("outcome", "object_name", "grasp_rank", "n_proposed", "n_feasible", "grasp_width_m", "detail")
"""Attempt facts compared between a vector env's batched ``info`` and the runner's rows."""


def _item(value):
    return value.item() if isinstance(value, np.generic) else value


def _vector_loop(vec, policies, scene: int, seeds) -> list[list[dict]]:
    """Each sub-env's first episode (the vector env autoresets on the step after one ends)."""
    obs, info = vec.reset(seed=[env_reset_seed("delicate", scene, s) for s in seeds], options={"scene": scene})
    for policy, seed in zip(policies, info["policy_seed"], strict=True):
        policy.reset(int(seed))
    steps, done = [[] for _ in seeds], [False] * len(seeds)
    while not all(done):
        actions = tuple(np.zeros((0, 17)) if done[i] else policies[i](o)
                        for i, o in enumerate(iterate(vec.observation_space, obs)))
        obs, _, terminated, truncated, info = vec.step(actions)
        for i in range(len(seeds)):
            if not done[i]:
                steps[i].append({**{k: _item(info["attempt"][k][i]) for k in VECTOR_KEYS},
                                 "objects_remaining": int(info["objects_remaining"][i])})
                done[i] = bool(terminated[i] or truncated[i])
    return steps


def _check_vector_env_reproduces(rows, mode: str, bench: BenchConfig, scene: int, seeds) -> None:
    vec = gym.make_vec("ClutterClear-Delicate-v0", num_envs=len(seeds), vectorization_mode=mode,
                       config=bench.to_dict())
    try:
        steps = _vector_loop(vec, [GymPolicy(make_policy("antipodal")) for _ in seeds], scene, seeds)
    finally:
        vec.close()
    for seed, env_steps in zip(seeds, steps, strict=True):
        assert env_steps and _attempt_rows(rows, scene, seed, env_steps[0]) == env_steps


def test_a_sync_vector_env_with_policy_actions_reproduces_the_runner(tmp_path):
    seeds, scene = (0, 1), 0
    bench = with_overrides(BenchConfig(), {"executor.mode": "floating", "sensor.noise": "ideal",
                                           "protocol.max_attempts": 2})  # the fastest settings that still grasp
    run_suite(make_policy("antipodal"), RunConfig(policy="antipodal", seeds=seeds, scenes=(scene,), bench=bench),
              tmp_path)
    _check_vector_env_reproduces(read_rows(tmp_path / EPISODES_FILE), "sync", bench, scene, seeds)


def test_an_async_vector_env_reproduces_the_runners_rows(runner_rows):  # two arm episodes at once
    _check_vector_env_reproduces(runner_rows["antipodal"], "async", GYM_BENCH, 0, (0, 1))


# -- API errors (issue 13 item 8) ------------------------------------------------------------------
@pytest.mark.filterwarnings("ignore:.*render_mode='rgb'")  # Gymnasium's own warning, before our error
@pytest.mark.parametrize("kwargs, match", [
    ({"grip_force_n": "abc"}, "grip_force_n"),
    ({"grip_force_n": float("nan")}, "grip_force_n"),
    ({"config": {"executor": {"lift_height_m": float("inf")}}}, "lift_height_m"),
    ({"suite": "pile", "object_set": "no-such-set"}, "no-such-set"),
    ({"suite": "pile", "pile_size": 100}, "between 1 and 36"),
    ({"privileged": "yes"}, "privileged"),
    ({"render_mode": "rgb"}, "render_mode"),
])
def test_bad_constructor_arguments_are_one_line_errors_at_construction(kwargs, match):
    with pytest.raises(GraspBenchError, match=match) as caught:
        gym.make("ClutterClear-Delicate-v0", **kwargs)
    assert "\n" not in str(caught.value)


def test_step_needs_a_running_episode_and_a_failed_reset_leaves_the_env_usable():
    env = gym.make("ClutterClear-Delicate-v0", executor_mode="floating")
    with pytest.raises(GraspBenchError, match="scenes 0..4"):
        env.reset(seed=0, options={"scene": 99})  # the first reset fails, inside Gymnasium's env checker
    with pytest.raises(gym.error.ResetNeeded):
        env.step(np.zeros((0, 17)))
    env.reset(seed=0, options={"scene": 0})
    _, _, terminated, truncated, _ = env.step(np.zeros((0, 17)))
    assert not (terminated or truncated)
    _, _, _, truncated, _ = env.step(np.zeros((0, 17)))
    assert truncated
    with pytest.raises(gym.error.ResetNeeded, match="reset"):
        env.step(np.zeros((0, 17)))  # after the episode ended
    with pytest.raises(GraspBenchError, match="takes an int"):
        env.reset(seed=0, options={"scene": "one"})
    with pytest.raises(gym.error.ResetNeeded):
        env.step(np.zeros((0, 17)))  # a failed reset ends the episode it interrupted
    env.reset(seed=0, options={"scene": 1})
    assert env.step(np.zeros((0, 17)))[4]["attempt"]["outcome"] == "no_grasp_proposed"
    env.close()
