"""Replaying an attempt: rows that carry their grasps, and `grasp-bench replay` reproducing them."""

import json
from pathlib import Path

import numpy as np
import pytest

from grasp_bench.cli import main
from grasp_bench.errors import ConfigError, ResultsError
from grasp_bench.grasp import GraspSet
from grasp_bench.protocol.replay import load_run_config, recorded_action, replay_episode
from grasp_bench.protocol.runner import EPISODES_FILE, read_rows
from grasp_bench.recording.attempt_record import PHASES, decode_proposals, encode_proposals, top_ranked

COMMITTED = Path(__file__).resolve().parents[1] / "results" / "delicate" / "antipodal"


def _attempts(folder):
    return [r for r in read_rows(folder / EPISODES_FILE) if r["kind"] == "attempt"]


def _tampered_copy(run: Path, out: Path, field: str, value, summary: dict | None = None) -> Path:
    """``run`` copied to ``out`` with ``field`` of its first attempt row set to ``value`` (and summary.json
    replaced by ``summary`` when given)."""
    out.mkdir()
    (out / "run.json").write_text((run / "run.json").read_text())
    (out / "summary.json").write_text(json.dumps(summary) if summary is not None else (run / "summary.json").read_text())
    rows = read_rows(run / EPISODES_FILE)
    next(r for r in rows if r["kind"] == "attempt")[field] = value
    (out / EPISODES_FILE).write_text("".join(json.dumps(r) + "\n" for r in rows))
    return out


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


def test_rows_carry_the_executed_grasp_the_phase_and_the_physics(antipodal_two_attempts):
    rows = _attempts(antipodal_two_attempts)
    assert len(rows) == 2 and "success" in {r["outcome"] for r in rows}  # antipodal lifts one of its first two
    for row in rows:
        grasp = row["grasp"]
        assert grasp["rank"] == row["grasp_rank"] and grasp["width_m"] == row["grasp_width_m"]
        T = np.asarray(grasp["T_world_grasp"])
        assert np.allclose(T[:3, :3] @ T[:3, :3].T, np.eye(3), atol=1e-5) and 0.2 < T[0, 3] < 0.9  # on the table
        assert row["proposals"]["count"] == 24 and row["proposals"]["index"][0] == row["grasp_rank"]
        close = row["physics"]["contacts_at_close"]
        assert close["left"]["points"] > 0 and close["right"]["force_n"] > 0  # something between the pads
        physics = row["physics"]
        if row["outcome"] == "success":  # it rose past the threshold and stayed up through the hold
            assert row["failed_phase"] is None
            assert physics["rise_after_hold_m"][str(row["object_index"])] > 0.06
        else:  # a failure names its phase; one in the lift means the object between the pads stayed low
            assert row["failed_phase"] in PHASES
            if row["failed_phase"] == "lift" and row["object_index"] is not None:
                assert physics["rise_after_lift_m"][str(row["object_index"])] < 0.06


def test_replay_from_the_rows_grasps_reproduces_every_field(antipodal_two_attempts):
    result = replay_episode(antipodal_two_attempts, 0, 0)
    assert result.source == "recorded grasps" and len(result.attempts) == 2
    assert result.reproduced, [a.differences for a in result.attempts]
    # the replayed rows are the recorded ones, field for field (timings aside)
    for a in result.attempts:
        assert {k: v for k, v in a.replayed.items() if k != "timing"} == {k: v for k, v in a.recorded.items()
                                                                           if k != "timing"}


def test_replay_of_one_attempt_and_by_the_policy(antipodal_two_attempts):
    only_first = replay_episode(antipodal_two_attempts, 0, 0, attempt=0, rerun_policy=True)
    assert only_first.source == "policy" and [a.attempt for a in only_first.attempts] == [0]
    assert only_first.reproduced, only_first.attempts[0].differences
    with pytest.raises(ConfigError, match="attempts 0..1"):
        replay_episode(antipodal_two_attempts, 0, 0, attempt=5)
    with pytest.raises(ConfigError, match="no attempts of scene 3"):
        replay_episode(antipodal_two_attempts, 3, 0)


