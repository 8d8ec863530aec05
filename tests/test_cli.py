"""The command line: the commands a user types, their files and their exit codes."""

import json
import subprocess
import sys

import numpy as np
import pytest

from grasp_bench.cli import main
from grasp_bench.config import BenchConfig, with_overrides
from grasp_bench.protocol.runner import EPISODES_FILE, read_rows
from helpers import write_plugin_distribution


def test_scene_writes_what_the_camera_sees(tmp_path, capsys):
    assert main(["scene", "--suite", "delicate", "--scene", "2", "--seed", "0", "--out", str(tmp_path)]) == 0
    names = {p.name for p in tmp_path.iterdir()}
    assert names == {"scene.json", "camera.json", "depth.npy", "segmentation.npy", "rgb.png", "preview.png"}
    depth = np.load(tmp_path / "depth.npy")
    camera = json.loads((tmp_path / "camera.json").read_text())
    assert depth.shape == (camera["intrinsics"]["height"], camera["intrinsics"]["width"]) and depth.dtype == np.float32
    assert 0.3 < np.median(depth[depth > 0]) < 0.8
    scene = json.loads((tmp_path / "scene.json").read_text())
    assert scene["spec"]["name"] == "delicate-2" and len(scene["objects"]) == 6
    seg = np.load(tmp_path / "segmentation.npy")
    assert set(np.unique(seg)) >= {0, 1, 2, 3, 4, 5, 6}


def test_evaluate_on_one_scene_writes_rows_summary_and_table(tmp_path, capsys):
    out = tmp_path / "run"
    code = main(["evaluate", "--policy", "antipodal", "--scenes", "0", "--seeds", "0", "--out", str(out), "--quiet"])
    assert code == 0
    printed = capsys.readouterr().out
    assert "| delicate-0 |" in printed and "success rate" in printed
    rows = [json.loads(line) for line in (out / "episodes.jsonl").read_text().splitlines()]
    assert rows[-1]["kind"] == "episode" and rows[0]["kind"] == "attempt"
    summary = json.loads((out / "summary.json").read_text())
    assert summary["config"]["policy"] == "antipodal" and summary["versions"]["pybullet"]
    assert (out / "summary.md").read_text().startswith("Suite `delicate`")
    # the same folder again is refused, then re-printed by `show`
    assert main(["evaluate", "--policy", "antipodal", "--scenes", "0", "--out", str(out), "--quiet"]) == 1
    assert "--resume" in capsys.readouterr().err
    assert main(["show", str(out)]) == 0
    assert "| delicate-0 |" in capsys.readouterr().out


