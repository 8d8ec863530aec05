"""The protocol runner: one policy against a suite of scenes x seeds, every attempt written as it happens.

Files in the output folder:
- ``episodes.jsonl``: one JSON line per attempt (``"kind": "attempt"``) and one per finished episode
  (``"kind": "episode"``), flushed and fsynced as they are produced, so a crash loses nothing;
- ``summary.json``: provenance (versions, object-set hash, seeds, config) and the metrics;
- ``summary.md``: the table in the paper's layout.
Everything in the summary is recomputed from the rows (``grasp-bench show`` does the same).
Timings live under each row's ``"timing"`` key, which determinism checks ignore.
"""

from __future__ import annotations

import json
import os
import time
import traceback
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from grasp_bench.config import SHORTHANDS, BenchConfig, flatten, recorded_settings
from grasp_bench.errors import ConfigError
from grasp_bench.observation import Observation
from grasp_bench.protocol.metrics import compute_metrics
from grasp_bench.protocol.provenance import file_sha256, versions
from grasp_bench.protocol.tables import outcome_table, results_table

EPISODES_FILE = "episodes.jsonl"
SUMMARY_JSON = "summary.json"
SUMMARY_MD = "summary.md"


@dataclass(frozen=True)
class RunConfig:
    """What to evaluate (policy, seeds, scenes) and under which settings (all recorded in summary.json)."""

    policy: str
    seeds: tuple[int, ...] = (0,)
    scenes: tuple[int, ...] | None = None
    """Scene indices of the suite to run (None: all)."""
    policy_options: dict = field(default_factory=dict)
    checkpoint: str | None = None
    bench: BenchConfig = field(default_factory=BenchConfig)
    """Every setting of the episode: scene, sensor, executor, physics, protocol."""

    @property
    def suite(self) -> str:
        return self.bench.scene.suite

    def to_dict(self) -> dict:
        """JSON-able, as summary.json records it."""
        return {"policy": self.policy, "seeds": list(self.seeds),
                "scenes": None if self.scenes is None else list(self.scenes),
                "policy_options": dict(self.policy_options), "checkpoint": self.checkpoint,
                "bench": self.bench.to_dict()}


class _RowWriter:
    """Appends JSON lines and makes each durable before returning."""

    def __init__(self, path: Path, mode: str):
        self._f = open(path, mode, encoding="utf-8")

    def write(self, row: dict) -> None:
        self._f.write(json.dumps(row, sort_keys=True) + "\n")
        self._f.flush()
        os.fsync(self._f.fileno())

    def close(self) -> None:
        self._f.close()


def read_rows(path: Path) -> list[dict]:
    """The rows of an episodes.jsonl; a torn last line (a crash mid-write) is dropped."""
    rows = []
    with open(path, encoding="utf-8") as f:
        for line in f:
            line = line.strip()
            if not line:
                continue
            try:
                rows.append(json.loads(line))
            except json.JSONDecodeError:
                break
    return rows


def _episode_key(row: dict) -> tuple[int, int]:
    return int(row["scene"]), int(row["seed"])


def _policy_seed(scene: int, seed: int) -> int:
    return int(np.random.SeedSequence([seed, scene, 0x90_11C7]).generate_state(1)[0])


def _env_seed(config: RunConfig, scene: int, seed: int) -> int:
    """The env's reset seed: the evaluation seed for a fixed suite (the suite derives the drop seed),
    one seed per (scene, seed) for random piles."""
    return seed * 1000 + scene if config.suite == "pile" else seed


def _suite_scenes(config: RunConfig) -> list[int]:
    """The scene indices to run, checked against the suite."""
    from grasp_bench.scene.suites import get_suite

    if config.suite == "pile":
        return list(config.scenes) if config.scenes is not None else [0]
    n_scenes = len(get_suite(config.suite).scenes)
    scenes = list(config.scenes) if config.scenes is not None else list(range(n_scenes))
    bad = [s for s in scenes if not 0 <= s < n_scenes]
    if bad:
        raise ConfigError(f"suite '{config.suite}' has scenes 0..{n_scenes - 1}; got {bad}")
    return scenes


