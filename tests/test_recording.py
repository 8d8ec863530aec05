"""Recordings: `--record rerun` and `--record video` change no row, hold what happened, and are the same
for the same seed (rerun's wall-clock log_time aside). The .rrd files are read back with rerun's own
reader, the MP4 files decoded frame by frame."""

from collections import defaultdict
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest

from grasp_bench.config import BenchConfig, with_overrides
from grasp_bench.errors import ConfigError
from grasp_bench.observation import Observation
from grasp_bench.policies.registry import make_policy
from grasp_bench.protocol.replay import replay_episode
from grasp_bench.protocol.runner import EPISODES_FILE, RunConfig, read_rows, run_suite
from grasp_bench.recording.recorder import make_recorder
from helpers import GroundTruthTopDownPolicy

pytest.importorskip("rerun")
pytest.importorskip("imageio_ffmpeg")

EPISODE = "antipodal-scene0-seed0"
COMMITTED = Path(__file__).resolve().parents[1] / "results" / "delicate" / "antipodal"
_WALL_CLOCK = {"log_time", "rerun.controls.RowId", "RecordingInfo:start_time"}
"""Columns that hold wall-clock times (and row ids made from them): all a second recording may change."""


@pytest.fixture(scope="module")
def recorded(tmp_path_factory):
    """Scene 0, seed 0 of antipodal, two attempts (a slip, then a success), recorded both ways."""
    bench = with_overrides(BenchConfig(), {"protocol.max_attempts": 2})
    config = RunConfig(policy="antipodal", seeds=(0,), scenes=(0,), bench=bench)
    out = tmp_path_factory.mktemp("recorded")
    run_suite(make_policy("antipodal"), config, out, recorder=make_recorder(["rerun", "video"], out))
    return out


def _rrd(path) -> dict[str, list[dict]]:
    """Every logged row of an .rrd, by entity path: {column: value as Python}, wall-clock columns dropped."""
    import pyarrow as pa
    from rerun.chunk import RrdReader

    def values(column):  # sim_time is a nanosecond duration, which datetime.timedelta cannot hold
        return (column.cast(pa.int64()) if pa.types.is_duration(column.type) else column).to_pylist()

    out = defaultdict(list)
    for chunk in RrdReader(path).stream().to_chunks():
        batch = chunk.to_record_batch()
        columns = {name: values(batch.column(name)) for name in batch.schema.names if name not in _WALL_CLOCK}
        for i in range(batch.num_rows):
            out[chunk.entity_path].append({name: values[i] for name, values in columns.items()})
    return {entity: sorted(rows, key=repr) for entity, rows in out.items()}


def _frames(path) -> list[np.ndarray]:
    import imageio.v2 as imageio

    reader = imageio.get_reader(str(path))
    try:
        return [np.asarray(f) for f in reader]
    finally:
        reader.close()


def test_recording_changes_no_row(recorded, antipodal_two_attempts):
    # the same attempts run on this machine without recording (conftest), field for field
    plain = [r for r in read_rows(antipodal_two_attempts / EPISODES_FILE) if r["kind"] == "attempt"]
    rows = [r for r in read_rows(recorded / EPISODES_FILE) if r["kind"] == "attempt"]
    assert len(rows) == len(plain) == 2
    assert [{k: v for k, v in r.items() if k != "timing"} for r in rows] == \
        [{k: v for k, v in r.items() if k != "timing"} for r in plain]


def test_the_rrd_holds_each_attempt_and_the_motion_through_it(recorded):
    rows = [r for r in read_rows(recorded / EPISODES_FILE) if r["kind"] == "attempt"]
    rrd = _rrd(recorded / "rerun" / f"{EPISODE}.rrd")
    texts = sorted(t for r in rrd["/log/outcome"] for t in r["TextLog:text"])
    assert [t.split(":")[1].split()[0] for t in texts] == [r["outcome"] for r in rows]
    for text, row in zip(texts, rows):  # each attempt's phase, and the forces at the close
        assert f"failed phase {row['failed_phase']};" in text and " N on " in text
    # the policy's view: a depth image and an RGB per attempt, under a pinhole; the cloud in the world frame
    assert len(rrd["/world/camera/depth"]) == len(rrd["/world/camera/rgb"]) == len(rows)
    points = np.asarray(rrd["/world/points"][0]["Points3D:positions"])
    assert len(points) > 10_000 and np.median(points[:, 2]) == pytest.approx(0.0, abs=0.01)  # mostly the table
    # the 24 examined proposals as wireframes (2 strips each), coloured from red (low score) to green (high)
    proposals = [r for r in rrd["/world/proposals"] if r.get("LineStrips3D:strips")]
    assert len(proposals) == len(rows) and all(len(p["LineStrips3D:strips"]) == 48 for p in proposals)
    assert len({tuple(c) if isinstance(c, list) else c for c in proposals[0]["LineStrips3D:colors"]}) > 2
    executed = [r for r in rrd["/world/executed_grasp"] if r.get("LineStrips3D:strips")]
    assert len(executed) == len(rows)
    # the hand's pose over simulated time: it goes down to the object and back up
    hand = [r for r in rrd["/world/robot/fr3_hand"] if r.get("Transform3D:translation")]
    z = np.array([r["Transform3D:translation"][0][2] if isinstance(r["Transform3D:translation"][0], list)
                  else r["Transform3D:translation"][2] for r in hand])
    assert len(hand) > 20 and z.max() - z.min() > 0.1
    assert any(r["Scalars:scalars"][0] > 1.0 for r in rrd["/contacts/left_force_n"])  # a grip was felt
    assert {"/world/robot/fr3_link3/visual_3", "/world/table/mesh", "/world/objects/0/mesh"} <= set(rrd)
    removed = next(r for r in rows if r["outcome"] == "success")["removed"][0]
    assert any("Clear:is_recursive" in r for r in rrd[f"/world/objects/{removed}"])  # the lifted object left


