"""Fault injection on result folders (issue 13): nothing a user types, and no policy fault, destroys
finished results or leaves a folder that blocks the corrected command.

Every run here uses the floating hand, the ideal sensor and at most two attempts per episode, so each
finishes in seconds."""

import argparse
import json
import os
import random
import re
import shutil
import signal
import subprocess
import sys

import pytest

from grasp_bench.cli import main
from grasp_bench.config import BenchConfig, with_overrides
from grasp_bench.errors import ResultsError
from grasp_bench.grasp import GraspSet
from grasp_bench.protocol import runner
from grasp_bench.protocol.compare import load_result
from grasp_bench.protocol.runner import EPISODES_FILE, RUN_JSON, SUMMARY_JSON, RunConfig, read_rows, run_suite
from helpers import write_plugin_distribution

FAST = ["--executor", "floating", "--noise", "ideal", "--set", "protocol.max_attempts=2", "--quiet"]
FAST_BENCH = with_overrides(BenchConfig(), {"executor.mode": "floating", "sensor.noise": "ideal",
                                            "protocol.max_attempts": 2})


def _snapshot(folder):
    return {p.name: p.read_bytes() for p in sorted(folder.iterdir())}


def _without_timing(rows):
    return [{k: v for k, v in r.items() if k != "timing"} for r in rows]


def _one_error_line(capsys) -> str:
    err = capsys.readouterr().err
    assert "Traceback" not in err and len(err.strip().splitlines()) == 1, err
    return err


@pytest.fixture(scope="module")
def finished(tmp_path_factory):
    """A finished two-scene run of the random policy, to copy and attack."""
    out = tmp_path_factory.mktemp("finished") / "run"
    assert main(["evaluate", "--policy", "random", "--scenes", "0", "1", "--seeds", "0", *FAST, "--out", str(out)]) == 0
    return out


@pytest.fixture
def run_copy(finished, tmp_path):
    out = tmp_path / "run"
    shutil.copytree(finished, out)
    return out


BAD_ARGUMENTS = [
    (["--noise", "bogus"], "noise tier"),
    (["--camera", "webcam"], "camera preset"),
    (["--executor", "teleport"], "executor mode"),
    (["--backend", "mujoco"], "unknown backend"),
    (["--suite", "huge"], "unknown suite"),
    (["--scenes", "7"], "scenes 0..4"),
    (["--scenes", "-1"], "scenes 0..4"),
    (["--grip-force", "0"], "grip_force_n must be positive"),
    (["--grip-force", "-5"], "grip_force_n must be positive"),
    (["--grip-force", "nan"], "finite float"),
    (["--grip-force", "inf"], "finite float"),
    (["--policy", "antipodal", "--policy-arg", "friction_coef=inf"], "option friction_coef='inf'"),
    (["--suite", "pile", "--pile-size", "0"], "pile_size"),
    (["--suite", "pile", "--pile-size", "100"], "between 1 and 36"),
    (["--suite", "pile", "--object-set", "nowhere"], "no object set 'nowhere'"),
    (["--suite", "pile", "--scenes", "-2"], "pile scenes are indices >= 0"),
]


def _evaluate(out, *extra):
    # the settings under test come last, so they replace FAST's where both set one
    return main(["evaluate", "--policy", "random", "--seeds", "0", "--executor", "floating", "--quiet",
                 "--set", "protocol.max_attempts=2", *extra, "--out", str(out)])


@pytest.mark.parametrize("bad, message", BAD_ARGUMENTS, ids=[" ".join(b) for b, _ in BAD_ARGUMENTS])
def test_a_typo_with_overwrite_leaves_a_finished_run_byte_for_byte(bad, message, run_copy, capsys):
    before = _snapshot(run_copy)
    assert _evaluate(run_copy, "--overwrite", *bad) == 1
    assert message in _one_error_line(capsys)
    assert _snapshot(run_copy) == before


