"""Replay one episode of a result folder: rebuild its exact state from the seed and execute it again.

An episode is ``(scene, seed)``: the env's reset rebuilds the same settled scene and the same sensor
and executor streams (``grasp_bench.seeding``), so executing the same grasps again gives the same
attempts, bit for bit. The grasps come from the rows themselves when they carry their ``proposals``
block (``recording/attempt_record.py``; no policy, weights or GPU needed), or from the run's policy,
rebuilt from run.json / summary.json and reseeded as the runner seeds it (rows written before the
block existed, or ``rerun_policy=True``). Each replayed row is compared with the recorded one, field by
field (timings and tracebacks aside): the replay reproduces the episode when none differs.

Bit for bit holds for a run made with this code's command grids (``versions.command_grids``: IK answers
and jaw openings rounded, so that other SIMD kernels' last bits do not reach the physics) and, for a
policy whose own numerics differ between kernel sets, on the CPU kernels it was recorded on
(``versions.cpu_kernels``). The replay reports both so that a difference can be read for what it is.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from grasp_bench.config import BenchConfig, recorded_settings, with_overrides
from grasp_bench.errors import ConfigError, ResultsError
from grasp_bench.grasp import GRASP_ARRAY_LEN, GraspSet
from grasp_bench.protocol.provenance import command_grids, cpu_kernels
from grasp_bench.protocol.runner import EPISODES_FILE, RUN_JSON, SUMMARY_JSON, RunConfig, make_env, read_rows, run_episode

__all__ = ["AttemptReplay", "EpisodeReplay", "RecordedPolicy", "load_run_config", "recorded_action", "recorded_cpu_kernels", "recorded_version",
           "replay_episode"]

IGNORED_KEYS = frozenset({"timing", "traceback"})
"""Row fields a replay does not reproduce: wall-clock timings and a policy's own traceback text."""


@dataclass(frozen=True)
class AttemptReplay:
    """One attempt: its recorded row and the row the replay produced (None: the replay ended before)."""

    recorded: dict
    replayed: dict | None

    @property
    def attempt(self) -> int:
        return int(self.recorded["attempt"])

    @property
    def differences(self) -> list[str]:
        """Each recorded field the replay gave otherwise, as "field: recorded -> replayed"."""
        if self.replayed is None:
            return ["the replayed episode ended before this attempt"]
        return [f"{key}: {value!r} -> {self.replayed.get(key)!r}" for key, value in sorted(self.recorded.items())
                if key not in IGNORED_KEYS and self.replayed.get(key) != value]


@dataclass(frozen=True)
class EpisodeReplay:
    """What replaying ``(scene, seed)`` of a run gave, attempt by attempt."""

    run: Path
    scene: int
    seed: int
    source: str
    """"recorded grasps" (the rows' proposals) or "policy" (the run's policy, rebuilt)."""
    attempts: list[AttemptReplay]
    recorded_kernels: dict | None = None
    """The CPU kernels the run recorded (``versions.cpu_kernels``; None: the run predates the field)."""
    kernels_here: dict | None = None
    """This machine's (``provenance.cpu_kernels``)."""
    recorded_grids: dict | None = None
    """The command grids the run was made with (``versions.command_grids``; None: before the grids)."""
    grids_here: dict | None = None
    """This code's (``provenance.command_grids``)."""

    @property
    def same_grids(self) -> bool:
        """Whether the run put its IK answers and jaw openings on the grids this code does. If not, its
        marginal grasps need not end as they do now, on any machine."""
        return self.recorded_grids == self.grids_here

    @property
    def same_kernels(self) -> bool | None:
        """Whether the run was recorded on the CPU kernels this replay ran on (None: not recorded). Only
        then is a bit-for-bit replay promised; on other kernels a marginal contact can end otherwise."""
        if self.recorded_kernels is None or self.kernels_here is None:
            return None
        return self.recorded_kernels == self.kernels_here

    @property
    def reproduced(self) -> bool:
        """True when every replayed attempt equals its recorded row."""
        return all(not a.differences for a in self.attempts)


def load_run_config(run_dir: Path) -> RunConfig:
    """The RunConfig a result folder was run with (run.json, else summary.json; both formats)."""
    run_dir = Path(run_dir)
    for name in (RUN_JSON, SUMMARY_JSON):
        path = run_dir / name
        if path.is_file():
            try:
                config = json.loads(path.read_text(encoding="utf-8"))["config"]
            except (json.JSONDecodeError, KeyError) as exc:
                raise ResultsError(f"{path} does not say what was run ({exc}); replay needs run.json or "
                                   f"summary.json as `grasp-bench evaluate` writes them") from exc
            settings = recorded_settings(config, fill_defaults=False)
            bench = with_overrides(BenchConfig(), settings)
            return RunConfig(policy=config["policy"], seeds=tuple(config["seeds"]),
                             scenes=None if config.get("scenes") is None else tuple(config["scenes"]),
                             policy_options=dict(config.get("policy_options") or {}),
                             checkpoint=config.get("checkpoint"), bench=bench, grounding=config.get("grounding"))
    raise ConfigError(f"{run_dir} holds neither {RUN_JSON} nor {SUMMARY_JSON}; pass a folder written by "
                      f"`grasp-bench evaluate`")


def recorded_version(run_dir: Path, key: str):
    """``versions[key]`` as a run's summary.json (or run.json) recorded it; None where neither has it."""
    for name in (SUMMARY_JSON, RUN_JSON):
        path = Path(run_dir) / name
        if path.is_file():
            try:
                value = (json.loads(path.read_text(encoding="utf-8")).get("versions") or {}).get(key)
            except (json.JSONDecodeError, AttributeError):
                continue
            if value is not None:
                return value
    return None


