"""A grounder behind a process boundary with a time limit (grounding.worker, envs.grounded): a hung
``ground()`` costs its trial, and the restarted grounder goes on at the episode's seed."""

from __future__ import annotations

import functools
import time
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest

import grasp_bench  # noqa: F401  (registers the envs)
from grasp_bench.config import resolve
from grasp_bench.envs.grounded import grounder_seed
from grasp_bench.errors import ConfigError
from grasp_bench.grounding.base import GroundingResult
from grasp_bench.grounding.oracle import OracleGrounder
from grasp_bench.grounding.prompt import GroundingPrompt
from grasp_bench.grounding.worker import GrounderTimeout, GrounderWorker
from grasp_bench.observation import CameraIntrinsics, Observation
from grasp_bench.policies.registry import make_policy
from grasp_bench.protocol.runner import RunConfig, env_reset_seed, run_episode

LIMIT_S = 1.0


class _HangsOnce:
    """The oracle, except that the first ``ground()`` of a test hangs (a marker file, which a restarted
    worker sees too, says it already did); ``detail`` names the seed of the last ``reset``."""

    name, requires_privileged = "hangs_once", True

    def __init__(self, marker: str):
        self.marker, self.seed = Path(marker), None

    def reset(self, seed):
        self.seed = seed

    def ground(self, prompt, observation):
        if not self.marker.exists():
            self.marker.write_text("hung once")
            time.sleep(60.0)  # far past LIMIT_S: the worker is killed long before
        return GroundingResult(OracleGrounder().ground(prompt, observation).mask, f"seed {self.seed}")


def _duck_frame() -> Observation:
    segmentation = np.zeros((12, 16), np.int32)
    segmentation[3:8, 4:10] = 1
    privileged = {"segmentation": segmentation, "piece_segmentation": np.where(segmentation == 1, 0, -1),
                  "object_names": {0: "orange_duck"}, "object_parts": {0: []}}
    return Observation(depth=np.full((12, 16), 0.5, np.float32), rgb=np.zeros((12, 16, 3), np.uint8),
                       intrinsics=CameraIntrinsics(width=16, height=12, fx=15.0, fy=15.0, cx=7.5, cy=5.5),
                       T_world_camera=np.eye(4), privileged=privileged)


def test_a_call_past_the_limit_stops_the_worker_and_the_next_call_runs_at_the_same_seed(tmp_path):
    worker = GrounderWorker(functools.partial(_HangsOnce, str(tmp_path / "hung")), LIMIT_S)
    prompt, frame = GroundingPrompt("the orange duck", "orange_duck"), _duck_frame()
    try:
        assert worker.requires_privileged  # the grounder's own, sent back once it was built
        worker.reset(7)
        t0 = time.monotonic()
        with pytest.raises(GrounderTimeout, match=r"ground\(\) ran past the 1 s limit \(--grounder-timeout"):
            worker.ground(prompt, frame)
        assert time.monotonic() - t0 < 10.0  # stopped at the limit, not after the 60 s sleep
        answer = worker.ground(prompt, frame)  # a fresh process, reset with seed 7 before it grounds
        assert answer.detail == "seed 7"
        assert np.array_equal(answer.mask, frame.privileged["segmentation"] == 1)
    finally:
        worker.close()


def test_a_hung_grounder_is_a_grounding_failure_naming_the_limit_and_the_next_trial_grounds(tmp_path):
    config = RunConfig(policy="antipodal", seeds=(0, 1), bench=resolve(suite="part-grounding"))
    env = gym.make("GroundedGrasp-Part-v0", config=config.bench.to_dict(), max_episode_steps=-1)
    policy = make_policy("antipodal")
    try:  # as a registered grounder run with grounder_timeout_s would be built
        env.unwrapped.grounder = GrounderWorker(functools.partial(_HangsOnce, str(tmp_path / "hung")), LIMIT_S)
        rows = [row for seed in (0, 1) for row in run_episode(env, policy, config, 2, seed)]
        restarted = env.unwrapped.grounder._process.pid
        env.reset(seed=0, options={"scene": 2})
        assert env.unwrapped.grounder._process.pid == restarted  # a new episode keeps the grounder's process
    finally:
        env.close()
    assert env.unwrapped.grounder._process is None  # closing the env stops it
    attempts = [r for r in rows if r["kind"] == "attempt"]
    assert attempts[0]["outcome"] == "grounding_failed" and attempts[0]["failed_phase"] == "grounding"
    assert attempts[0]["detail"].startswith("the grounder timed out: ground() ran past the 1 s limit")
    assert "--grounder-timeout" in attempts[0]["detail"] and "grounder_timeout_s" in attempts[0]["detail"]
    assert attempts[1]["outcome"] != "grounding_failed", attempts[1]["detail"]
    reset_seed = env_reset_seed("part-grounding", 2, 1)
    assert attempts[1]["grounding"]["detail"] == f"seed {grounder_seed(reset_seed, 2)}"  # the episode's seed
    assert [r["grounding_failed"] for r in rows if r["kind"] == "episode"] == [True, False]


@pytest.mark.parametrize("value", [0, -1.0, float("inf"), "soon", True])
def test_a_bad_grounder_timeout_names_the_keyword_and_the_flag(value):
    with pytest.raises(ConfigError, match=r"grounder_timeout_s \(--grounder-timeout\) must be"):
        gym.make("GroundedGrasp-Part-v0", grounder_timeout_s=value)


def test_the_grounder_timeout_is_a_cli_flag_recorded_with_the_grounding_settings(tmp_path):
    import json

    from grasp_bench import cli
    from grasp_bench.protocol.runner import EPISODES_FILE, RUN_JSON, read_rows

    out = tmp_path / "run"
    code = cli.main(["evaluate", "--policy", "antipodal", "--suite", "part-grounding", "--scenes", "2", "--seeds", "0",
                     "--grounder-timeout", "30", "--out", str(out), "--quiet"])
    assert code == 0
    recorded = json.loads((out / RUN_JSON).read_text())["config"]["grounding"]
    assert recorded == {"grounder": "oracle", "grounder_options": {}, "fallback": "none", "grounder_timeout_s": 30.0}
    attempt = next(r for r in read_rows(out / EPISODES_FILE) if r["kind"] == "attempt")
    assert attempt["grounding"]["grounder"] == "oracle" and attempt["outcome"] != "grounding_failed"
