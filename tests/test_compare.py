"""Checkpoint comparison: pairing, the paired bootstrap, verdicts, the refusal to compare, the CLI gate."""

from __future__ import annotations

import json
import random
import shutil

import numpy as np
import pytest

from grasp_bench.cli import main
from grasp_bench.config import BenchConfig, flatten
from grasp_bench.errors import ConfigError, GraspBenchError
from grasp_bench.grasp import GraspSet
from grasp_bench.policies.registry import make_policy
from grasp_bench.protocol.compare import (
    METRICS, BootstrapConfig, IncomparableResultsError, compare_results, load_result, paired_bootstrap,
    parse_gate, render_markdown, unit_counts,
)
from grasp_bench.cli.compare import EXIT_CANNOT_COMPARE, EXIT_OK, EXIT_WORSE
from grasp_bench.protocol.metrics import compute_metrics
from grasp_bench.protocol.runner import EPISODES_FILE, SUMMARY_JSON, RunConfig, read_rows, run_suite


class _NoGrasp:
    """A checkpoint that proposes nothing: every attempt fails, two per episode."""

    name = "no-grasp"
    requires_privileged = False

    def reset(self, seed):
        pass

    def plan(self, observation):
        return GraspSet.empty()


# Real runs on the same units and protocol: antipodal clears scene 3 under seeds 0 and 1 (6/6 each
# when this was written); the no-grasp policy fails twice per episode.
@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    root = tmp_path_factory.mktemp("compare")
    good, bad = root / "good", root / "bad"
    run_suite(make_policy("antipodal"), RunConfig(policy="antipodal", scenes=(3,), seeds=(0, 1)), good)
    run_suite(_NoGrasp(), RunConfig(policy="no-grasp", scenes=(3,), seeds=(0, 1)), bad)
    return good, bad


def _copy(src, dst, edit=None):
    shutil.copytree(src, dst)
    if edit is not None:
        summary = json.loads((dst / SUMMARY_JSON).read_text())
        edit(summary)
        (dst / SUMMARY_JSON).write_text(json.dumps(summary))
    return dst


# -- hand-written result folders (pure statistics) -------------------------------------------------
_SUMMARY = {
    "config": {"policy": "hand", "suite": "delicate", "seeds": [], "scenes": None, "noise": "fast",
               "camera": "d435_848x480", "executor_mode": "arm", "backend": "pybullet", "pile_size": 6,
               "checkpoint": None},
    "object_set": {"name": "delicate", "content_hash": "abc123"},
    "versions": {"grasp_bench": "0.1.0", "pybullet": "3.2.7", "git_commit": "c0ffee"},
}


def _episode(scene, seed, successes, attempts, small_present=4, small_removed=None):
    small_removed = min(successes, small_present) if small_removed is None else small_removed
    return {"kind": "episode", "scene": scene, "scene_name": f"delicate-{scene}", "seed": seed,
            "objects_initial": 6, "objects_removed_by_success": successes, "attempts": attempts,
            "successes": successes, "cleared": successes == 6,
            "size_classes_present": {"small": small_present, "medium": 6 - small_present, "large": 0},
            "size_classes_removed": {"small": small_removed, "medium": successes - small_removed, "large": 0}}


def _folder(path, episodes, policy="hand", **config):
    path.mkdir(parents=True)
    (path / EPISODES_FILE).write_text("".join(json.dumps(e) + "\n" for e in episodes))
    summary = json.loads(json.dumps(_SUMMARY))
    summary["config"].update({"policy": policy, "seeds": sorted({e["seed"] for e in episodes}), **config})
    (path / SUMMARY_JSON).write_text(json.dumps(summary))
    return path


def _varied(n_seeds=8, drop=0, rng_seed=0):
    """Episodes over 5 scenes x n_seeds with scene-to-scene and seed-to-seed variation."""
    rng = np.random.default_rng(rng_seed)
    out = []
    for scene in range(5):
        for seed in range(n_seeds):
            successes = int(np.clip(rng.integers(2, 7) - drop, 0, 6))
            out.append(_episode(scene, seed, successes, successes + int(rng.integers(1 if successes < 6 else 0, 3))))
    return out


# -- identical, worse, better ----------------------------------------------------------------------
def test_identical_results_show_no_difference_and_pass_the_gate(runs, tmp_path, capsys):
    good, _ = runs
    report = compare_results([good, good])
    for metric in METRICS:
        m = report["comparisons"][0]["metrics"][metric]
        assert m["verdict"] == "no detectable difference", metric
        assert m["difference"] == m["ci_low"] == m["ci_high"] == 0.0
    code = main(["compare", str(good), str(good), "--fail-if-worse", "success_rate",
                 "--report-md", str(tmp_path / "r.md"), "--report-json", str(tmp_path / "r.json")])
    assert code == EXIT_OK
    printed = capsys.readouterr().out
    assert "no detectable difference" in printed and "passed" in printed
    assert (tmp_path / "r.md").read_text() == printed
    assert json.loads((tmp_path / "r.json").read_text())["gate_failed"] is False


