"""Issue 17, items 5-6: named camera mounts, and `grasp-bench compare --vary` across sensor settings."""

from __future__ import annotations

import argparse
import json

import numpy as np
import pytest

from grasp_bench.cli import main
from grasp_bench.cli.args import add_config_arguments, config_from_args
from grasp_bench.cli.compare import EXIT_CANNOT_COMPARE, EXIT_OK
from grasp_bench.config import BenchConfig
from grasp_bench.errors import ConfigError
from grasp_bench.protocol.compare import IncomparableResultsError, compare_results
from grasp_bench.protocol.runner import EPISODES_FILE, SUMMARY_JSON
from grasp_bench.sensors.mount import MOUNT_PRESETS, TripodMount, mount_preset


# -- mounts ----------------------------------------------------------------------------------------
def _tilt_from_vertical_deg(mount: TripodMount) -> float:
    return float(np.degrees(np.arccos(-mount.T_world_camera[2, 2])))


def test_the_default_mount_is_the_suites_tripod_and_the_graspnet_rig_is_steeper():
    assert mount_preset("tripod_30deg") == TripodMount() == BenchConfig().sensor.mount
    assert _tilt_from_vertical_deg(mount_preset("tripod_30deg")) == pytest.approx(30.0)
    rig = mount_preset("graspnet_rig")
    assert 15.0 <= _tilt_from_vertical_deg(rig) <= 20.0
    assert rig.distance_m == pytest.approx(TripodMount().distance_m)  # only the tilt changes
    with pytest.raises(ConfigError, match="graspnet_rig"):
        mount_preset("nope")


@pytest.mark.parametrize("name", sorted(MOUNT_PRESETS))
def test_mount_flag_sets_the_config_trees_mount(name):
    parser = argparse.ArgumentParser()
    add_config_arguments(parser)
    assert config_from_args(parser.parse_args(["--mount", name])).sensor.mount == mount_preset(name)
    assert config_from_args(parser.parse_args([])).sensor.mount == TripodMount()
    refined = config_from_args(parser.parse_args(["--mount", name, "--set", "sensor.mount.target=0.5,0.05,0"]))
    assert refined.sensor.mount.target == (0.5, 0.05, 0.0) and refined.sensor.mount.eye == mount_preset(name).eye


# -- compare --vary --------------------------------------------------------------------------------
def _folder(path, bench: dict, successes_by_unit: dict):
    """A hand-written result folder: one episode row per (scene, seed) unit, the config tree ``bench``."""
    path.mkdir(parents=True)
    rows = [{"kind": "episode", "scene": scene, "scene_name": f"delicate-{scene}", "seed": seed,
             "objects_initial": 6, "objects_removed_by_success": k, "attempts": k + 1, "successes": k,
             "cleared": k == 6, "size_classes_present": {"small": 6, "medium": 0, "large": 0},
             "size_classes_removed": {"small": k, "medium": 0, "large": 0}}
            for (scene, seed), k in successes_by_unit.items()]
    (path / EPISODES_FILE).write_text("".join(json.dumps(r) + "\n" for r in rows))
    summary = {"config": {"policy": "antipodal", "seeds": sorted({s for _, s in successes_by_unit}),
                          "scenes": None, "checkpoint": None, "bench": bench},
               "object_set": {"name": "delicate", "content_hash": "abc"},
               "versions": {"grasp_bench": "0.1.0", "pybullet": "3.2.7", "git_commit": "c0ffee"}}
    (path / SUMMARY_JSON).write_text(json.dumps(summary))
    return path


def _bench(**sensor) -> dict:
    tree = BenchConfig().to_dict()
    tree["sensor"].update(sensor)
    return tree


UNITS = {(scene, seed): 3 + (scene + seed) % 4 for scene in range(5) for seed in range(5)}


def test_runs_under_two_noise_tiers_compare_only_when_the_tier_is_the_varied_setting(tmp_path, capsys):
    fast = _folder(tmp_path / "fast", _bench(noise="fast"), UNITS)
    stereo = _folder(tmp_path / "stereo", _bench(noise="stereo"), {u: max(k - 2, 0) for u, k in UNITS.items()})
    with pytest.raises(IncomparableResultsError, match="noise tier differs"):
        compare_results([fast, stereo])
    report = compare_results([fast, stereo], vary=("sensor.noise",))
    comparison = report["comparisons"][0]
    assert comparison["varied"] == {"sensor.noise": ["fast", "stereo"]}
    assert comparison["metrics"]["success_rate"]["verdict"] == "worse"
    assert main(["compare", str(fast), str(stereo), "--vary", "sensor.noise"]) == EXIT_OK
    assert "Varied: `sensor.noise` 'fast' -> 'stereo'" in capsys.readouterr().out


def test_vary_lets_only_the_named_settings_differ(tmp_path):
    base = _folder(tmp_path / "base", _bench(), UNITS)
    mount = _folder(tmp_path / "mount", _bench(mount=json.loads(json.dumps(mount_preset("graspnet_rig").__dict__))),
                    UNITS)
    both = _folder(tmp_path / "both", _bench(noise="stereo", camera="graspnet_1280x720"), UNITS)
    varied = compare_results([base, mount], vary=("sensor.mount",))["comparisons"][0]["varied"]
    assert set(varied) == {"sensor.mount.eye"}  # target and up agree
    with pytest.raises(IncomparableResultsError, match="camera differs"):
        compare_results([base, both], vary=("sensor.noise",))
    with pytest.raises(ConfigError, match="sensor.noise"):
        compare_results([base, mount], vary=("sensor.nois",))
    with pytest.raises(ConfigError, match="outside scene"):
        compare_results([base, mount], vary=("scene.suite",))
    assert main(["compare", str(base), str(both), "--vary", "sensor.noise"]) == EXIT_CANNOT_COMPARE