@pytest.mark.parametrize("bad, message", BAD_ARGUMENTS[:6], ids=[" ".join(b) for b, _ in BAD_ARGUMENTS[:6]])
def test_a_bad_argument_writes_nothing_so_the_corrected_command_runs(bad, message, tmp_path, capsys):
    out = tmp_path / "new"
    assert _evaluate(out, "--scenes", "0", *bad) == 1
    assert message in _one_error_line(capsys)
    assert not out.exists()
    assert _evaluate(out, "--scenes", "0") == 0
    assert [r["kind"] for r in read_rows(out / EPISODES_FILE)][-1] == "episode"


def test_overwrite_moves_the_old_run_aside_once_the_new_one_started(run_copy, capsys):
    before = _snapshot(run_copy)
    assert _evaluate(run_copy, "--scenes", "2", "--overwrite") == 0
    assert {r["scene"] for r in read_rows(run_copy / EPISODES_FILE)} == {2}
    assert {name: (run_copy / f"{name}.old").read_bytes() for name in before} == before


@pytest.mark.parametrize("argv_extra, message", [
    (["--resume", "--overwrite"], "exclude each other"),
    (["--scenes", "0"], "--resume"),
])
def test_conflicting_flags_and_an_existing_folder_are_refused_untouched(argv_extra, message, run_copy, capsys):
    before = _snapshot(run_copy)
    assert _evaluate(run_copy, *argv_extra) == 1
    assert message in _one_error_line(capsys)
    assert _snapshot(run_copy) == before


def test_out_naming_a_file_is_one_line(tmp_path, capsys):
    target = tmp_path / "results.txt"
    target.write_text("mine")
    assert _evaluate(target, "--scenes", "0") == 1
    assert "is a file; pass a folder" in _one_error_line(capsys)
    assert target.read_text() == "mine"


@pytest.mark.skipif(os.geteuid() == 0, reason="root may write anywhere: a permission error cannot be staged")
def test_an_unwritable_out_is_one_line(tmp_path, capsys):
    locked = tmp_path / "locked"
    locked.mkdir(mode=0o500)
    assert _evaluate(locked / "run", "--scenes", "0") == 1
    assert "permission denied" in _one_error_line(capsys)


# -- resume -----------------------------------------------------------------------------------------
def _crashed(run_copy):
    """``run_copy`` as a crash in its second episode leaves it: no summary, half of scene 1's rows."""
    lines = (run_copy / EPISODES_FILE).read_text().splitlines(keepends=True)
    end_of_first = next(i for i, line in enumerate(lines) if '"kind": "episode"' in line)
    (run_copy / EPISODES_FILE).write_text("".join(lines[: end_of_first + 2]) + '{"kind": "att')
    for name in ("summary.json", "summary.md"):
        (run_copy / name).unlink()
    return run_copy


def test_a_crash_while_resume_rewrites_the_rows_keeps_every_finished_episode(run_copy, monkeypatch):
    crashed = _crashed(run_copy)
    before = (crashed / EPISODES_FILE).read_bytes()

    replace = os.replace

    def dies(src, dst):  # the process dies between writing the new rows file and renaming it
        if os.path.basename(dst) == EPISODES_FILE:
            raise KeyboardInterrupt
        replace(src, dst)

    monkeypatch.setattr(runner.os, "replace", dies)
    config = RunConfig(policy="random", scenes=(0, 1), seeds=(0,), bench=FAST_BENCH)
    from grasp_bench.policies.registry import make_policy

    with pytest.raises(KeyboardInterrupt):
        run_suite(make_policy("random", {}), config, crashed, resume=True)
    assert (crashed / EPISODES_FILE).read_bytes() == before


