"""`grasp-bench sweep` (grasp_bench/protocol/sweep.py): the grid a config describes, errors that name the
key, and on a local Ray (2 CPUs, no dashboard) a cell whose rows are `evaluate`'s and a cell whose task
died mid-episode, retried without a duplicated row."""

from __future__ import annotations

import json
import os
import sys
from dataclasses import replace
from pathlib import Path

import pytest

from grasp_bench.cli import main
from grasp_bench.errors import ConfigError
from grasp_bench.protocol.runner import EPISODES_FILE, read_rows
from grasp_bench.protocol.sweep import SWEEP_JSON, SWEEP_MD, load_sweep_config, parse_sweep_config, run_sweep
from helpers import write_plugin_distribution

REPO = Path(__file__).resolve().parents[1]
TINY = {"executor.mode": "floating", "protocol.max_attempts": 2}
"""Settings of the Ray tests' cells: the free hand, at most two attempts an episode."""


def _without_timing(rows):
    return [{k: v for k, v in r.items() if k != "timing"} for r in rows]


# -- the grid and its errors (no Ray) -------------------------------------------------------------
def test_the_example_config_is_a_valid_grid():
    config = load_sweep_config(REPO / "benchmarks" / "sweep_example.toml")
    folders = sorted(c.folder(config.out).relative_to(config.out).as_posix() for c in config.cells)
    assert folders == sorted(f"delicate/{noise}/{label}" for noise in ("ideal", "fast")
                             for label in ("antipodal-num_samples=400", "antipodal-num_samples=800", "random-baseline"))
    cell = next(c for c in config.cells if c.label == "antipodal-num_samples=800")
    assert cell.options == {"num_samples": "800"} and cell.seeds == (0, 1)  # as --policy-arg passes them
    run = cell.run_config()
    assert run.bench.executor.mode == "floating" and run.bench.sensor.noise in ("ideal", "fast")


def test_checkpoints_and_argument_variants_multiply_and_labels_stay_unique(tmp_path):
    for name in ("a.safetensors", "b.safetensors"):
        (tmp_path / name).write_bytes(b"")
    config = parse_sweep_config({"seeds": [3], "policies": [
        {"name": "gsnet", "label": "net", "checkpoints": ["a.safetensors", "b.safetensors"]},
        {"name": "antipodal", "args": [{"num_samples": 100}, {"num_samples": 200, "seed": 1}]},
    ]}, base_dir=tmp_path)
    assert [c.label for c in config.cells] == ["net-a", "net-b", "antipodal-num_samples=100",
                                               "antipodal-num_samples=200-seed=1"]
    assert config.cells[0].checkpoint == str(tmp_path / "a.safetensors")


def test_a_yaml_config_with_nested_settings_reads_as_its_toml_twin(tmp_path):
    pytest.importorskip("yaml")
    (tmp_path / "grid.yaml").write_text("seeds: 0-2\nnoise: [ideal]\nsettings:\n  executor:\n    mode: floating\n"
                                        "policies:\n  - name: random\n")
    (tmp_path / "grid.toml").write_text('seeds = "0-2"\nnoise = ["ideal"]\n[settings.executor]\nmode = "floating"\n'
                                        '[[policies]]\nname = "random"\n')
    from_yaml, from_toml = load_sweep_config(tmp_path / "grid.yaml"), load_sweep_config(tmp_path / "grid.toml")
    assert from_yaml.cells == from_toml.cells and from_yaml.cells[0].seeds == (0, 1, 2)
    assert from_yaml.cells[0].run_config().bench.executor.mode == "floating"


@pytest.mark.parametrize("data, key", [
    ({"policies": [{"name": "random"}], "nosie": ["fast"]}, "nosie: unknown key"),
    ({"seeds": [0]}, "policies: missing"),
    ({"policies": [{"name": "random", "arg": {"a": 1}}]}, "policies[0].arg: unknown key"),
    ({"policies": [{"label": "x"}]}, "policies[0].name: missing"),
    ({"policies": [{"name": "antipodal"}, {"name": "no_such_policy"}]}, "policies[1].name: no policy"),
    ({"policies": [{"name": "random"}], "noise": ["loud"]}, "noise:"),
    ({"policies": [{"name": "random"}], "suites": ["no_such_suite"]}, "suites:"),
    ({"policies": [{"name": "random"}], "settings": {"executor.lift_height_m": "high"}}, "settings:"),
    ({"policies": [{"name": "random"}], "settings": {"sensor.noise": "ideal"}}, "settings.sensor.noise:"),
    ({"policies": [{"name": "random"}], "seeds": "4-1"}, "seeds:"),
    ({"policies": [{"name": "random"}], "seeds": [-1]}, "seeds:"),
    ({"policies": [{"name": "random"}], "retries": -1}, "retries:"),
    ({"policies": [{"name": "gsnet", "checkpoints": ["missing.tar"]}]}, "policies[0].checkpoints:"),
    ({"policies": [{"name": "random"}, {"name": "random"}]}, "policies: two cells would write"),
])
def test_a_bad_config_names_its_key(tmp_path, data, key):
    with pytest.raises(ConfigError) as caught:
        parse_sweep_config(data, source="grid.toml", base_dir=tmp_path)
    assert f"sweep config grid.toml: {key}" in str(caught.value)