def test_the_video_plays_the_attempts_and_ends_on_the_cleared_object(recorded):
    frames = _frames(recorded / "videos" / f"{EPISODE}.mp4")
    # 15 frames per simulated second through two attempts (approach, close, lift, hold), plus one per step
    assert len(frames) > 40 and frames[0].shape == (360, 640, 3)
    changes = [np.abs(a.astype(int) - b.astype(int)).mean() for a, b in zip(frames, frames[1:])]
    assert sum(c > 0.5 for c in changes) > 10  # the robot moves from frame to frame: no slideshow
    # first and last frames both show the robot at home; they differ where the lifted object was
    assert np.abs(frames[0].astype(int) - frames[-1].astype(int)).max() > 50


def test_a_replay_records_the_same_files_apart_from_wall_clock_times(recorded, tmp_path):
    again = make_recorder(["rerun", "video"], tmp_path)
    assert replay_episode(recorded, 0, 0, recorder=again).reproduced
    assert _rrd(tmp_path / "rerun" / f"{EPISODE}.rrd") == _rrd(recorded / "rerun" / f"{EPISODE}.rrd")
    first, second = _frames(tmp_path / "videos" / f"{EPISODE}.mp4"), _frames(recorded / "videos" / f"{EPISODE}.mp4")
    assert len(first) == len(second) and all(np.array_equal(a, b) for a, b in zip(first, second))


def test_render_shows_the_robot_and_is_fresh_after_the_last_attempt(delicate):
    env = gym.make("ClutterClear-Pile-v0", pile_size=1, privileged=True, render_mode="rgb_array")
    for seed in range(20):  # the first pile whose object the simple test grasp can hold (as tests/test_env.py)
        obs, info = env.reset(seed=seed)
        if info["privileged"]["object_names"][0] in ("lip_balm", "aa_battery", "eraser", "marker", "glue_stick"):
            break
    before = env.render()
    viewer, base = env.unwrapped._viewer, env.unwrapped
    seg = viewer._renderer.render([*base.scene_meshes(), *viewer.robot_instances(base.sim_state().link_poses)],
                                  viewer.intrinsics, viewer.T_world_camera, 5.0).segmentation
    assert (seg >= 1000).sum() > 2000 and (seg == 1).sum() > 20  # the arm and the object are in view
    action = GroundTruthTopDownPolicy(delicate).plan(Observation.from_gym(obs, info["privileged"]))
    _, _, terminated, _, info = env.step(action)
    assert terminated and info["end_reason"] == "cleared"
    after = env.render()  # the table after the last attempt: the object is gone
    assert after.shape == before.shape == (360, 640, 3) and np.abs(after.astype(int) - before.astype(int)).max() > 50
    env.close()


def test_recording_needs_its_kinds_and_one_process():
    with pytest.raises(ConfigError, match="--record takes rerun, video"):
        make_recorder(["gif"], "unused")
    assert make_recorder([], "unused") is None


def test_compare_draws_the_figure_plot_draws(tmp_path, capsys):
    pytest.importorskip("matplotlib")
    from grasp_bench.cli import main
    from grasp_bench.protocol.compare import BootstrapConfig
    from grasp_bench.protocol.plots import write_figure

    runs = [COMMITTED, COMMITTED.parent / "random"]
    write_figure(runs, tmp_path / "plot.png", BootstrapConfig(resamples=200))
    assert main(["compare", *map(str, runs), "--resamples", "200", "--figure", str(tmp_path / "compare.png")]) == 0
    drawn = (tmp_path / "compare.png").read_bytes()
    assert drawn[:8] == b"\x89PNG\r\n\x1a\n" and drawn == (tmp_path / "plot.png").read_bytes()
