"""Grounders, the mask filter, the grounded envs and their runs (issue 19)."""

from __future__ import annotations

import json
import warnings

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import grasp_bench  # noqa: F401  (registers the envs)
from grasp_bench.config import resolve
from grasp_bench.envs import GROUNDED_ENV_IDS
from grasp_bench.errors import ConfigError, PolicyError
from grasp_bench.grasp import GraspSet, approach_to_rotation
from grasp_bench.grounding.base import Grounder, GroundingResult, check_mask
from grasp_bench.grounding.mask_filter import filter_grasps, grasp_pixels
from grasp_bench.grounding.noisy import NoisyGrounder
from grasp_bench.grounding.oracle import OracleGrounder
from grasp_bench.grounding.prompt import GroundingPrompt, resolve_target
from grasp_bench.grounding.registry import available_grounders, make_grounder
from grasp_bench.observation import CameraIntrinsics, Observation
from grasp_bench.policies.registry import make_policy
from grasp_bench.protocol.metrics import compute_metrics
from grasp_bench.protocol.runner import RunConfig, read_rows, run_episode, run_suite
from grasp_bench.scene.grounding_suites import PROMPTS
from grasp_bench.scene.suites import get_suite

INTRINSICS = CameraIntrinsics(width=64, height=48, fx=60.0, fy=60.0, cx=31.5, cy=23.5)


def _grasps_at(points_cam: np.ndarray) -> GraspSet:
    n = len(points_cam)
    R = approach_to_rotation(np.tile([0.0, 0.0, 1.0], (n, 1)))
    return GraspSet.from_components(np.linspace(1.0, 0.1, n), np.full(n, 0.02), np.full(n, 0.02), R, points_cam)


# -- the mask filter ----------------------------------------------------------------------------------
def test_mask_filter_keeps_exactly_the_grasps_whose_centre_is_in_the_mask():
    rng = np.random.default_rng(0)
    z = rng.uniform(0.3, 0.7, 200)
    u, v = rng.uniform(-8, 72, 200), rng.uniform(-8, 56, 200)  # some outside the image
    points = np.column_stack([(u - INTRINSICS.cx) * z / INTRINSICS.fx, (v - INTRINSICS.cy) * z / INTRINSICS.fy, z])
    points[:5, 2] *= -1.0  # behind the camera
    grasps = _grasps_at(points)
    mask = np.zeros((48, 64), bool)
    mask[10:30, 20:50] = True
    mask[40:, :8] = True
    result = filter_grasps(grasps, mask, INTRINSICS.K)
    expected = []
    for i, (x, y, zz) in enumerate(points):
        if zz <= 0:
            continue
        col, row = int(np.rint(INTRINSICS.fx * x / zz + INTRINSICS.cx)), int(np.rint(INTRINSICS.fy * y / zz + INTRINSICS.cy))
        if 0 <= col < 64 and 0 <= row < 48 and mask[row, col]:
            expected.append(i)
    assert 10 < len(expected) < 190  # a test that can fail both ways
    assert result.indices.tolist() == expected
    assert np.array_equal(result.kept.array, grasps.array[expected])  # same rows, score order kept
    assert result.to_dict() == {"n_proposed": 200, "n_in_mask": len(expected)}
    assert (grasp_pixels(grasps, INTRINSICS.K)[:5] == -1).all()


def test_mask_filter_of_an_empty_set_and_a_bad_mask():
    assert len(filter_grasps(GraspSet.empty(), np.ones((48, 64), bool), INTRINSICS.K).kept) == 0
    with pytest.raises(ConfigError, match="H x W bool"):
        filter_grasps(_grasps_at(np.array([[0.0, 0.0, 0.5]])), np.ones((48, 64)), INTRINSICS.K)


