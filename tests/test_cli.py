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