def recorded_cpu_kernels(run_dir: Path) -> dict | None:
    """The ``versions.cpu_kernels`` a run's summary.json (or run.json) recorded; None where neither has it."""
    return recorded_version(run_dir, "cpu_kernels")


def recorded_action(row: dict):
    """The action that gives ``row``'s attempt again: the recorded policy failure, an empty set, or a
    GraspSet of ``n_proposed`` rows whose examined top holds the recorded proposals at their original
    indices (the other rows score below all of them, so the filter never examines them). None when the
    row predates the ``proposals`` block and needs grasps."""
    from grasp_bench.envs.clutter_clear import PolicyFailure
    from grasp_bench.outcome import Outcome
    from grasp_bench.recording.attempt_record import decode_proposals

    outcome = Outcome(row["outcome"])
    if outcome in (Outcome.POLICY_ERROR, Outcome.POLICY_TIMEOUT):
        return PolicyFailure(row.get("detail", ""), outcome)
    if outcome is Outcome.NO_GRASP:
        return GraspSet.empty()
    block = row.get("proposals")
    if block is None:
        return None
    top = decode_proposals(block)
    n = int(row["n_proposed"])
    filler = np.zeros(GRASP_ARRAY_LEN)
    filler[[0, 1, 2, 3]] = (float(top.scores.min()) - 1.0, 0.02, 0.02, 0.02)  # score, width, height, depth
    filler[4:13] = np.eye(3).ravel()
    filler[13:16] = (0.0, 0.0, 1.0)
    filler[16] = -1.0
    rows = np.tile(filler, (n, 1))
    rows[np.asarray(block["index"], dtype=int)] = top.array
    return GraspSet(rows)


class RecordedPolicy:
    """A policy that plays back the recorded actions of an episode's attempt rows, in order."""

    requires_privileged = False

    def __init__(self, rows: list[dict]):
        self._actions = [recorded_action(r) for r in rows]
        self._next = 0

    @property
    def complete(self) -> bool:
        """True when every row carries what its action needs."""
        return all(a is not None for a in self._actions)

    def reset(self, seed: int) -> None:
        """Start again from the episode's first attempt (the seed is not needed: nothing is drawn)."""
        self._next = 0

    def plan(self, observation):
        """The next recorded action (camera frame, as the policy returned it)."""
        if self._next >= len(self._actions):
            raise ResultsError("the replay asked for more attempts than the episode recorded")
        action = self._actions[self._next]
        self._next += 1
        return action


def _episode_rows(run_dir: Path, scene: int, seed: int) -> list[dict]:
    rows_path = Path(run_dir) / EPISODES_FILE
    if not rows_path.is_file():
        raise ConfigError(f"{run_dir} holds no {EPISODES_FILE}; pass a folder written by `grasp-bench evaluate`")
    rows = read_rows(rows_path)
    attempts = sorted((r for r in rows if r.get("kind") == "attempt" and (r.get("scene"), r.get("seed")) == (scene, seed)),
                      key=lambda r: r["attempt"])
    if not attempts:
        held = sorted({(r.get("scene"), r.get("seed")) for r in rows if r.get("kind") == "episode"}, key=str)
        raise ConfigError(f"{run_dir} holds no attempts of scene {scene}, seed {seed}; it holds (scene, seed) "
                          f"{held[:12]}{' ...' if len(held) > 12 else ''}")
    return attempts


def replay_episode(run_dir: Path, scene: int, seed: int, attempt: int | None = None, rerun_policy: bool = False,
                   recorder=None) -> EpisodeReplay:
    """Replay ``(scene, seed)`` of ``run_dir`` up to ``attempt`` (0-based; None: the whole episode)
    and compare each attempt with its row. ``rerun_policy``: ask the run's policy again even where the
    rows carry their grasps. ``recorder`` (``grasp_bench.recording.recorder``) watches the replay."""
    run_dir = Path(run_dir)
    config = load_run_config(run_dir)
    recorded = _episode_rows(run_dir, scene, seed)
    if attempt is not None:
        if not 0 <= attempt < len(recorded):
            raise ConfigError(f"scene {scene}, seed {seed} of {run_dir} has attempts 0..{len(recorded) - 1}; "
                              f"got --attempt {attempt}")
        recorded = recorded[: attempt + 1]
    policy = RecordedPolicy(recorded)
    source = "recorded grasps"
    if rerun_policy or not policy.complete:
        from grasp_bench.protocol.worker import PolicySpec

        policy = PolicySpec(config.policy, config.policy_options, config.checkpoint)()
        source = "policy"
    env = make_env(config, privileged=bool(getattr(policy, "requires_privileged", False)),
                   render_mode=None if recorder is None else recorder.render_mode)
    replayed: list[dict] = []
    episode = run_episode(env, policy, config, scene, seed, recorder)
    try:
        for row in episode:
            if row["kind"] != "attempt":
                break
            replayed.append(row)
            if len(replayed) == len(recorded):
                break
    finally:
        episode.close()
        if recorder is not None:
            recorder.end_episode()  # a replay stopped at --attempt never reaches the episode's end
        env.close()
    pairs = [AttemptReplay(r, replayed[i] if i < len(replayed) else None) for i, r in enumerate(recorded)]
    return EpisodeReplay(run=run_dir, scene=scene, seed=seed, source=source, attempts=pairs,
                         recorded_kernels=recorded_cpu_kernels(run_dir), kernels_here=cpu_kernels(),
                         recorded_grids=recorded_version(run_dir, "command_grids"), grids_here=command_grids())
