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
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from grasp_bench.errors import ConfigError
from grasp_bench.protocol.metrics import SIZE_CLASSES, compute_metrics
from grasp_bench.protocol.provenance import file_sha256, versions
from grasp_bench.protocol.tables import outcome_table, results_table

EPISODES_FILE = "episodes.jsonl"
SUMMARY_JSON = "summary.json"
SUMMARY_MD = "summary.md"


@dataclass(frozen=True)
class RunConfig:
    """What to evaluate and under which settings (all recorded in summary.json)."""

    policy: str
    suite: str = "delicate"
    seeds: tuple[int, ...] = (0,)
    scenes: tuple[int, ...] | None = None
    """Scene indices of the suite to run (None: all)."""
    noise: str = "fast"
    camera: str = "d435_848x480"
    executor_mode: str = "arm"
    backend: str = "pybullet"
    policy_options: dict = field(default_factory=dict)
    checkpoint: str | None = None
    pile_size: int = 6
    object_set: str = "delicate"
    grip_force_n: float = 20.0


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


def run_suite(
    policy,
    config: RunConfig,
    out_dir: Path,
    *,
    resume: bool = False,
    overwrite: bool = False,
    on_attempt: Callable[[dict], None] | None = None,
    env=None,
) -> dict:
    """Evaluate ``policy`` on every (scene, seed) of ``config``; returns the summary dict.

    ``resume`` keeps the finished episodes of an existing episodes.jsonl and runs the rest;
    ``overwrite`` starts afresh. Without either, an existing result folder is an error.
    """
    import gymnasium as gym

    from grasp_bench.envs.clutter_clear import PolicyFailure

    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    rows_path = out_dir / EPISODES_FILE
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

    own_env = env is None
    if own_env:
        kwargs = dict(noise=config.noise, camera=config.camera, executor_mode=config.executor_mode,
                      backend=config.backend, grip_force_n=config.grip_force_n)
        if config.suite == "pile":
            env = gym.make("ClutterClear-Pile-v0", object_set=config.object_set, pile_size=config.pile_size, **kwargs)
        else:
            env = gym.make("ClutterClear-Delicate-v0", suite=config.suite, **kwargs)
    base = env.unwrapped
    if config.suite == "pile":
        scenes = list(config.scenes) if config.scenes is not None else [0]
    else:
        n_scenes = len(base._suite.scenes)
        scenes = list(config.scenes) if config.scenes is not None else list(range(n_scenes))
        bad = [s for s in scenes if not 0 <= s < n_scenes]
        if bad:
            raise ConfigError(f"suite '{config.suite}' has scenes 0..{n_scenes - 1}; got {bad}")
    needs_gt = bool(getattr(policy, "requires_privileged", False))
    try:
        for scene in scenes:
            for seed in config.seeds:
                if (scene, seed) in done:
                    continue
                options = {"scene": scene} if config.suite != "pile" else {}
                pile_seed = seed if config.suite != "pile" else seed * 1000 + scene
                _, info = env.reset(seed=pile_seed, options=options)
                spec = base.scene_spec
                policy.reset(_policy_seed(scene, seed))
                from grasp_bench.scene.object_set import load_object_set

                object_set = load_object_set(spec.object_set)
                present_classes = {cls: 0 for cls in SIZE_CLASSES}
                for i in base._world.object_indices:
                    present_classes[object_set.get(spec.objects[i]).size_class] += 1
                removed_classes = {cls: 0 for cls in SIZE_CLASSES}
                attempt = 0
                end_reason = ""
                while True:
                    observation = base.observation_dataclass(privileged=needs_gt)
                    t0 = time.perf_counter()
                    try:
                        action = policy.plan(observation)
                    except Exception as exc:  # a faulty policy fails this attempt, never the run
                        action = PolicyFailure(f"{type(exc).__name__}: {exc}".strip()[:500])
                        tb = traceback.format_exc(limit=3)
                    else:
                        tb = None
                    plan_s = time.perf_counter() - t0
                    t1 = time.perf_counter()
                    _, reward, terminated, truncated, step_info = env.step(action)
                    step_s = time.perf_counter() - t1
                    result = step_info["attempt"]
                    size_class = None
                    if result["object_name"] is not None:
                        size_class = object_set.get(result["object_name"]).size_class
                        if result["outcome"] == "success":
                            removed_classes[size_class] += 1
                    row = {
                        "kind": "attempt", "policy": config.policy, "suite": config.suite,
                        "scene": scene, "scene_name": spec.name, "seed": seed, "attempt": attempt,
                        **result, "size_class": size_class,
                        "objects_remaining": step_info["objects_remaining"],
                        "timing": {"plan_s": round(plan_s, 4), "step_s": round(step_s, 4)},
                    }
                    if tb:
                        row["traceback"] = tb
                    writer.write(row)
                    if on_attempt is not None:
                        on_attempt(row)
                    attempt += 1
                    if terminated or truncated:
                        counts = base.counts
                        end_reason = ("cleared" if terminated else
                                      "two_consecutive_failures" if counts.consecutive_failures >= 2 else "attempt_cap")
                        break
                counts = base.counts
                writer.write({
                    "kind": "episode", "policy": config.policy, "suite": config.suite, "scene": scene,
                    "scene_name": spec.name, "seed": seed, "scene_spec": spec.to_dict(),
                    "objects_initial": counts.objects_initial,
                    "objects_removed_by_success": counts.successes,
                    "objects_remaining": counts.objects_remaining,
                    "attempts": counts.attempts, "successes": counts.successes,
                    "cleared": counts.objects_remaining == 0, "end_reason": end_reason,
                    "size_classes_present": present_classes, "size_classes_removed": removed_classes,
                })
    finally:
        writer.close()
        if own_env:
            env.close()
    return write_summary(out_dir, config)


def write_summary(out_dir: Path, config: RunConfig) -> dict:
    """Recompute the metrics from episodes.jsonl and write summary.json and summary.md."""
    from grasp_bench.scene.object_set import load_object_set

    rows = read_rows(Path(out_dir) / EPISODES_FILE)
    metrics = compute_metrics(rows)
    object_set = "delicate" if config.suite != "pile" else config.object_set
    loaded = load_object_set(object_set)
    checkpoint_hash = None
    if config.checkpoint:
        try:
            checkpoint_hash = file_sha256(Path(config.checkpoint))
        except OSError:
            checkpoint_hash = None
    summary = {
        "format": "grasp-bench-results/1",
        "config": {**asdict(config), "seeds": list(config.seeds),
                   "scenes": None if config.scenes is None else list(config.scenes)},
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
    header = (f"Suite `{cfgs[0]['suite']}`, seeds {seeds}, noise `{cfgs[0]['noise']}`, "
              f"camera `{cfgs[0]['camera']}`, executor `{cfgs[0]['executor_mode']}`, backend `{cfgs[0]['backend']}`.\n")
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
        summary = {"config": {"policy": first["policy"], "suite": first["suite"], "seeds": sorted({r["seed"] for r in rows if "seed" in r}),
                              "noise": "?", "camera": "?", "executor_mode": "?", "backend": "?"}}
    summary["metrics"] = compute_metrics(rows)
    return summary
