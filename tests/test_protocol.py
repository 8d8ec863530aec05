"""The protocol runner, the metrics and the tables."""

import json

import gymnasium as gym
import pytest

from grasp_bench.config import BenchConfig
from grasp_bench.errors import ConfigError
from grasp_bench.observation import Observation
from grasp_bench.protocol import compare
from grasp_bench.protocol.metrics import METRICS, SIZE_CLASS_METRICS, TABLE_METRICS, Rate, compute_metrics
from grasp_bench.protocol.runner import EPISODES_FILE, RunConfig, load_summary, read_rows, run_suite
from grasp_bench.protocol.tables import results_table
from grasp_bench.seeding import env_reset_seed
from helpers import GroundTruthTopDownPolicy


def _without_timing(rows):
    return [{k: v for k, v in r.items() if k != "timing"} for r in rows]


@pytest.fixture(scope="module")
def one_scene_run(tmp_path_factory, delicate):
    out = tmp_path_factory.mktemp("run")
    config = RunConfig(policy="gt-top-down", scenes=(0,), seeds=(0, 1))
    summary = run_suite(GroundTruthTopDownPolicy(delicate), config, out)
    return out, config, summary


def test_runner_writes_rows_summary_and_table(one_scene_run):
    out, config, summary = one_scene_run
    rows = read_rows(out / EPISODES_FILE)
    episodes = [r for r in rows if r["kind"] == "episode"]
    attempts = [r for r in rows if r["kind"] == "attempt"]
    assert {(e["scene"], e["seed"]) for e in episodes} == {(0, 0), (0, 1)}
    assert sum(e["attempts"] for e in episodes) == len(attempts) >= 2
    stored = json.loads((out / "summary.json").read_text())
    assert stored["metrics"] == summary["metrics"] == compute_metrics(rows)
    assert stored["versions"]["pybullet"] and stored["object_set"]["content_hash"] == load_object_hash()
    assert stored["config"]["seeds"] == [0, 1]
    assert stored["config"]["bench"] == BenchConfig().to_dict()  # every setting, defaults included
    table = (out / "summary.md").read_text()
    assert "| delicate-0 |" in table and "success rate" in table and "completion rate" in table


def load_object_hash():
    from grasp_bench.scene.object_set import load_object_set

    return load_object_set("delicate").content_hash


def test_same_seeds_write_identical_rows(one_scene_run, tmp_path, delicate):
    out, config, _ = one_scene_run
    run_suite(GroundTruthTopDownPolicy(delicate), config, tmp_path)
    assert _without_timing(read_rows(tmp_path / EPISODES_FILE)) == _without_timing(read_rows(out / EPISODES_FILE))


def test_an_interrupted_run_resumes_to_the_same_rows(one_scene_run, tmp_path, delicate):
    out, config, _ = one_scene_run
    lines = (out / EPISODES_FILE).read_text().splitlines()
    first_episode_end = next(i for i, line in enumerate(lines) if '"kind": "episode"' in line)
    # a crash in the middle of the second episode, with half a line written
    (tmp_path / EPISODES_FILE).write_text("\n".join(lines[: first_episode_end + 2]) + '\n{"kind": "att')
    with pytest.raises(ConfigError, match="--resume"):
        run_suite(GroundTruthTopDownPolicy(delicate), config, tmp_path)
    run_suite(GroundTruthTopDownPolicy(delicate), config, tmp_path, resume=True)
    assert _without_timing(read_rows(tmp_path / EPISODES_FILE)) == _without_timing(read_rows(out / EPISODES_FILE))


def test_a_users_own_gym_loop_sees_what_the_runner_writes(one_scene_run, delicate):
    out, _, _ = one_scene_run
    env = gym.make("ClutterClear-Delicate-v0", privileged=True)
    policy = GroundTruthTopDownPolicy(delicate)
    obs, info = env.reset(seed=env_reset_seed("delicate", 0, 0), options={"scene": 0})
    policy.reset(info["policy_seed"])  # the seed the runner gives it (docs/seeds.md)
    steps, done = [], False
    while not done:
        obs, _, terminated, truncated, info = env.step(policy.plan(Observation.from_gym(obs, info["privileged"])))
        steps.append({**info["attempt"], "size_class": info["size_class"], "objects_remaining": info["objects_remaining"]})
        done = terminated or truncated
    env.close()
    rows = [r for r in read_rows(out / EPISODES_FILE) if r["seed"] == 0]
    attempts = [r for r in rows if r["kind"] == "attempt"]
    assert len(attempts) == len(steps)
    assert [{k: row[k] for k in step} for row, step in zip(attempts, steps)] == steps
    episode = next(r for r in rows if r["kind"] == "episode")
    assert episode["end_reason"] == info["end_reason"] and episode["size_classes_removed"] == info["size_classes_removed"]


