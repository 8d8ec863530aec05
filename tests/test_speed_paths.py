"""The fast paths of issue 15 give the answers of the paths they replace: lazy IK picks the grasp the
full filter picks, and ``--jobs 2`` writes the rows of a serial run (timings aside), in its order."""

from __future__ import annotations

import json

import numpy as np
import pytest

from grasp_bench.config import BenchConfig, with_overrides
from grasp_bench.protocol.jobs import run_suite_jobs
from grasp_bench.protocol.runner import EPISODES_FILE, RunConfig, read_rows, run_suite
from grasp_bench.protocol.worker import PolicySpec

FAST_BENCH = with_overrides(BenchConfig(), {"executor.mode": "floating", "sensor.noise": "ideal",
                                            "protocol.max_attempts": 2})
CONFIG = RunConfig(policy="antipodal", seeds=(0, 1), scenes=(0,), bench=FAST_BENCH)


def _without_timing(rows):
    return [{k: v for k, v in r.items() if k != "timing"} for r in rows]


@pytest.fixture(scope="module")
def serial(tmp_path_factory):
    """A serial run of one scene x two seeds, to compare the parallel runs with."""
    out = tmp_path_factory.mktemp("serial") / "run"
    summary = run_suite(PolicySpec("antipodal"), CONFIG, out)
    return out, summary


def test_two_jobs_write_the_rows_of_a_serial_run_in_its_order(serial, tmp_path):
    out, summary = serial
    parallel = run_suite_jobs(PolicySpec("antipodal"), CONFIG, tmp_path / "jobs", 2)
    rows = read_rows(tmp_path / "jobs" / EPISODES_FILE)
    assert _without_timing(rows) == _without_timing(read_rows(out / EPISODES_FILE))
    assert [(r["scene"], r["seed"]) for r in rows if r["kind"] == "episode"] == [(0, 0), (0, 1)]
    assert parallel["metrics"] == summary["metrics"]
    assert json.loads((tmp_path / "jobs" / "run.json").read_text()) == json.loads((out / "run.json").read_text())


def test_evaluate_jobs_2_writes_the_serial_rows(serial, tmp_path):
    from grasp_bench.cli import main

    out = tmp_path / "cli"
    assert main(["evaluate", "--policy", "antipodal", "--scenes", "0", "--seeds", "0", "1", "--executor", "floating",
                 "--noise", "ideal", "--set", "protocol.max_attempts=2", "--quiet", "--jobs", "2",
                 "--out", str(out)]) == 0
    assert _without_timing(read_rows(out / EPISODES_FILE)) == _without_timing(read_rows(serial[0] / EPISODES_FILE))


def test_jobs_resume_keeps_the_finished_episodes_and_runs_the_rest(serial, tmp_path):
    rows = read_rows(serial[0] / EPISODES_FILE)
    out = tmp_path / "resumed"
    out.mkdir()
    end = next(i for i, r in enumerate(rows) if r["kind"] == "episode")
    (out / EPISODES_FILE).write_text("".join(json.dumps(r, sort_keys=True) + "\n" for r in rows[: end + 1]))
    (out / "run.json").write_text((serial[0] / "run.json").read_text())
    run_suite_jobs(PolicySpec("antipodal"), CONFIG, out, 2, resume=True)
    assert _without_timing(read_rows(out / EPISODES_FILE)) == _without_timing(rows)


def test_an_unknown_policy_in_the_workers_writes_nothing(tmp_path):
    from grasp_bench.errors import GraspBenchError

    config = RunConfig(policy="no_such_policy", seeds=(0,), scenes=(0,), bench=FAST_BENCH)
    with pytest.raises(GraspBenchError):
        run_suite_jobs(PolicySpec("no_such_policy"), config, tmp_path / "out", 2)
    assert not (tmp_path / "out").exists()


@pytest.mark.parametrize("count_all", [True, False])
def test_lazy_ik_picks_the_candidate_and_joint_angles_of_the_full_filter(count_all):
    from grasp_bench.grasp import GraspSet
    from grasp_bench.robot.config import ExecutorConfig
    from grasp_bench.robot.description import load_fr3
    from grasp_bench.robot.executor import GraspFilter, R_GRASP_TCP
    from grasp_bench.robot.kinematics import FR3Kinematics

    description = load_fr3()
    grasp_filter = GraspFilter(ExecutorConfig(), FR3Kinematics(description), np.eye(4), count_all=count_all)
    rng = np.random.default_rng(0)
    rows = []
    for k in range(12):  # top-down grasps over the table, a few tilted, ranked by score
        R = np.diag([1.0, -1.0, -1.0]) @ R_GRASP_TCP.T
        tilt = rng.normal(0, 0.3, 3)
        c, s = np.cos(tilt[0]), np.sin(tilt[0])
        R = np.array([[1, 0, 0], [0, c, -s], [0, s, c]]) @ R
        t = (0.45 + 0.1 * rng.random(), 0.2 * rng.random() - 0.1, 0.02)
        rows.append([1.0 - 0.01 * k, 0.03, 0.02, 0.02, *R.ravel(), *t, 0])
    grasps = GraspSet(np.array(rows))
    args = (grasps, np.eye(4), description.fingertip_below_tcp_m, 2 * description.finger_max_m)
    best, n = grasp_filter.best(*args, seed=3)
    full = grasp_filter.candidates(*args, seed=3)
    assert best is not None and full
    assert best.rank == full[0].rank
    np.testing.assert_array_equal(best.q_grasp, full[0].q_grasp)
    np.testing.assert_array_equal(best.q_pregrasp, full[0].q_pregrasp)
    np.testing.assert_array_equal(best.T_world_tcp, full[0].T_world_tcp)
    assert n == len(full) if count_all else n >= len(full)


def test_ctrl_c_with_jobs_keeps_whole_episodes_in_order_and_resume_finishes(tmp_path):
    import os
    import signal
    import subprocess
    import sys
    import time

    out = tmp_path / "run"
    argv = [sys.executable, "-m", "grasp_bench.cli", "evaluate", "--policy", "antipodal", "--scenes", "0", "1",
            "--seeds", "0", "1", "--executor", "floating", "--noise", "ideal", "--set", "protocol.max_attempts=2",
            "--quiet", "--jobs", "2", "--out", str(out)]
    # cwd: not the checkout, which would shadow the installed package under `python -m`
    process = subprocess.Popen(argv, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True, cwd=tmp_path)
    deadline = time.monotonic() + 240
    while time.monotonic() < deadline and process.poll() is None:
        rows_path = out / EPISODES_FILE
        if rows_path.exists() and any(r["kind"] == "episode" for r in read_rows(rows_path)):
            break
        time.sleep(0.2)
    process.send_signal(signal.SIGINT)
    process.communicate(timeout=60)
    rows = read_rows(out / EPISODES_FILE)
    episodes = [(r["scene"], r["seed"]) for r in rows if r["kind"] == "episode"]
    assert episodes == [(0, 0), (0, 1), (1, 0), (1, 1)][: len(episodes)] and episodes
    assert rows[-1]["kind"] == "episode"  # whole episodes only
    resumed = subprocess.run([*argv, "--resume"], capture_output=True, text=True, env={**os.environ}, cwd=tmp_path)
    assert resumed.returncode == 0, resumed.stderr
    rows = read_rows(out / EPISODES_FILE)
    assert [(r["scene"], r["seed"]) for r in rows if r["kind"] == "episode"] == [(0, 0), (0, 1), (1, 0), (1, 1)]