# -- grounders on a synthetic frame ---------------------------------------------------------------
def _frame(pliers_flipped: bool = False) -> Observation:
    """A 48 x 64 frame: table (0), a duck (object 0, segment 1) and pliers (object 1, segment 2) whose
    handle_a lies on the image's right (or left when ``pliers_flipped``)."""
    segmentation = np.zeros((48, 64), np.int32)
    pieces = np.full((48, 64), -1, np.int32)
    segmentation[5:15, 5:15] = 1
    pieces[5:15, 5:15] = 0
    segmentation[25:40, 10:50] = 2
    pieces[25:40, 25:35] = 0  # head
    right, left = (3, 4) if not pliers_flipped else (4, 3)
    pieces[25:40, 35:50], pieces[25:40, 10:25] = right, left
    privileged = {"segmentation": segmentation, "piece_segmentation": pieces,
                  "object_names": {0: "orange_duck", 1: "pliers"},
                  "object_parts": {0: [], 1: ["head", "head", "head", "handle_a", "handle_b"]}}
    return Observation(depth=np.full((48, 64), 0.5, np.float32), rgb=np.zeros((48, 64, 3), np.uint8),
                       intrinsics=INTRINSICS, T_world_camera=np.eye(4), privileged=privileged)


LEFT_HANDLE = GroundingPrompt("the left handle of the pliers", "pliers", "handle", "left")


@pytest.mark.parametrize("flipped", [False, True])
def test_left_is_resolved_in_the_image(flipped):
    target = resolve_target(LEFT_HANDLE, _frame(flipped).privileged)
    assert target.parts == (("handle_a",) if flipped else ("handle_b",))
    assert np.nonzero(target.mask)[1].max() < 25  # the pixels on the image's left
    right = resolve_target(GroundingPrompt("the right handle", "pliers", "handle", "right"), _frame(flipped).privileged)
    assert right.parts == (("handle_b",) if flipped else ("handle_a",))
    both = resolve_target(GroundingPrompt("a handle of the pliers", "pliers", "handle"), _frame(flipped).privileged)
    assert both.parts == ("handle_a", "handle_b") and both.mask.sum() == 2 * target.mask.sum()


def test_oracle_grounder_masks_the_object_or_part_and_reports_what_is_missing():
    frame = _frame()
    duck = OracleGrounder().ground(GroundingPrompt("the orange duck", "orange_duck"), frame)
    assert np.array_equal(duck.mask, frame.privileged["segmentation"] == 1)
    missing = OracleGrounder().ground(GroundingPrompt("the globe", "globe"), frame)
    assert missing.mask is None and "no globe" in missing.detail
    with pytest.raises(ConfigError, match="has no part 'lid'"):
        OracleGrounder().ground(GroundingPrompt("the lid", "pliers", "lid"), frame)


def test_noisy_grounder_is_seeded_and_makes_each_documented_error():
    frame, prompt = _frame(), GroundingPrompt("the orange duck", "orange_duck")
    truth = frame.privileged["segmentation"] == 1

    def answers(grounder, seed, n=20):
        grounder.reset(seed)
        return [grounder.ground(prompt, frame) for _ in range(n)]

    noisy = NoisyGrounder(miss_rate=0.3, wrong_object_rate=0.3, boundary_px=2)
    first, again, other = answers(noisy, 5), answers(noisy, 5), answers(noisy, 6)
    key = lambda rs: [None if r.mask is None else r.mask.tobytes() for r in rs]  # noqa: E731
    assert key(first) == key(again) and key(first) != key(other)
    assert all(r.mask is None for r in answers(NoisyGrounder(miss_rate=1.0), 0, 3))
    for r in answers(NoisyGrounder(miss_rate=0.0, wrong_object_rate=1.0, boundary_px=0), 0, 3):
        assert np.array_equal(r.mask, frame.privileged["segmentation"] == 2) and "wrong object" in r.detail
    shifts = answers(NoisyGrounder(miss_rate=0.0, wrong_object_rate=0.0, boundary_px=2), 1, 30)
    sizes = {int(r.mask.sum()) for r in shifts}
    assert min(sizes) < truth.sum() < max(sizes)  # both erosion and dilation happen
    for r in shifts:
        assert (r.mask <= truth).all() or (truth <= r.mask).all()  # one or the other, never a reshuffle
    with pytest.raises(ConfigError, match="miss_rate"):
        NoisyGrounder(miss_rate=1.5)