MISMATCHES = [
    (["--policy", "antipodal"], "policy was 'random', now 'antipodal'"),
    (["--noise", "fast"], "sensor.noise was 'ideal', now 'fast'"),
    (["--executor", "arm"], "executor.mode was 'floating', now 'arm'"),
    (["--seeds", "3"], "seeds was [0], now [3]"),
    (["--scenes", "1"], "scenes was [0, 1], now [1]"),
    (["--set", "executor.lift_height_m=0.2"], "executor.lift_height_m was"),
]


@pytest.mark.parametrize("change, message", MISMATCHES, ids=[" ".join(c) for c, _ in MISMATCHES])
def test_resume_refuses_a_run_with_other_arguments(change, message, run_copy, capsys):
    crashed = _crashed(run_copy)
    before = _snapshot(crashed)
    argv = ["evaluate", "--policy", "random", "--scenes", "0", "1", "--seeds", "0", *FAST]
    flag = change[0]
    if flag in argv and flag != "--set":  # replace the flag's value rather than add a second one
        i = argv.index(flag)
        end = i + 1
        while end < len(argv) and not argv[end].startswith("--"):
            end += 1
        argv[i:end] = change
    else:
        argv += change
    assert main([*argv, "--resume", "--out", str(crashed)]) == 1
    err = _one_error_line(capsys)
    assert message in err and "--overwrite" in err
    assert _snapshot(crashed) == before


def test_resume_of_a_folder_without_run_json_checks_the_rows(run_copy, capsys):
    crashed = _crashed(run_copy)
    (crashed / RUN_JSON).unlink()  # as an older version left a crashed run
    assert main(["evaluate", "--policy", "random", "--scenes", "1", "--seeds", "0", *FAST, "--resume",
                 "--out", str(crashed)]) == 1
    assert "holds (scene, seed) [(0, 0)]" in _one_error_line(capsys)


def test_resume_with_the_same_arguments_finishes_to_the_uninterrupted_rows(finished, run_copy):
    crashed = _crashed(run_copy)
    assert main(["evaluate", "--policy", "random", "--scenes", "0", "1", "--seeds", "0", *FAST, "--resume",
                 "--out", str(crashed)]) == 0
    assert _without_timing(read_rows(crashed / EPISODES_FILE)) == _without_timing(read_rows(finished / EPISODES_FILE))


KILLER = """
    import os, signal
    from grasp_bench.grasp import GraspSet
    class Killer:
        name = "killer"
        requires_privileged = False
        def __init__(self):
            self.calls = 0
        def reset(self, seed):
            pass
        def plan(self, observation):
            self.calls += 1
            if str(self.calls) == os.environ.get("KILL_AT_PLAN"):
                os.kill(os.getppid(), signal.SIGKILL)  # the policy runs in a worker: kill the evaluate process
            return GraspSet.empty()
"""


@pytest.mark.parametrize("kill_at_plan, rows_left", [(2, 1), (3, 3)])  # mid-episode; just after one ended
def test_sigkill_then_resume_gives_the_uninterrupted_rows(kill_at_plan, rows_left, tmp_path):
    plugin = tmp_path / "plugin"
    plugin.mkdir()
    write_plugin_distribution(plugin, "killerpolicy", "killer", "Killer", KILLER)

    def evaluate(out, *extra, kill=None):
        env = {**os.environ, "PYTHONPATH": str(plugin)}
        env.pop("KILL_AT_PLAN", None)
        if kill is not None:
            env["KILL_AT_PLAN"] = str(kill)
        argv = [sys.executable, "-m", "grasp_bench.cli", "evaluate", "--policy", "killer", "--scenes", "0", "1",
                *FAST, "--out", str(out), *extra]
        return subprocess.run(argv, env=env, capture_output=True, text=True, cwd=tmp_path)

    assert evaluate(tmp_path / "whole").returncode == 0
    killed = evaluate(tmp_path / "killed", kill=kill_at_plan)
    assert killed.returncode == -signal.SIGKILL
    assert len(read_rows(tmp_path / "killed" / EPISODES_FILE)) == rows_left
    resumed = evaluate(tmp_path / "killed", "--resume")
    assert resumed.returncode == 0, resumed.stderr
    whole, killed_rows = (read_rows(p / EPISODES_FILE) for p in (tmp_path / "whole", tmp_path / "killed"))
    assert _without_timing(killed_rows) == _without_timing(whole)