def test_the_cli_reports_a_bad_config_in_one_line(tmp_path, capsys):
    bad = tmp_path / "grid.toml"
    bad.write_text('out = "o"\nnoise = ["fast"]\n[[policies]]\nname = "random"\nchekpoints = ["x"]\n')
    assert main(["sweep", str(bad)]) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert err[-1].startswith("grasp-bench: error: sweep config") and "policies[0].chekpoints: unknown key" in err[-1]
    bad.write_text("this is = = not toml")
    assert main(["sweep", str(bad)]) == 1
    assert "is not valid TOML" in capsys.readouterr().err


# -- on a local Ray ---------------------------------------------------------------------------------
CRASH_ONCE = """
    import os, signal
    from pathlib import Path
    from grasp_bench.grasp import GraspSet

    class CrashOnce:
        # Plans no grasp. In the run's second episode, at its second plan (after the first attempt's row
        # is written), it kills the process running the episodes once: a Ray worker dying mid-cell.
        name = "crash-once"
        requires_privileged = False

        def __init__(self, marker: str = ""):
            self.marker, self.episodes, self.plans = Path(marker), 0, 0

        def reset(self, seed):
            self.episodes, self.plans = self.episodes + 1, 0

        def plan(self, observation):
            self.plans += 1
            if self.episodes == 2 and self.plans == 2 and not self.marker.exists():
                self.marker.write_text(str(os.getppid()))
                os.kill(os.getppid(), signal.SIGKILL)
                os._exit(0)
            return GraspSet.empty()
"""


@pytest.fixture(scope="module")
def local_ray(tmp_path_factory):
    ray = pytest.importorskip("ray")
    plugin = tmp_path_factory.mktemp("plugin")
    write_plugin_distribution(plugin, "crashonce", "crash-once", "CrashOnce", CRASH_ONCE)
    saved = os.environ.get("PYTHONPATH")
    # Ray's workers (and the policy workers they spawn) inherit this process's environment at init.
    os.environ["PYTHONPATH"] = os.pathsep.join([str(plugin), *([saved] if saved else [])])
    sys.path.insert(0, str(plugin))
    # As run_sweep does: ray.init puts the current directory (here the checkout, whose grasp_bench/ lacks
    # the install-time data folders) on the workers' sys.path.
    here = os.getcwd()
    os.chdir(tmp_path_factory.mktemp("ray_cwd"))
    try:
        ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False)
    finally:
        os.chdir(here)
    try:
        yield ray
    finally:
        ray.shutdown()
        sys.path.remove(str(plugin))
        if saved is None:
            os.environ.pop("PYTHONPATH", None)
        else:
            os.environ["PYTHONPATH"] = saved


def test_a_sweep_on_ray_writes_evaluate_rows_and_retries_a_dead_cell_without_duplicates(local_ray, tmp_path, capsys):
    marker = tmp_path / "crashed"
    config = parse_sweep_config({
        "name": "ci", "noise": ["ideal"], "scenes": [0], "settings": TINY, "retries": 1, "policies": [
            {"name": "random"},
            {"name": "crash-once", "label": "crash", "args": {"marker": str(marker)}},
        ]}, source="ci.toml")
    random_cell, crash_cell = config.cells[0], replace(config.cells[1], seeds=(0, 1))  # dies in its 2nd episode
    config = replace(config, cells=(random_cell, crash_cell))
    out = tmp_path / "sweep"
    outcomes = run_sweep(config, out)
    assert [o.ok for o in outcomes] == [True, True], [o.error for o in outcomes]

    # The random cell's rows and run.json are what `grasp-bench evaluate` writes for the same arguments.
    local = tmp_path / "local"
    argv = ["evaluate", "--policy", "random", "--scenes", "0", "--seeds", "0", "--noise", "ideal", "--quiet",
            "--out", str(local), *(x for k, v in TINY.items() for x in ("--set", f"{k}={v}"))]
    assert main(argv) == 0
    swept = random_cell.folder(out)
    assert _without_timing(read_rows(swept / EPISODES_FILE)) == _without_timing(read_rows(local / EPISODES_FILE))
    assert json.loads((swept / "run.json").read_text()) == json.loads((local / "run.json").read_text())

    # The crash cell died in episode (0, 1) after writing one attempt row; the retry kept episode (0, 0)
    # and replayed (0, 1): every (scene, seed, attempt) once, every episode finished.
    assert marker.exists(), "the task was not killed: the retry path went untested"
    rows = read_rows(crash_cell.folder(out) / EPISODES_FILE)
    attempts = [(r["scene"], r["seed"], r["attempt"]) for r in rows if r["kind"] == "attempt"]
    assert sorted(attempts) == [(0, 0, 0), (0, 0, 1), (0, 1, 0), (0, 1, 1)]
    assert sorted((r["scene"], r["seed"]) for r in rows if r["kind"] == "episode") == [(0, 0), (0, 1)]

    table = (out / SWEEP_MD).read_text()
    assert "| random | delicate | ideal |" in table and "| crash | delicate | ideal |" in table
    record = json.loads((out / SWEEP_JSON).read_text())
    assert [c["folder"] for c in record["cells"]] == ["delicate/ideal/random", "delicate/ideal/crash"]
    assert record["cells"][1]["rates"]["success_rate"]["denominator"] == 4