class _Raises:
    name = "raises"
    requires_privileged = False

    def reset(self, seed):
        pass

    def plan(self, observation):
        raise RuntimeError("model exploded")


def test_a_policy_that_raises_fails_its_attempts_and_the_run_goes_on(tmp_path):
    summary = run_suite(_Raises(), RunConfig(policy="raises", scenes=(0, 1)), tmp_path)
    rows = read_rows(tmp_path / EPISODES_FILE)
    attempts = [r for r in rows if r["kind"] == "attempt"]
    assert len(attempts) == 4 and all(r["outcome"] == "policy_error" for r in attempts)
    assert "model exploded" in attempts[0]["detail"] and "RuntimeError" in attempts[0]["traceback"]
    assert summary["metrics"]["success_rate"]["value"] == 0.0
    assert summary["metrics"]["episodes"] == 2


def _episode(scene, seed, successes, attempts, present, small_present, small_removed):
    return {"kind": "episode", "scene": scene, "scene_name": f"s{scene}", "seed": seed,
            "objects_initial": present, "objects_removed_by_success": successes, "attempts": attempts,
            "successes": successes, "cleared": successes == present,
            "size_classes_present": {"small": small_present, "medium": present - small_present, "large": 0},
            "size_classes_removed": {"small": small_removed, "medium": successes - small_removed, "large": 0}}


def _two_episodes():
    return [
        *[{"kind": "attempt", "outcome": o} for o in ["success"] * 6 + ["success"] * 2 + ["empty_close"] * 2],
        _episode(0, 0, successes=6, attempts=6, present=6, small_present=5, small_removed=5),
        _episode(1, 0, successes=2, attempts=4, present=6, small_present=6, small_removed=2),
    ]


def test_metrics_follow_their_definitions():
    m = compute_metrics(_two_episodes())
    assert m["success_rate"]["value"] == pytest.approx(8 / 10)
    assert m["completion_rate"]["value"] == pytest.approx(1 / 2)
    assert m["declutter_rate"]["value"] == pytest.approx(8 / 12)
    assert m["small_object_success"]["value"] == pytest.approx(7 / 11)
    assert m["per_scene"]["s1"] == {"successes": 2, "attempts": 4, "episodes": 1, "cleared": 0}
    assert m["outcomes"] == {"empty_close": 2, "success": 8}


def test_summary_tables_and_compare_count_through_one_metric_table():
    rows = _two_episodes()
    m = compute_metrics(rows)
    episodes = [r for r in rows if r["kind"] == "episode"]
    rates = {name for name, value in m.items() if isinstance(value, dict) and "numerator" in value}
    assert rates == {metric.name for metric in METRICS}
    assert set(m["size_class_success"]) == {metric.name for metric in SIZE_CLASS_METRICS}
    for metric in (*METRICS, *SIZE_CLASS_METRICS):
        counts = [metric.count(e) for e in episodes]
        assert metric.rate(m) == Rate(sum(n for n, _ in counts), sum(d for _, d in counts))
    assert compare.METRICS == tuple(metric.name for metric in METRICS)
    units = compare.unit_counts(rows)
    assert [Rate(int(n), int(d)) for n, d in zip(*units.totals())] == [metric.rate(m) for metric in METRICS]
    table = results_table([("p", m)])
    for metric in TABLE_METRICS:
        assert f"| **{metric.label}** | {metric.rate(m).text()} |" in table
    assert "| **medium objects removed** | 100.0% (1/1) |" in table
    assert "| **large objects removed** | n/a (0/0) |" in table


def test_an_unfinished_episode_counts_in_no_rate():
    rows = _two_episodes() + [{"kind": "attempt", "outcome": "empty_close"}]  # a crash mid-episode
    m, finished = compute_metrics(rows), compute_metrics(_two_episodes())
    for metric in (*METRICS, *SIZE_CLASS_METRICS):
        assert metric.rate(m) == metric.rate(finished)
    assert m["outcomes"]["empty_close"] == 3 and m["attempts"] == 11


def test_show_recomputes_from_rows(one_scene_run):
    out, _, summary = one_scene_run
    assert load_summary(out)["metrics"] == summary["metrics"]
    with pytest.raises(ConfigError, match="episodes.jsonl"):
        load_summary(out / "nowhere")