# -- readers ----------------------------------------------------------------------------------------
def test_show_and_compare_refuse_a_corrupt_line_mid_file(run_copy, capsys):
    lines = (run_copy / EPISODES_FILE).read_text().splitlines(keepends=True)
    lines[1] = '{"kind": "attempt", "outc\n'
    (run_copy / EPISODES_FILE).write_text("".join(lines))
    assert main(["show", str(run_copy)]) == 1
    assert "line 2 is not a result row" in _one_error_line(capsys)
    with pytest.raises(ResultsError, match="line 2"):
        load_result(run_copy)


def test_a_torn_last_line_is_still_dropped_silently(finished, run_copy, capsys):
    with open(run_copy / EPISODES_FILE, "a") as f:
        f.write('{"kind": "attempt", "sce')
    assert main(["show", "--json", str(run_copy)]) == 0
    shown = json.loads(capsys.readouterr().out)["random"]
    assert shown == json.loads((finished / SUMMARY_JSON).read_text())["metrics"]


def test_show_refuses_a_folder_without_a_finished_episode(tmp_path, capsys):
    (tmp_path / EPISODES_FILE).write_text("")
    (tmp_path / SUMMARY_JSON).write_text(json.dumps({"config": {"policy": "random", "seeds": [0]}}))
    assert main(["show", str(tmp_path)]) == 1
    assert "no finished episode" in _one_error_line(capsys)


# -- policy faults ----------------------------------------------------------------------------------
class _Fault:
    """A policy that does ``fault`` in ``where`` ("reset" or "plan"), and otherwise proposes nothing."""

    requires_privileged = False

    def __init__(self, where, fault):
        self.name, self.where, self.fault = "fault", where, fault

    def reset(self, seed):
        if self.where == "reset":
            self.fault()

    def plan(self, observation):
        if self.where == "plan":
            self.fault()
        return GraspSet.empty()


def _raise(exc):
    def fault():
        raise exc
    return fault


@pytest.mark.parametrize("where, fault, detail", [
    ("reset", _raise(RuntimeError("no weights on this GPU")), "reset() raised RuntimeError: no weights on this GPU"),
    ("reset", lambda: sys.exit(3), "reset() raised SystemExit: 3"),
    ("plan", lambda: sys.exit(3), "SystemExit: 3"),
])
def test_policy_faults_are_failed_attempts_and_the_run_goes_on(where, fault, detail, tmp_path):
    config = RunConfig(policy="fault", scenes=(0, 1), bench=FAST_BENCH)
    summary = run_suite(_Fault(where, fault), config, tmp_path)
    attempts = [r for r in read_rows(tmp_path / EPISODES_FILE) if r["kind"] == "attempt"]
    assert len(attempts) == 4 and {r["outcome"] for r in attempts} == {"policy_error"}
    assert {r["detail"] for r in attempts} == {detail} and "Traceback" in attempts[0]["traceback"]
    assert summary["metrics"]["episodes"] == 2


def _installed_policy(tmp_path, monkeypatch, source, class_name="Plugged"):
    """``source`` installed as the policy ``plugged`` (seen by the worker process, which gets sys.path)."""
    root = tmp_path / "plugin"
    root.mkdir()
    package = f"plugged_{tmp_path.name.replace('-', '_')}"
    write_plugin_distribution(root, package, "plugged", class_name, source)
    monkeypatch.syspath_prepend(str(root))
    return "plugged"