@pytest.mark.parametrize(
    "argv, message",
    [
        (["evaluate", "--policy", "nope", "--out", "x"], "nope"),
        (["evaluate", "--policy", "antipodal", "--policy-arg", "num_samples=lots", "--out", "x"], "num_samples"),
        (["evaluate", "--policy", "antipodal", "--policy-arg", "bogus=1", "--out", "x"], "bogus"),
        (["evaluate", "--policy", "antipodal", "--suite", "huge", "--out", "x"], "unknown suite"),
        (["evaluate", "--policy", "antipodal", "--noise", "perfect", "--out", "x"], "noise tier"),
        (["evaluate", "--policy", "gsnet", "--checkpoint", "missing.tar", "--out", "x"], "does not exist"),
        (["scene", "--scene", "9", "--out", "x"], "scenes 0..4"),
        (["evaluate", "--policy", "random", "--set", "executor.lift_height=0.2", "--out", "x"],
         "unknown config key 'executor.lift_height' (did you mean 'lift_height_m'?)"),
        (["evaluate", "--policy", "random", "--set", "executor.lift_height_m=high", "--out", "x"],
         "executor.lift_height_m takes a finite float, got 'high'"),
        (["evaluate", "--policy", "random", "--set", "executor.lift_height_m=0.05", "--out", "x"],
         "lift_success_m must be smaller than lift_height_m"),
        (["evaluate", "--policy", "random", "--set", "sensor.mount=1", "--out", "x"], "sensor.mount is a section"),
        (["evaluate", "--policy", "random", "--set", "lift_height_m", "--out", "x"], "SECTION.FIELD=VALUE"),
        (["evaluate", "--policy", "random", "--noise", "ideal", "--set", "sensor.noise=fast", "--out", "x"],
         "disagree"),
        (["show", "nowhere"], "episodes.jsonl"),
    ],
)
def test_bad_arguments_give_one_clear_error_and_a_nonzero_exit(argv, message, capsys, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert main(argv) != 0
    err = capsys.readouterr().err
    assert message in err and "Traceback" not in err


def test_set_reaches_the_env_and_the_summary_records_the_whole_tree(tmp_path):
    out = tmp_path / "capped"
    assert main(["evaluate", "--policy", "random", "--scenes", "0", "--seeds", "0", "--quiet",
                 "--set", "protocol.max_attempts=1", "--set", "sensor.mount.eye=0.75,0,0.4330127018922193",
                 "--out", str(out)]) == 0
    rows = read_rows(out / EPISODES_FILE)
    assert [r["kind"] for r in rows] == ["attempt", "episode"] and rows[-1]["end_reason"] == "attempt_cap"
    bench = json.loads((out / "summary.json").read_text())["config"]["bench"]
    expected = with_overrides(BenchConfig(), {"protocol.max_attempts": 1}).to_dict()
    assert bench == expected  # every field, the mount written back as the default it equals


@pytest.mark.parametrize("seeds, message", [("zero", "whole numbers"), ("5-1", "seed range '5-1' is reversed; write 1-5")])
def test_bad_seeds_are_a_usage_error(seeds, message, capsys):
    with pytest.raises(SystemExit) as exc:
        main(["evaluate", "--policy", "antipodal", "--seeds", seeds, "--out", "x"])
    assert exc.value.code == 2 and message in capsys.readouterr().err


@pytest.mark.parametrize("steps", ["0", "-3", "often"])
def test_train_save_every_must_be_a_positive_step_count(steps, capsys):
    with pytest.raises(SystemExit) as exc:
        main(["train", "--model", "gsnet", "--data", "d", "--out", "o.safetensors", "--save-every", steps])
    assert exc.value.code == 2 and f"whole number >= 1, got {steps!r}" in capsys.readouterr().err


def test_list_shows_builtins_and_an_installed_plugin(tmp_path):
    # A lab's policy package, installed as a distribution with an entry point, and nothing else.
    write_plugin_distribution(tmp_path, "labpolicy", "lab", "LabPolicy", """
        from grasp_bench.grasp import GraspSet
        class LabPolicy:
            name = "lab"
            requires_privileged = False
            def reset(self, seed): pass
            def plan(self, observation): return GraspSet.empty()
    """)
    env = {"PYTHONPATH": str(tmp_path), "PATH": "/usr/bin:/bin"}
    out = subprocess.run([sys.executable, "-m", "grasp_bench.cli", "list"], capture_output=True, text=True, env=env, check=True,
                         cwd=tmp_path).stdout
    for name in ("antipodal", "oracle", "random", "gsnet", "economicgrasp", "finegrasp", "lab"):
        assert f"  {name} " in out, out
    assert "delicate" in out and "18 objects" in out


def test_checkpoint_info_rejects_a_file_that_would_not_load(tmp_path, capsys):
    bad = tmp_path / "junk.tar"
    bad.write_bytes(b"not a checkpoint at all")
    assert main(["checkpoint", "info", str(bad)]) == 1
    assert "Traceback" not in capsys.readouterr().err


def test_the_cli_pins_torch_threads_unless_told_otherwise(monkeypatch):
    """Every command runs torch single-threaded by default (OMP/MKL), and keeps a user's own setting."""
    import os

    from grasp_bench.cli import main

    monkeypatch.delenv("OMP_NUM_THREADS", raising=False)
    monkeypatch.setenv("MKL_NUM_THREADS", "2")
    assert main(["list"]) == 0
    assert os.environ["OMP_NUM_THREADS"] == "1" and os.environ["MKL_NUM_THREADS"] == "2"


def test_scene_refuses_a_negative_seed_as_a_usage_error(tmp_path, capsys):
    """`scene --seed -5` is a one-line usage error (exit 2) that writes nothing, not a Gymnasium traceback."""
    import pytest

    from grasp_bench.cli import main

    out = tmp_path / "scene"
    with pytest.raises(SystemExit) as exc:
        main(["scene", "--suite", "delicate", "--seed", "-5", "--out", str(out)])
    assert exc.value.code == 2
    assert "--seed must be an int >= 0" in capsys.readouterr().err
    assert not out.exists()


# -- issue 14: help, progress, noise, interrupts, show, provenance ------------------------------------
def _help(argv, capsys) -> str:
    with pytest.raises(SystemExit) as exc:
        main([*argv, "--help"])
    assert exc.value.code == 0
    return capsys.readouterr().out


def test_help_opens_with_what_the_tool_is_and_lists_choices_and_defaults(capsys):
    from grasp_bench.sensors.noise import SENSOR_TIERS

    noise = f"{', '.join(SENSOR_TIERS)} (default: fast)"
    top = _help([], capsys)
    assert "closed-loop grasp benchmark" in top and "``" not in top
    # argparse may wrap a line after a hyphen ("part-" / "grounding"): join those back.
    evaluate = " ".join(_help(["evaluate"], capsys).split()).replace("- ", "-")
    for listed in ("antipodal, economicgrasp, finegrasp, gsnet, labels, oracle, random", "`neural` extra",
                   "delicate, object-grounding, part-grounding, pile (default: delicate)", noise,
                   "d435_848x480, graspnet_1280x720 (default: d435_848x480)", "arm, floating (default: arm)",
                   "pybullet, sapien (default: pybullet)", "(default: 0)"):
        assert listed in evaluate, listed
    scene = " ".join(_help(["scene"], capsys).split()).replace("- ", "-")
    assert "delicate, object-grounding, part-grounding, pile (default: delicate)" in scene and noise in scene


def test_progress_is_one_line_per_episode_without_a_terminal():
    import io

    from grasp_bench.cli.console import EpisodeProgress

    stream = io.StringIO()
    progress = EpisodeProgress(2, "random on delicate", stream=stream, tty=False)
    attempt = {"scene": 0, "seed": 0, "attempt": 0, "outcome": "success"}
    episode = {"scene": 0, "seed": 0, "successes": 1, "attempts": 1, "end_reason": "cleared"}
    progress.on_attempt(attempt)
    progress.on_episode(episode)
    progress.on_episode({**episode, "scene": 1})
    progress.close()
    lines = stream.getvalue().splitlines()
    assert len(lines) == 2 and lines[0].startswith("[1/2] random on delicate: scene 0 seed 0: 1/1 successes, cleared")
    assert lines[1].startswith("[2/2]")
    quiet = io.StringIO()
    EpisodeProgress(2, "x", stream=quiet, tty=False, quiet=True).on_episode(episode)
    assert quiet.getvalue() == ""


def test_evaluate_without_a_terminal_prints_episode_lines_and_no_pybullet_banner(tmp_path):
    out = tmp_path / "run"
    done = subprocess.run([sys.executable, "-m", "grasp_bench.cli", "evaluate", "--policy", "random", "--scenes", "0",
                           "--set", "protocol.max_attempts=1", "--out", str(out)], capture_output=True, text=True,
                          timeout=300, cwd=tmp_path)  # not the checkout: it would shadow the installed package
    assert done.returncode == 0, done.stderr
    assert "argv[0]=" not in done.stdout and "pybullet build time" not in done.stdout + done.stderr
    assert "| delicate-0 |" in done.stdout
    assert "[1/1] random on delicate: scene 0 seed 0: " in done.stderr
    versions = json.loads((out / "summary.json").read_text())["versions"]
    assert versions["build"].startswith(versions["grasp_bench"] + "+src.")


def test_the_banner_filter_keeps_every_other_line(capfd):
    import os

    from grasp_bench.cli.console import pybullet_banner_filtered

    with pybullet_banner_filtered():
        os.write(1, b"kept 1\nargv[0]=\npybullet build time: today\nkept 2\n")
        os.write(1, b"argv[0]=\nkept 3")  # a last line without its newline still comes through
    assert capfd.readouterr().out == "kept 1\nkept 2\nkept 3"


def test_the_banner_filter_loses_no_output_written_as_the_block_ends(capfd, monkeypatch):
    """The race CI hit under load: the pump's poll times out, the block writes its last output and ends,
    and only then does the pump look at the clock. A poll that reports "nothing yet" once, after the
    output is in the pipe, reproduces it; the output must still come through."""
    import os
    import select as real_select
    import time

    from grasp_bench.cli import console

    class LateSelect:
        lied = False

        @staticmethod
        def select(rlist, wlist, xlist, timeout):
            if timeout and not LateSelect.lied and real_select.select(rlist, wlist, xlist, 2.0)[0]:
                LateSelect.lied = True
                time.sleep(0.3)  # the block ends meanwhile
                return [], [], []
            return real_select.select(rlist, wlist, xlist, timeout)

    monkeypatch.setattr(console, "select", LateSelect)
    with console.pybullet_banner_filtered():
        os.write(1, b"the last line\n")
    assert LateSelect.lied
    assert capfd.readouterr().out == "the last line\n"


def test_the_build_id_names_the_sources():
    from grasp_bench.protocol.provenance import build_id, package_version, source_hash

    assert build_id() == f"{package_version('grasp-bench')}+src.{source_hash()}"
    assert len(source_hash()) == 12 and int(source_hash(), 16) >= 0


def _one_seed_copy(src, dst, seed):
    """A copy of a committed result folder keeping one seed's rows (a run of that seed alone)."""
    import shutil

    shutil.copytree(src, dst)
    rows = [json.loads(line) for line in (dst / "episodes.jsonl").read_text().splitlines()]
    (dst / "episodes.jsonl").write_text("".join(json.dumps(r) + "\n" for r in rows if r.get("seed", seed) == seed))
    summary = json.loads((dst / "summary.json").read_text())
    summary["config"]["seeds"] = [seed]
    (dst / "summary.json").write_text(json.dumps(summary))
    return dst


def test_show_labels_each_column_with_its_own_seeds(tmp_path, capsys):
    from pathlib import Path

    results = Path(__file__).resolve().parents[1] / "results" / "delicate"
    seed0 = _one_seed_copy(results / "antipodal", tmp_path / "ap0", 0)
    assert main(["show", str(results / "oracle"), str(seed0)]) == 0
    printed = capsys.readouterr().out
    assert "| scene | oracle (seeds 0-4) | antipodal (seeds 0) |" in printed
    assert f"- `antipodal (seeds 0)` ({seed0}): suite delicate, scenes all, seeds 0," in printed
    assert "different suites, scenes, seeds or settings" in printed
    assert main(["show", str(results / "oracle"), str(results / "antipodal")]) == 0
    same = capsys.readouterr().out
    assert "| scene | oracle | antipodal |" in same and "different suites" not in same


def test_ctrl_c_stops_dataset_make_and_its_workers_within_seconds(tmp_path):
    import os
    import signal
    import time
    from pathlib import Path

    out = tmp_path / "data"
    proc = subprocess.Popen([sys.executable, "-m", "grasp_bench.cli", "dataset", "make", "--out", str(out), "--scenes",
                             "2", "--views", "1", "--jobs", "2", "--quiet"], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, start_new_session=True, cwd=tmp_path)
    def workers() -> list[str]:  # the pool's spawn workers (not the multiprocessing resource tracker)
        children = subprocess.run(["pgrep", "-P", str(proc.pid)], capture_output=True, text=True).stdout.split()
        return [c for c in children if "spawn_main" in Path(f"/proc/{c}/cmdline").read_text(errors="replace")]

    deadline = time.monotonic() + 120
    while time.monotonic() < deadline and len(workers()) < 2:
        time.sleep(0.5)
    time.sleep(3)  # let them start on the labels
    started = workers()
    assert len(started) == 2, "the pool's workers never started"
    t0 = time.monotonic()
    os.killpg(proc.pid, signal.SIGINT)  # what a terminal's Ctrl-C does: the whole process group
    try:
        _, err = proc.communicate(timeout=15)
    except subprocess.TimeoutExpired:
        os.killpg(proc.pid, signal.SIGKILL)
        pytest.fail("dataset make still running 15 s after Ctrl-C")
    assert time.monotonic() - t0 < 5 and proc.returncode == 130, err
    assert "rerun the same command to continue" in err and "Traceback" not in err
    assert not [w for w in started if os.path.exists(f"/proc/{w}")], "workers left running"
    assert not list(out.glob("labels/*.npz")) or all(p.stat().st_size > 0 for p in out.glob("labels/*.npz"))


def test_a_worker_started_under_workers_ignore_sigint_sleeps_through_ctrl_c():
    """The race behind a flaky Ctrl-C test: a SIGINT that reaches a spawn worker while it is still
    importing raised KeyboardInterrupt there and printed its traceback. A worker started inside
    ``workers_ignore_sigint`` inherits the ignored signal, so the same SIGINT, sent at once, changes
    nothing; the parent's own handler is back after the block."""
    import os
    import signal
    import time
    from multiprocessing import get_context

    from grasp_bench.signals import workers_ignore_sigint

    # A shell's background job (`cmd &`) starts with SIGINT ignored, and children inherit that: give this
    # process Python's own handler, which a spawned child does not inherit, so the control is meaningful.
    outer = signal.signal(signal.SIGINT, signal.default_int_handler)
    try:
        with workers_ignore_sigint():
            worker = get_context("spawn").Process(target=time.sleep, args=(2.0,))
            worker.start()
        assert signal.getsignal(signal.SIGINT) is signal.default_int_handler
        os.kill(worker.pid, signal.SIGINT)  # during the worker's start-up, as a terminal's Ctrl-C would be
        worker.join(30)
        assert worker.exitcode == 0
        control = get_context("spawn").Process(target=time.sleep, args=(2.0,))
        control.start()
        time.sleep(1.0)  # started without the block, the same signal interrupts it
        os.kill(control.pid, signal.SIGINT)
        control.join(30)
        assert control.exitcode not in (0, None)
    finally:
        signal.signal(signal.SIGINT, outer)