def test_a_replay_that_differs_says_which_fields(antipodal_two_attempts, tmp_path):
    first = _attempts(antipodal_two_attempts)[0]["outcome"]
    copy = _tampered_copy(antipodal_two_attempts, tmp_path / "run", "outcome",
                          "empty_close" if first == "success" else "success")
    result = replay_episode(copy, 0, 0, attempt=0)
    assert not result.reproduced and any(d.startswith("outcome:") for d in result.attempts[0].differences)


def test_old_rows_without_grasps_replay_through_the_policy(capsys):
    # results/delicate/antipodal predates the rows' grasps: its run config (summary.json format /1)
    # rebuilds the policy, which proposes the same grasps again. Its physics is bit-exact only on the CPU
    # kernels it was recorded on (not recorded then), so the check here is the policy's side of the row.
    assert load_run_config(COMMITTED).policy == "antipodal"
    result = replay_episode(COMMITTED, 0, 0, attempt=0)
    assert result.source == "policy" and result.recorded_kernels is None and result.same_kernels is None
    assert result.recorded_grids is None and not result.same_grids  # made before the command grids
    proposed = {"n_proposed", "grasp_rank", "grasp_width_m"}
    assert proposed <= set(result.attempts[0].recorded)
    assert not [d for d in result.attempts[0].differences if d.split(":")[0] in proposed]
    code = main(["replay", str(COMMITTED), "--scene", "0", "--seed", "0", "--attempt", "0"])
    out = capsys.readouterr().out
    assert "from the policy" in out and "attempt 0: recorded slipped_during_lift, replayed " in out
    assert code == (0 if result.reproduced else 1)
    assert result.reproduced or "before the executor put its commands on grids" in out  # a difference is explained


def test_a_replay_names_the_cpu_kernels_of_the_recording_and_of_this_machine(antipodal_two_attempts, tmp_path,
                                                                              capsys):
    from grasp_bench.protocol.provenance import cpu_kernels

    summary = json.loads((antipodal_two_attempts / "summary.json").read_text())
    assert summary["versions"]["cpu_kernels"] == cpu_kernels() and cpu_kernels()["torch"]
    result = replay_episode(antipodal_two_attempts, 0, 0, attempt=0)
    assert result.same_kernels is True and result.reproduced
    # the same rows said to come from other kernels, and tampered: the difference is put down to the machine
    summary["versions"]["cpu_kernels"] = {**cpu_kernels(), "torch": "SOME_OTHER_ISA"}
    copy = _tampered_copy(antipodal_two_attempts, tmp_path / "run", "detail", "tampered", summary)
    assert main(["replay", str(copy), "--scene", "0", "--seed", "0", "--attempt", "0"]) == 1
    out = capsys.readouterr().out
    assert "SOME_OTHER_ISA" in out and "need not be a defect" in out


def test_a_replay_of_a_run_from_before_the_command_grids_says_so(antipodal_two_attempts, tmp_path, capsys):
    from grasp_bench.protocol.provenance import command_grids

    summary = json.loads((antipodal_two_attempts / "summary.json").read_text())
    assert summary["versions"]["command_grids"] == command_grids() == {"ik_answer_rad": 1e-7, "opening_m": 1e-5}
    assert replay_episode(antipodal_two_attempts, 0, 0, attempt=0).same_grids
    del summary["versions"]["command_grids"]
    copy = _tampered_copy(antipodal_two_attempts, tmp_path / "run", "detail", "tampered", summary)
    (copy / "run.json").unlink(missing_ok=True)  # the grids are looked up in run.json too
    result = replay_episode(copy, 0, 0, attempt=0)
    assert result.recorded_grids is None and not result.same_grids
    assert main(["replay", str(copy), "--scene", "0", "--seed", "0", "--attempt", "0"]) == 1
    out = capsys.readouterr().out
    assert "before the executor put its commands on grids" in out and "need not be a defect" in out