SLEEPER = """
    import os, time
    from grasp_bench.grasp import GraspSet
    class Plugged:
        name = "plugged"
        requires_privileged = False
        def __init__(self):
            time.sleep(float(os.environ.get("PLUGGED_BUILD_SLEEP", "0")))  # a build slower than a plan limit
        def reset(self, seed):
            pass
        def plan(self, observation):
            if os.environ.get("PLUGGED_FAULT") == "interrupt":  # the user's Ctrl-C reaches the evaluate process
                import signal
                os.kill(os.getppid(), signal.SIGINT)
            if os.environ.get("PLUGGED_FAULT") == "die":
                os._exit(7)
            time.sleep(float(os.environ.get("PLUGGED_SLEEP", "0")))
            return GraspSet.empty()
"""


def _evaluate_plugged(out, *extra):
    return main(["evaluate", "--policy", "plugged", "--seeds", "0", *FAST, "--scenes", "0", "1", *extra,
                 "--out", str(out)])


def test_ctrl_c_stops_the_run_and_keeps_its_rows(tmp_path, monkeypatch, capsys):
    _installed_policy(tmp_path, monkeypatch, SLEEPER)
    monkeypatch.setenv("PLUGGED_FAULT", "interrupt")
    monkeypatch.setenv("PLUGGED_SLEEP", "30")
    assert _evaluate_plugged(tmp_path / "run") == 130
    assert "rerun with --resume" in _one_error_line(capsys)
    assert not (tmp_path / "run").exists()  # interrupted in the first plan: nothing was written


def test_a_plan_past_the_time_limit_is_a_policy_timeout_and_the_run_goes_on(tmp_path, monkeypatch, capsys):
    _installed_policy(tmp_path, monkeypatch, SLEEPER)
    monkeypatch.setenv("PLUGGED_SLEEP", "60")
    # the build (at start and after each timeout) outlasts the plan limit: only plan() is held to it
    monkeypatch.setenv("PLUGGED_BUILD_SLEEP", "1.5")
    assert _evaluate_plugged(tmp_path / "run", "--plan-timeout", "1") == 0
    rows = read_rows(tmp_path / "run" / EPISODES_FILE)
    attempts = [r for r in rows if r["kind"] == "attempt"]
    assert [r["outcome"] for r in attempts] == ["policy_timeout"] * 4
    assert all(r["timing"]["plan_s"] < 10 for r in attempts) and "1 s limit" in attempts[0]["detail"]
    summary = json.loads((tmp_path / "run" / SUMMARY_JSON).read_text())
    assert summary["metrics"]["outcomes"] == {"policy_timeout": 4}
    assert summary["config"]["bench"]["protocol"]["plan_timeout_s"] == 1.0
    capsys.readouterr()
    assert main(["show", str(tmp_path / "run")]) == 0
    assert "| policy_timeout | 4 |" in capsys.readouterr().out


def test_a_policy_process_that_dies_fails_its_attempt_and_the_run_goes_on(tmp_path, monkeypatch):
    _installed_policy(tmp_path, monkeypatch, SLEEPER)
    monkeypatch.setenv("PLUGGED_FAULT", "die")
    assert _evaluate_plugged(tmp_path / "run") == 0
    attempts = [r for r in read_rows(tmp_path / "run" / EPISODES_FILE) if r["kind"] == "attempt"]
    assert {r["outcome"] for r in attempts} == {"policy_error"} and len(attempts) == 4
    assert "exit code 7" in attempts[0]["detail"]


PREPARER = """
    import json, os, time
    from grasp_bench.grasp import GraspSet
    class Plugged:
        name = "plugged"
        requires_privileged = False
        def reset(self, seed):
            pass
        def prepare(self, mesh_paths):
            if os.environ.get("PLUGGED_FAULT") == "prepare":
                raise RuntimeError("no cache folder")
            time.sleep(float(os.environ["PLUGGED_SLEEP"]))  # past --plan-timeout: prepare has its own limit
            with open(os.environ["PLUGGED_LOG"], "a") as f:
                f.write(json.dumps(list(mesh_paths)) + "\\n")
        def plan(self, observation):
            return GraspSet.empty()
"""