def make_env(config: RunConfig, privileged: bool = False):
    """The registered Gym env that ``config`` describes (``privileged``: ground truth in ``info``)."""
    import gymnasium as gym

    env_id = "ClutterClear-Pile-v0" if config.suite == "pile" else "ClutterClear-Delicate-v0"
    return gym.make(env_id, config=config.bench.to_dict(), privileged=privileged)


def _open_rows(rows_path: Path, resume: bool, overwrite: bool) -> tuple[_RowWriter, set[tuple[int, int]]]:
    """A writer for ``rows_path`` and the (scene, seed) episodes it already holds (kept on ``resume``)."""
    done: set[tuple[int, int]] = set()
    kept: list[dict] = []
    if rows_path.exists() and not overwrite:
        if not resume:
            raise ConfigError(
                f"{rows_path} exists; pass --resume to finish that run or --overwrite to start again"
            )
        old = read_rows(rows_path)
        done = {_episode_key(r) for r in old if r.get("kind") == "episode"}
        kept = [r for r in old if _episode_key(r) in done]
    writer = _RowWriter(rows_path, "w")
    for row in kept:
        writer.write(row)
    return writer, done


def run_suite(
    policy,
    config: RunConfig,
    out_dir: Path,
    *,
    resume: bool = False,
    overwrite: bool = False,
    on_attempt: Callable[[dict], None] | None = None,
) -> dict:
    """Evaluate ``policy`` on every (scene, seed) of ``config``; returns the summary dict.

    ``resume`` keeps the finished episodes of an existing episodes.jsonl and runs the rest;
    ``overwrite`` starts afresh. Without either, an existing result folder is an error.
    """
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    scenes = _suite_scenes(config)
    writer, done = _open_rows(out_dir / EPISODES_FILE, resume, overwrite)
    env = make_env(config, privileged=bool(getattr(policy, "requires_privileged", False)))
    try:
        for scene in scenes:
            for seed in config.seeds:
                if (scene, seed) in done:
                    continue
                for row in run_episode(env, policy, config, scene, seed):
                    writer.write(row)
                    if on_attempt is not None and row["kind"] == "attempt":
                        on_attempt(row)
    finally:
        writer.close()
        env.close()
    return write_summary(out_dir, config)


def run_episode(env, policy, config: RunConfig, scene: int, seed: int) -> Iterator[dict]:
    """One episode through the public Gym API: yields each attempt's row as it happens, then the
    episode's row. Every fact in a row comes from the env's ``info``; this loop only times and writes."""
    from grasp_bench.envs.clutter_clear import PolicyFailure

    obs, info = env.reset(seed=_env_seed(config, scene, seed), options={} if config.suite == "pile" else {"scene": scene})
    policy.reset(_policy_seed(scene, seed))
    head = {"policy": config.policy, "suite": config.suite, "scene": scene, "scene_name": info["scene"]["name"],
            "seed": seed}
    first, done = info, False
    while not done:
        observation = Observation.from_gym(obs, info.get("privileged"))
        t0 = time.perf_counter()
        try:
            action, tb = policy.plan(observation), None
        except Exception as exc:  # a faulty policy fails this attempt, never the run
            action = PolicyFailure(f"{type(exc).__name__}: {exc}".strip()[:500])
            tb = traceback.format_exc(limit=3)
        t1 = time.perf_counter()
        obs, _, terminated, truncated, info = env.step(action)
        timing = {"plan_s": round(t1 - t0, 4), "step_s": round(time.perf_counter() - t1, 4)}
        done = terminated or truncated
        row = {"kind": "attempt", **head, "attempt": info["attempts"] - 1, **info["attempt"],
               "size_class": info["size_class"], "objects_remaining": info["objects_remaining"], "timing": timing}
        yield row if tb is None else {**row, "traceback": tb}
    yield {
        "kind": "episode", **head, "scene_spec": first["scene"],
        "objects_initial": info["objects_initial"], "objects_removed_by_success": info["successes"],
        "objects_remaining": info["objects_remaining"], "attempts": info["attempts"], "successes": info["successes"],
        "cleared": info["objects_remaining"] == 0, "end_reason": info["end_reason"],
        "size_classes_present": info["size_classes_present"], "size_classes_removed": info["size_classes_removed"],
    }