@pytest.mark.parametrize("answer, why", [
    (None, "not a GroundingResult"),
    (np.ones((48, 64), bool), "not a GroundingResult"),
    (GroundingResult(None, "nothing orange"), "not found: nothing orange"),
    (GroundingResult(np.ones((10, 10), bool)), "frame's size"),
    (GroundingResult(np.full((48, 64), 0.5)), "boolean"),
    (GroundingResult(np.zeros((48, 64), bool)), "empty"),
    (GroundingResult([[True]]), "frame's size"),
])
def test_check_mask_refuses_garbage(answer, why):
    mask, reason = check_mask(answer, (48, 64))
    assert mask is None and why in reason


def test_grounders_are_entry_point_plugins():
    assert {"oracle", "noisy"} <= set(available_grounders())
    assert isinstance(make_grounder("noisy", {"miss_rate": "0.25"}), Grounder)
    assert make_grounder("noisy", {"miss_rate": "0.25"}).miss_rate == 0.25
    with pytest.raises(PolicyError, match="unknown grounder 'sa2va'.*available: .*oracle"):
        make_grounder("sa2va")


def test_every_grounding_scene_has_its_prompt_and_target():
    for suite_name, prompts in PROMPTS.items():
        suite = get_suite(suite_name)
        assert len(prompts) == len(suite.scenes) == 5
        for prompt, objects in zip(prompts, suite.scenes):
            assert objects[0] == prompt.object  # the target is dropped first
    assert sorted(len(s) for s in get_suite("object-grounding").scenes) == [8, 9, 10, 11, 12]  # the paper's


# -- the envs and the runner --------------------------------------------------------------------------
class _Raising:
    name, requires_privileged = "raising", False

    def reset(self, seed):
        pass

    def ground(self, prompt, observation):
        raise RuntimeError("model weights not found")


class _Garbage(_Raising):
    name = "garbage"

    def ground(self, prompt, observation):
        return GroundingResult(np.full(observation.depth.shape, 7, np.int64))


class _RaisingOnReset(OracleGrounder):
    name = "raising_on_reset"

    def reset(self, seed):
        raise RuntimeError("no GPU for the model")


def _part_config(**grounding) -> RunConfig:
    return RunConfig(policy="antipodal", seeds=(0,), bench=resolve(suite="part-grounding"),
                     grounding=grounding or None)


def test_a_grounder_that_raises_or_returns_garbage_is_a_grounding_failure_and_the_run_goes_on():
    config = _part_config()
    env = gym.make("GroundedGrasp-Part-v0", config=config.bench.to_dict(), max_episode_steps=-1)
    policy = make_policy("antipodal")
    rows = []
    try:
        for grounder in (_Raising(), _Garbage(), _RaisingOnReset(), OracleGrounder()):
            env.unwrapped.grounder = grounder  # as make_grounder would have built it
            rows += list(run_episode(env, policy, config, 2, 0))
    finally:
        env.close()
    attempts = [r for r in rows if r["kind"] == "attempt"]
    episodes = [r for r in rows if r["kind"] == "episode"]
    assert len(attempts) == len(episodes) == 4
    assert [a["outcome"] for a in attempts[:3]] == ["grounding_failed"] * 3
    assert "RuntimeError: model weights not found" in attempts[0]["detail"]
    assert "boolean" in attempts[1]["detail"]
    assert attempts[2]["detail"] == "the grounder raised RuntimeError in reset(seed): no GPU for the model"
    assert attempts[3]["outcome"] != "grounding_failed"
    assert [e["grounding_failed"] for e in episodes] == [True, True, True, False]
    assert [e["attempts"] for e in episodes] == [0, 0, 0, 1]  # failures are excluded from the denominator
    metrics = compute_metrics(rows)
    assert metrics["grounding"]["grounding_failures"] == 3
    assert metrics["grounding"]["success_rate"]["denominator"] == 1
    assert metrics["success_rate"]["denominator"] == 1