@pytest.mark.parametrize("jobs", ["1", "2"])
def test_a_policy_prepares_its_objects_once_per_worker_outside_the_plan_limit(jobs, tmp_path, monkeypatch):
    """A policy's prepare() gets every mesh of the suite's object set before the first plan, in each
    evaluation worker, and a slow prepare is not a policy_timeout."""
    from grasp_bench.scene.object_set import load_object_set

    _installed_policy(tmp_path, monkeypatch, PREPARER)
    log = tmp_path / "prepared.jsonl"
    monkeypatch.setenv("PLUGGED_SLEEP", "7")  # the build shares the plan limit: it must fit a busy machine
    monkeypatch.setenv("PLUGGED_LOG", str(log))
    assert _evaluate_plugged(tmp_path / "run", "--plan-timeout", "6", "--jobs", jobs) == 0
    calls = [json.loads(line) for line in log.read_text().splitlines()]
    meshes = [str(o.visual_mesh) for o in load_object_set("delicate").objects]
    assert calls == [meshes] * int(jobs)
    attempts = [r for r in read_rows(tmp_path / "run" / EPISODES_FILE) if r["kind"] == "attempt"]
    assert attempts and "policy_timeout" not in {r["outcome"] for r in attempts}


def test_a_prepare_fault_is_one_line_and_writes_nothing(tmp_path, monkeypatch, capsys):
    _installed_policy(tmp_path, monkeypatch, PREPARER)
    monkeypatch.setenv("PLUGGED_FAULT", "prepare")
    assert _evaluate_plugged(tmp_path / "run") == 1
    assert "could not prepare its objects: RuntimeError: no cache folder" in _one_error_line(capsys)
    assert not (tmp_path / "run").exists()


@pytest.mark.parametrize("value", ["0", "-1", "nan", "inf", "soon"])
def test_a_bad_plan_timeout_is_one_line(value, tmp_path, capsys):
    assert _evaluate(tmp_path / "run", "--scenes", "0", "--plan-timeout", value) == 1
    assert "plan_timeout_s" in _one_error_line(capsys)
    assert not (tmp_path / "run").exists()


BROKEN_CONSTRUCTOR = """
    import os, sys
    class Plugged:
        name = "plugged"
        requires_privileged = False
        def __init__(self):
            if os.environ["PLUGGED_FAULT"] == "exit":
                sys.exit(3)
            raise RuntimeError("no weights on this GPU")
        def reset(self, seed):
            pass
        def plan(self, observation):
            return None
"""


@pytest.mark.parametrize("fault, message", [("exit", "SystemExit: 3"), ("raise", "RuntimeError: no weights on this GPU")])
def test_a_policy_constructor_fault_is_one_line_and_writes_nothing(fault, message, run_copy, tmp_path, monkeypatch,
                                                                   capsys):
    _installed_policy(tmp_path, monkeypatch, BROKEN_CONSTRUCTOR)
    monkeypatch.setenv("PLUGGED_FAULT", fault)
    assert _evaluate_plugged(tmp_path / "new") == 1
    assert f"policy 'plugged' could not be built: {message}" in _one_error_line(capsys)
    assert not (tmp_path / "new").exists()
    before = _snapshot(run_copy)
    assert _evaluate_plugged(run_copy, "--overwrite") == 1
    capsys.readouterr()
    assert _snapshot(run_copy) == before


# -- a user's object set ----------------------------------------------------------------------------
def _user_set(tmp_path, break_urdf):
    from grasp_bench.paths import object_sets_dir

    folder = tmp_path / "my_set"
    shutil.copytree(object_sets_dir() / "delicate", folder, ignore=shutil.ignore_patterns("__pycache__", "*.py"))
    urdf = folder / "key.urdf"
    urdf.write_text(break_urdf(urdf.read_text()))
    return folder