def write_summary(out_dir: Path, config: RunConfig) -> dict:
    """Recompute the metrics from episodes.jsonl and write summary.json and summary.md."""
    from grasp_bench.scene.object_set import load_object_set
    from grasp_bench.scene.suites import get_suite

    rows = read_rows(Path(out_dir) / EPISODES_FILE)
    metrics = compute_metrics(rows)
    scene = config.bench.scene
    loaded = load_object_set(scene.object_set if scene.suite == "pile" else get_suite(scene.suite).object_set)
    checkpoint_hash = None
    if config.checkpoint:
        try:
            checkpoint_hash = file_sha256(Path(config.checkpoint))
        except OSError:
            checkpoint_hash = None
    summary = {
        # /2: the settings are the nested tree under config.bench (/1 had flat keys; both still read).
        "format": "grasp-bench-results/2",
        "config": config.to_dict(),
        "object_set": {"name": loaded.name, "content_hash": loaded.content_hash},
        "checkpoint_sha256": checkpoint_hash,
        "versions": versions(),
        "metrics": metrics,
    }
    with open(Path(out_dir) / SUMMARY_JSON, "w", encoding="utf-8") as f:
        json.dump(summary, f, indent=2, sort_keys=True)
    with open(Path(out_dir) / SUMMARY_MD, "w", encoding="utf-8") as f:
        f.write(render_markdown([(config.policy, summary)]))
    return summary


def render_markdown(columns: Sequence[tuple[str, dict]]) -> str:
    """The Markdown report of one or more runs: the paper-layout table, then outcome counts."""
    pairs = [(label, s["metrics"]) for label, s in columns]
    cfgs = [s["config"] for _, s in columns]
    seeds = sorted({x for c in cfgs for x in c["seeds"]})
    first = recorded_settings(cfgs[0], fill_defaults=False)
    shown = {key: first.get(SHORTHANDS[key], "?") for key in ("suite", "noise", "camera", "executor_mode", "backend")}
    header = (f"Suite `{shown['suite']}`, seeds {seeds}, noise `{shown['noise']}`, camera `{shown['camera']}`, "
              f"executor `{shown['executor_mode']}`, backend `{shown['backend']}`.\n")
    if "bench" in cfgs[0]:
        defaults = flatten(BenchConfig())
        changed = [f"`{k}={v}`" for k, v in first.items() if defaults.get(k) != v and k not in SHORTHANDS.values()]
        if changed:
            header += f"Other settings off their defaults: {', '.join(changed)}.\n"
    made = sorted({
        (s.get("versions", {}).get("grasp_bench"), s.get("versions", {}).get("pybullet"),
         (s.get("object_set") or {}).get("content_hash", "")[:12])
        for _, s in columns if "versions" in s
    })
    for version, pybullet_version, object_hash in made:
        header += f"grasp-bench {version}, pybullet {pybullet_version}, object set sha256 {object_hash}.\n"
    header += "\n"
    return header + results_table(pairs) + "\nAttempt outcomes:\n\n" + outcome_table(pairs)


def load_summary(path: Path) -> dict:
    """A result folder's summary, recomputed from its rows (so a crashed run can still be shown)."""
    path = Path(path)
    folder = path.parent if path.is_file() else path
    rows_path = folder / EPISODES_FILE
    summary_path = folder / SUMMARY_JSON
    if not rows_path.exists():
        raise ConfigError(f"{folder} holds no {EPISODES_FILE}; point at a folder written by `grasp-bench evaluate`")
    summary = {}
    if summary_path.exists():
        try:
            summary = json.loads(summary_path.read_text(encoding="utf-8"))
        except json.JSONDecodeError as exc:
            raise ConfigError(f"{summary_path} is not valid JSON ({exc})") from exc
    rows = read_rows(rows_path)
    if not summary:
        first = next((r for r in rows if r.get("kind") == "episode"), None)
        if first is None:
            raise ConfigError(f"{rows_path} holds no finished episode yet")
        # No summary.json (a crashed run): the rows name the suite; other settings are unknown.
        summary = {"config": {"policy": first["policy"], "suite": first["suite"],
                              "seeds": sorted({r["seed"] for r in rows if "seed" in r})}}
    summary["metrics"] = compute_metrics(rows)
    return summary