def test_a_clearly_worse_checkpoint_is_worse_and_fails_the_gate(runs, tmp_path, capsys):
    good, bad = runs
    report = compare_results([good, bad], gates=["success_rate"])
    success = report["comparisons"][0]["metrics"]["success_rate"]
    assert success["verdict"] == "worse" and success["ci_high"] < 0
    assert report["gate_failed"]
    assert main(["compare", str(good), str(bad), "--fail-if-worse", "success_rate:0.05",
                 "--report-json", str(tmp_path / "r.json")]) == EXIT_WORSE
    assert "**FAILED**" in capsys.readouterr().out
    # the other way round it is better, and a gate on the baseline's side does not fire
    assert main(["compare", str(bad), str(good), "--fail-if-worse", "success_rate"]) == EXIT_OK
    assert "**better**" in capsys.readouterr().out


def test_point_estimates_are_the_runs_own_metrics(runs):
    good, bad = runs
    report = compare_results([good, bad])
    for side, folder in (("baseline", good), ("candidate", bad)):
        recomputed = compute_metrics(read_rows(folder / EPISODES_FILE))
        for metric in METRICS:
            assert report["comparisons"][0]["metrics"][metric][side] == recomputed[metric]


def test_ratio_of_sums_not_mean_of_ratios(tmp_path):
    # baseline 1/1 and 0/9 per episode: ratio of sums 1/10, mean of ratios 1/2
    a = _folder(tmp_path / "a", [_episode(0, 0, 1, 1), _episode(0, 1, 0, 9)])
    b = _folder(tmp_path / "b", [_episode(0, 0, 1, 2), _episode(0, 1, 1, 2)])
    m = compare_results([a, b])["comparisons"][0]["metrics"]["success_rate"]
    assert m["baseline"]["value"] == pytest.approx(0.1) and m["difference"] == pytest.approx(0.4)


def test_a_drop_smaller_than_the_margin_is_worse_but_passes_a_margin_gate(tmp_path):
    # every episode goes from 6/6 to 5/7: a difference of -29 points with a CI of zero width
    base = [_episode(s, k, 6, 6) for s in range(5) for k in range(6)]
    cand = [_episode(s, k, 5, 7) for s in range(5) for k in range(6)]
    a, b = _folder(tmp_path / "a", base), _folder(tmp_path / "b", cand)
    report = compare_results([a, b], gates=["success_rate:0.05", "success_rate:0.3"])
    comp = report["comparisons"][0]
    assert comp["metrics"]["success_rate"]["verdict"] == "worse"
    assert [g["failed"] for g in comp["gates"]] == [True, False]


# -- the bootstrap ---------------------------------------------------------------------------------
def test_bootstrap_is_seeded_and_vectorised():
    a = unit_counts(_varied(rng_seed=1))
    b = unit_counts(_varied(rng_seed=2, drop=1))
    first = paired_bootstrap(a, b, BootstrapConfig(seed=3))
    assert paired_bootstrap(a, b, BootstrapConfig(seed=3)) == first
    other = paired_bootstrap(a, b, BootstrapConfig(seed=4))
    assert other["success_rate"]["ci_low"] != first["success_rate"]["ci_low"]
    assert other["success_rate"]["difference"] == first["success_rate"]["difference"]
    # a different resample count changes the interval only by Monte Carlo error
    small = paired_bootstrap(a, b, BootstrapConfig(resamples=2000, seed=3))
    assert small["success_rate"]["ci_low"] == pytest.approx(first["success_rate"]["ci_low"], abs=0.03)


def test_interval_width_shrinks_with_more_seeds():
    def width(n_seeds):
        m = paired_bootstrap(unit_counts(_varied(n_seeds, rng_seed=5)), unit_counts(_varied(n_seeds, rng_seed=6)))
        return m["success_rate"]["ci_high"] - m["success_rate"]["ci_low"]

    assert width(40) < 0.7 * width(8)