def _trial_rows(seed: int) -> list[dict]:
    config = _part_config(grounder="noisy", grounder_options={"miss_rate": 0.0, "boundary_px": 3})
    env = gym.make("GroundedGrasp-Part-v0", config=config.bench.to_dict(), max_episode_steps=-1,
                   **config.grounding)
    try:
        rows = list(run_episode(env, make_policy("antipodal"), config, 4, seed))
    finally:
        env.close()
    return [{k: v for k, v in r.items() if k != "timing"} for r in rows]


def test_a_grounded_trial_is_deterministic_per_seed():
    first, again = _trial_rows(1), _trial_rows(1)
    assert json.dumps(first, sort_keys=True) == json.dumps(again, sort_keys=True)
    attempt = first[0]
    assert attempt["grounding"]["target"]["parts"] in (["handle_a"], ["handle_b"])  # "left" resolved
    assert attempt["grounding"]["grounder"] == "noisy" and attempt["grounding"]["precision"] >= 0.5
    assert first[1]["prompt"]["text"] == "the left handle of the pliers"


def test_a_grounding_run_writes_the_papers_table(tmp_path):
    config = RunConfig(policy="oracle", seeds=(0,), scenes=(1, 2), bench=resolve(suite="part-grounding"))
    summary = run_suite(make_policy("oracle"), config, tmp_path)
    table = (tmp_path / "summary.md").read_text()
    assert "| object | part prompt | oracle |" in table
    assert "| cup | the handle of the cup |" in table and "grounding failures (excluded)" in table
    g = summary["metrics"]["grounding"]
    assert set(g["per_scene"]) == {"part-grounding-1", "part-grounding-2"}
    assert g["success_rate"]["denominator"] + g["grounding_failures"] == 2
    assert len([r for r in read_rows(tmp_path / "episodes.jsonl") if r["kind"] == "episode"]) == 2


def test_grounding_settings_are_refused_on_other_suites():
    from grasp_bench.protocol.runner import make_env

    with pytest.raises(ConfigError, match="grounding suites only"):
        make_env(RunConfig(policy="antipodal", grounding={"grounder": "noisy"}))
    with pytest.raises(ConfigError, match="fallback"):
        gym.make("GroundedGrasp-Part-v0", fallback="best_guess")


@pytest.mark.parametrize("env_id", [
    "GroundedGrasp-Part-v0",
    pytest.param("GroundedGrasp-Object-v0", marks=pytest.mark.slow),  # 8-12 objects to settle: ~1 min
])
def test_check_env_passes_on_the_grounded_envs(env_id):
    assert env_id in GROUNDED_ENV_IDS
    env = gym.make(env_id)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        check_env(env.unwrapped)
    assert not [str(w.message) for w in caught if issubclass(w.category, UserWarning)]
    env.close()


# -- the semantic object set --------------------------------------------------------------------------
def test_every_part_prompt_names_labelled_pieces_of_its_object():
    from grasp_bench.scene.object_set import load_object_set

    semantic = load_object_set("semantic")
    for prompt in PROMPTS["part-grounding"]:
        parts = semantic.get(prompt.object).parts
        named = [p for p in parts if p == prompt.part or p.startswith(prompt.part + "_")]
        assert named and len(set(parts)) >= 2, (prompt, parts)  # the part, and something that is not it
    assert len({p for p in semantic.get("pliers").parts if p.startswith("handle_")}) == 2  # a left and a right
    for prompt in PROMPTS["object-grounding"]:
        semantic.get(prompt.object)


def test_the_semantic_set_regenerates_byte_identical(tmp_path):
    pytest.importorskip("manifold3d")
    import filecmp
    import subprocess
    import sys
    from pathlib import Path

    repo = Path(__file__).resolve().parents[1]
    subprocess.run([sys.executable, str(repo / "benchmarks" / "generate_semantic_set.py"), "--out", str(tmp_path)],
                   check=True, capture_output=True, cwd=tmp_path)
    shipped = repo / "object_sets" / "semantic"
    generated = sorted(p.relative_to(tmp_path) for p in tmp_path.rglob("*") if p.is_file())
    assert len(generated) == 2 + 3 * 25  # manifest, IR materials, and three files per object
    for relative in generated:
        assert filecmp.cmp(tmp_path / relative, shipped / relative, shallow=False), relative