@pytest.mark.parametrize("break_urdf, message", [
    (lambda text: text[: len(text) // 2], "key.urdf is not valid XML"),
    (lambda text: text.replace("meshes/key_collision.obj", "meshes/gone.obj"), "key.urdf names mesh 'meshes/gone.obj'"),
], ids=["truncated", "missing mesh"])
def test_a_broken_urdf_in_a_user_object_set_is_one_line_naming_it(break_urdf, message, run_copy, tmp_path, capsys):
    folder = _user_set(tmp_path, break_urdf)
    before = _snapshot(run_copy)
    assert _evaluate(run_copy, "--overwrite", "--suite", "pile", "--object-set", str(folder)) == 1
    err = _one_error_line(capsys)
    assert message in err and "fix" in err
    assert _snapshot(run_copy) == before


# -- checkpoints ------------------------------------------------------------------------------------
def _checkpoints(tmp_path):
    import torch
    from safetensors.torch import save_file

    folder = tmp_path / "checkpoints"
    folder.mkdir()
    save_file({"backbone.w": torch.tensor([1.0, float("nan")]), "b": torch.ones(2)}, folder / "nan.safetensors")
    save_file({"backbone.w": torch.tensor([float("inf")])}, folder / "inf.safetensors")
    torch.save({"model_state_dict": {"a": torch.zeros(1)}, "args": argparse.Namespace(x=1)}, folder / "code.tar")
    (folder / "damaged.tar").write_bytes(b"PK\x03\x04" + random.Random(0).randbytes(4096))
    (folder / "run_folder").mkdir()
    return folder


CHECKPOINTS = [
    ("nan.safetensors", "NaN or inf weights in 1 tensor(s) (first: backbone.w)"),
    ("inf.safetensors", "NaN or inf weights"),
    ("code.tar", "refuses to unpickle"),
    ("damaged.tar", "is damaged"),
    ("run_folder", "is a directory"),
]


@pytest.mark.parametrize("name, message", CHECKPOINTS, ids=[n for n, _ in CHECKPOINTS])
def test_a_bad_checkpoint_is_refused_in_one_line(name, message, tmp_path, run_copy, capsys):
    from grasp_bench.errors import CheckpointError
    from grasp_bench.policies.neural.checkpoint import load_model

    path = _checkpoints(tmp_path) / name
    with pytest.raises(CheckpointError, match=re.escape(message)):
        load_model(path)
    assert main(["checkpoint", "info", str(path)]) == 1
    out = capsys.readouterr().out
    assert "loads:      no" in out and message in out and "weights_only=False" not in out and "Traceback" not in out
    before = _snapshot(run_copy)
    argv = ["evaluate", "--policy", "gsnet", "--checkpoint", str(path), *FAST, "--overwrite", "--out", str(run_copy)]
    assert main(argv) == 1
    err = _one_error_line(capsys)
    assert message in err and "weights_only=False" not in err
    assert _snapshot(run_copy) == before


# -- show and scene ---------------------------------------------------------------------------------
def test_show_of_a_file_names_the_file(tmp_path, capsys):
    notes = tmp_path / "notes.txt"
    notes.write_text("not results")
    assert main(["show", str(notes)]) == 1
    assert f"{notes} is a file, not a result folder" in _one_error_line(capsys)


def test_show_of_a_result_file_shows_its_folder(finished, capsys):
    assert main(["show", "--json", str(finished / SUMMARY_JSON)]) == 0
    assert json.loads(capsys.readouterr().out)["random"] == json.loads((finished / SUMMARY_JSON).read_text())["metrics"]


def test_a_failed_scene_leaves_no_folder(tmp_path, capsys):
    assert main(["scene", "--scene", "99", "--out", str(tmp_path / "scene")]) == 1
    assert "scenes 0..4" in _one_error_line(capsys)
    assert not (tmp_path / "scene").exists()