def test_pairing_ignores_row_order(runs, tmp_path):
    good, bad = runs
    shuffled = _copy(bad, tmp_path / "shuffled")
    lines = (shuffled / EPISODES_FILE).read_text().splitlines()
    random.Random(0).shuffle(lines)
    (shuffled / EPISODES_FILE).write_text("\n".join(lines) + "\n")
    assert compare_results([good, shuffled])["comparisons"][0]["metrics"] == \
        compare_results([good, bad])["comparisons"][0]["metrics"]
    # and pairs by (scene, seed), not by position: swapping two episodes' labels changes the answer
    a = _folder(tmp_path / "a", [_episode(0, 0, 6, 6), _episode(0, 1, 0, 2), _episode(0, 2, 3, 5)])
    b_rows = [_episode(0, 2, 3, 5), _episode(0, 0, 6, 6), _episode(0, 1, 0, 2)]
    b = _folder(tmp_path / "b", b_rows)
    m = compare_results([a, b])["comparisons"][0]["metrics"]["success_rate"]
    assert m["ci_low"] == m["ci_high"] == 0.0


def test_a_unit_twice_is_refused(tmp_path):
    a = _folder(tmp_path / "a", [_episode(0, 0, 6, 6), _episode(0, 0, 5, 6)])
    with pytest.raises(ConfigError, match="scene 0, seed 0.*twice"):
        load_result(a)


# -- refusals --------------------------------------------------------------------------------------
def _setting(section, name, value):
    """An edit of a summary: one setting of its config tree."""
    return lambda s: s["config"]["bench"][section].update({name: value})


@pytest.mark.parametrize("field, edit", [
    ("suite", _setting("scene", "suite", "pile")),
    ("seeds", lambda s: s["config"].update(seeds=[0, 1, 2])),
    ("object_set content hash", lambda s: s["object_set"].update(content_hash="deadbeef")),
    ("noise tier", _setting("sensor", "noise", "ideal")),
    ("camera", _setting("sensor", "camera", "graspnet_1280x720")),
    ("executor mode", _setting("executor", "mode", "floating")),
    ("backend", _setting("physics", "backend", "sapien")),
    ("grip force (N)", _setting("executor", "grip_force_n", 30.0)),
    ("executor.lift_height_m", _setting("executor", "lift_height_m", 0.15)),
    ("pybullet version", lambda s: s["versions"].update(pybullet="3.2.6")),
    ("grasp_bench version", lambda s: s["versions"].update(grasp_bench="9.9.9")),
])
def test_results_of_different_protocols_are_refused(runs, tmp_path, capsys, field, edit):
    good, bad = runs
    other = _copy(bad, tmp_path / "other", edit)
    with pytest.raises(IncomparableResultsError) as info:
        compare_results([good, other])
    assert info.value.field == field
    assert f"{field} differs" in str(info.value) and str(other) in str(info.value)
    assert main(["compare", str(good), str(other)]) == EXIT_CANNOT_COMPARE
    assert f"{field} differs" in capsys.readouterr().err


@pytest.mark.parametrize("path", sorted(flatten(BenchConfig())))
def test_every_setting_of_the_config_tree_must_agree(runs, tmp_path, path):
    good, bad = runs

    def edit(summary):
        *sections, name = path.split(".")
        node = summary["config"]["bench"]
        for section in sections:
            node = node[section]
        value = node[name]
        node[name] = (not value if isinstance(value, bool) else value + 1 if isinstance(value, (int, float))
                      else [v + 1 for v in value] if isinstance(value, list) else f"{value}-x")

    other = _copy(bad, tmp_path / "other", edit)
    with pytest.raises(IncomparableResultsError, match="differs"):
        compare_results([good, other])


def test_a_summary_without_a_newer_setting_reads_as_its_default(runs, tmp_path):
    good, bad = runs
    older = _copy(bad, tmp_path / "older", lambda s: s["config"]["bench"]["scene"].pop("pile_size"))
    assert compare_results([good, older])["comparisons"][0]["metrics"]


def test_a_summary_from_before_the_config_tree_compares_with_a_new_one(runs, tmp_path):
    good, bad = runs

    def flat(summary):  # the layout of summaries written before the tree: flat keys, some missing
        summary["config"].pop("bench")
        summary["config"].update(suite="delicate", noise="fast", camera="d435_848x480", executor_mode="arm",
                                 backend="pybullet", pile_size=6, object_set="delicate", grip_force_n=20.0)

    older = _copy(bad, tmp_path / "older", flat)
    assert compare_results([good, older])["comparisons"][0]["metrics"]
    ideal = _copy(bad, tmp_path / "ideal", lambda s: (flat(s), s["config"].update(noise="ideal")))
    with pytest.raises(IncomparableResultsError, match="noise tier differs"):
        compare_results([good, ideal])


