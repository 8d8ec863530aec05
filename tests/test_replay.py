"""Replaying an attempt: rows that carry their grasps, and `grasp-bench replay` reproducing them."""

import json
from pathlib import Path

import numpy as np
import pytest

from grasp_bench.cli import main
from grasp_bench.config import BenchConfig, with_overrides
from grasp_bench.errors import ConfigError, ResultsError
from grasp_bench.grasp import GraspSet
from grasp_bench.policies.registry import make_policy
from grasp_bench.protocol.replay import load_run_config, recorded_action, replay_episode
from grasp_bench.protocol.runner import EPISODES_FILE, RunConfig, read_rows, run_suite
from grasp_bench.recording.attempt_record import PHASES, decode_proposals, encode_proposals, top_ranked

COMMITTED = Path(__file__).resolve().parents[1] / "results" / "delicate" / "antipodal"


@pytest.fixture(scope="module")
def small_run(tmp_path_factory):
    """Scene 0, seed 0 of antipodal with two attempts (a slip, then a success)."""
    out = tmp_path_factory.mktemp("replay-run")
    bench = with_overrides(BenchConfig(), {"protocol.max_attempts": 2})
    run_suite(make_policy("antipodal"), RunConfig(policy="antipodal", seeds=(0,), scenes=(0,), bench=bench), out)
    return out


def _attempts(folder):
    return [r for r in read_rows(folder / EPISODES_FILE) if r["kind"] == "attempt"]


def test_proposals_round_trip_exactly_and_rebuild_the_examined_top():
    rng = np.random.default_rng(0)
    R = np.tile(np.eye(3), (40, 1, 1))
    grasps = GraspSet.from_components(rng.random(40), rng.random(40) * 0.08, 0.02, R, rng.random((40, 3)))
    grasps.array[[3, 7], 0] = grasps.array[5, 0]  # ties keep their order
    block = encode_proposals(grasps, top_ranked(grasps, 24))
    assert np.array_equal(decode_proposals(json.loads(json.dumps(block))).array, grasps.array[top_ranked(grasps, 24)])
    rebuilt = recorded_action({"outcome": "success", "n_proposed": 40, "proposals": block})
    assert len(rebuilt) == 40 and np.array_equal(top_ranked(rebuilt, 24), top_ranked(grasps, 24))
    assert np.array_equal(rebuilt.array[top_ranked(rebuilt, 24)], grasps.array[top_ranked(grasps, 24)])
    with pytest.raises(ResultsError, match="damaged"):
        decode_proposals({**block, "rows_f64_b64": "not base64!"})


def test_rows_carry_the_executed_grasp_the_phase_and_the_physics(small_run):
    slip, success = _attempts(small_run)
    assert (slip["outcome"], slip["failed_phase"], success["failed_phase"]) == ("slipped_during_lift", "lift", None)
    for row in (slip, success):
        grasp = row["grasp"]
        assert grasp["rank"] == row["grasp_rank"] and grasp["width_m"] == row["grasp_width_m"]
        T = np.asarray(grasp["T_world_grasp"])
        assert np.allclose(T[:3, :3] @ T[:3, :3].T, np.eye(3), atol=1e-5) and 0.2 < T[0, 3] < 0.9  # on the table
        assert row["proposals"]["count"] == 24 and row["proposals"]["index"][0] == row["grasp_rank"]
        close = row["physics"]["contacts_at_close"]
        assert close["left"]["points"] > 0 and close["right"]["force_n"] > 0  # something between the pads
    # the slip: the object between the pads did not rise; the success: it rose past the threshold
    assert slip["physics"]["rise_after_lift_m"][str(slip["object_index"])] < 0.06
    assert success["physics"]["rise_after_hold_m"][str(success["object_index"])] > 0.06
    assert set(PHASES) >= {r["failed_phase"] for r in (slip,)}


def test_replay_from_the_rows_grasps_reproduces_every_field(small_run):
    result = replay_episode(small_run, 0, 0)
    assert result.source == "recorded grasps" and len(result.attempts) == 2
    assert result.reproduced, [a.differences for a in result.attempts]
    # the replayed rows are the recorded ones, field for field (timings aside)
    for a in result.attempts:
        assert {k: v for k, v in a.replayed.items() if k != "timing"} == {k: v for k, v in a.recorded.items()
                                                                           if k != "timing"}


def test_replay_of_one_attempt_and_by_the_policy(small_run):
    only_first = replay_episode(small_run, 0, 0, attempt=0, rerun_policy=True)
    assert only_first.source == "policy" and [a.attempt for a in only_first.attempts] == [0]
    assert only_first.reproduced, only_first.attempts[0].differences
    with pytest.raises(ConfigError, match="attempts 0..1"):
        replay_episode(small_run, 0, 0, attempt=5)
    with pytest.raises(ConfigError, match="no attempts of scene 3"):
        replay_episode(small_run, 3, 0)


def test_a_replay_that_differs_says_which_fields(small_run, tmp_path):
    copy = tmp_path / "run"
    copy.mkdir()
    for name in ("run.json", "summary.json"):
        (copy / name).write_text((small_run / name).read_text())
    rows = read_rows(small_run / EPISODES_FILE)
    rows[0]["outcome"] = "success"  # a tampered row
    (copy / EPISODES_FILE).write_text("".join(json.dumps(r) + "\n" for r in rows))
    result = replay_episode(copy, 0, 0, attempt=0)
    assert not result.reproduced and any(d.startswith("outcome:") for d in result.attempts[0].differences)


def test_old_rows_without_grasps_replay_through_the_policy(capsys):
    # results/delicate/antipodal predates the rows' grasps: its run config (summary.json format /1)
    # rebuilds the policy, which proposes the same grasps again.
    assert load_run_config(COMMITTED).policy == "antipodal"
    assert main(["replay", str(COMMITTED), "--scene", "0", "--seed", "0", "--attempt", "0"]) == 0
    out = capsys.readouterr().out
    assert "from the policy" in out and "attempt 0: recorded slipped_during_lift, replayed slipped_during_lift" in out