def test_different_episodes_are_refused(tmp_path):
    a = _folder(tmp_path / "a", [_episode(0, 0, 6, 6), _episode(0, 1, 6, 6)])
    b = _folder(tmp_path / "b", [_episode(0, 0, 6, 6), _episode(1, 1, 6, 6)], seeds=[0, 1])
    with pytest.raises(IncomparableResultsError, match="scenes differs"):
        compare_results([a, b])
    c = _folder(tmp_path / "c", [_episode(0, 0, 6, 6)], seeds=[0, 1])  # an unfinished run
    with pytest.raises(IncomparableResultsError, match=r"\(scene, seed\) episodes differs: \[\(0, 1\)\]"):
        compare_results([a, c])


def test_a_new_commit_is_a_warning_not_a_refusal(runs, tmp_path):
    good, bad = runs
    other = _copy(bad, tmp_path / "other", lambda s: s["versions"].update(git_commit="0" * 40))
    comp = compare_results([good, other])["comparisons"][0]
    assert any("git commit differs" in w for w in comp["warnings"])


def test_runs_from_other_cpu_kernels_compare_with_a_note_that_says_so(runs, tmp_path):
    good, bad = runs
    here = json.loads((good / SUMMARY_JSON).read_text())["versions"]["cpu_kernels"]
    assert here and json.loads((bad / SUMMARY_JSON).read_text())["versions"]["cpu_kernels"] == here
    same = compare_results([good, bad])["comparisons"][0]["warnings"]
    assert not any("CPU kernels" in w for w in same)

    other_kernels = {**here, "torch": "DEFAULT" if here.get("torch") != "DEFAULT" else "AVX2"}
    other = _copy(bad, tmp_path / "other", lambda s: s["versions"].update(cpu_kernels=other_kernels))
    report = compare_results([good, other])
    (note,) = [w for w in report["comparisons"][0]["warnings"] if "CPU kernels" in w]
    assert "CPU kernels differ" in note and repr(other_kernels) in note and "one machine" in note
    assert "CPU kernels differ" in render_markdown(report)

    unrecorded = _copy(bad, tmp_path / "unrecorded", lambda s: s["versions"].pop("cpu_kernels"))
    (note,) = [w for w in compare_results([good, unrecorded])["comparisons"][0]["warnings"] if "CPU kernels" in w]
    assert note.startswith("the candidate does not record its CPU kernels")


def test_missing_or_unfinished_folders_are_clear_errors(runs, tmp_path, capsys):
    good, _ = runs
    with pytest.raises(ConfigError, match="does not exist"):
        compare_results([good, tmp_path / "nowhere"])
    assert main(["compare", str(good), str(tmp_path / "nowhere")]) == EXIT_CANNOT_COMPARE
    assert "nowhere does not exist" in capsys.readouterr().err
    unfinished = _copy(good, tmp_path / "unfinished")
    (unfinished / SUMMARY_JSON).unlink()
    with pytest.raises(ConfigError, match="--resume"):
        compare_results([good, unfinished])
    with pytest.raises(ConfigError, match="at least one candidate"):
        compare_results([good])


def test_gate_specs_are_checked(capsys, runs):
    assert parse_gate("success_rate:0.05").margin == pytest.approx(0.05)
    assert parse_gate("declutter_rate").margin == 0.0
    for bad in ("succes_rate", "success_rate:five", "success_rate:1.5"):
        with pytest.raises(GraspBenchError):
            parse_gate(bad)
    good, _ = runs
    assert main(["compare", str(good), str(good), "--fail-if-worse", "speed"]) == EXIT_CANNOT_COMPARE
    assert "unknown metric 'speed'" in capsys.readouterr().err


def test_compare_evaluates_policies_first(tmp_path, capsys):
    code = main(["compare", "--policy", "random", "--policy-arg", "num_grasps=10", "--policy", "random",
                 "--policy-arg", "num_grasps=10", "--scenes", "0", "--seeds", "0", "--out", str(tmp_path),
                 "--grip-force", "25", "--pile-size", "4", "--fail-if-worse", "success_rate"])
    assert code == EXIT_OK
    assert sorted(p.name for p in tmp_path.iterdir()) == ["0-random", "1-random"]
    for folder in tmp_path.iterdir():  # every setting reaches the runs compare makes
        bench = json.loads((folder / SUMMARY_JSON).read_text())["config"]["bench"]
        assert bench["executor"]["grip_force_n"] == 25.0 and bench["scene"]["pile_size"] == 4
    assert "no detectable difference" in capsys.readouterr().out
    assert main(["compare", "--policy", "random", "--scenes", "0", "--seeds", "0"]) == EXIT_CANNOT_COMPARE
    assert "--out" in capsys.readouterr().err
