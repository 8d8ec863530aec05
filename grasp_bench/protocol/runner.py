"""The protocol runner: one policy against a suite of scenes x seeds, every attempt written as it happens.

Files in the output folder:
- ``episodes.jsonl``: one JSON line per attempt (``"kind": "attempt"``) and one per finished episode
  (``"kind": "episode"``), flushed and fsynced as they are produced, so a crash loses nothing;
- ``run.json``: what was asked (run config, object-set and checkpoint hashes), written before the first
  row, so ``--resume`` can refuse a run with other arguments;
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
from typing import TYPE_CHECKING

from grasp_bench.config import SHORTHANDS, BenchConfig, flatten, recorded_settings
from grasp_bench.errors import ConfigError, ResultsError
from grasp_bench.observation import Observation
from grasp_bench.protocol.metrics import compute_metrics
from grasp_bench.protocol.provenance import file_sha256, versions
from grasp_bench.protocol.tables import outcome_table, results_table
from grasp_bench.seeding import env_reset_seed, policy_seed
from grasp_bench.protocol.worker import PolicyFault, PolicySpec, PolicyTimeout, PolicyWorker

if TYPE_CHECKING:
    from grasp_bench.policies.base import Policy

EPISODES_FILE = "episodes.jsonl"
SUMMARY_JSON = "summary.json"
SUMMARY_MD = "summary.md"
RUN_JSON = "run.json"
RESULT_FILES = (EPISODES_FILE, RUN_JSON, SUMMARY_JSON, SUMMARY_MD)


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
    grounding: dict | None = None
    """Grounding suites only: ``{"grounder": name, "grounder_options": {...}, "fallback": "none"}`` (the
    ``GroundedGraspEnv`` keywords); None: the env's defaults (the oracle grounder, no fallback)."""

    @property
    def suite(self) -> str:
        return self.bench.scene.suite

    def to_dict(self) -> dict:
        """JSON-able, as summary.json records it."""
        return {"policy": self.policy, "seeds": list(self.seeds),
                "scenes": None if self.scenes is None else list(self.scenes),
                "policy_options": dict(self.policy_options), "checkpoint": self.checkpoint,
                "bench": self.bench.to_dict(), **({"grounding": dict(self.grounding)} if self.grounding else {})}


def _write_atomically(path: Path, text: str) -> None:
    """Replace ``path`` by ``text`` all at once: a crash leaves either the old file or the new one."""
    tmp = path.with_name(path.name + ".tmp")
    with open(tmp, "w", encoding="utf-8") as f:
        f.write(text)
        f.flush()
        os.fsync(f.fileno())
    os.replace(tmp, path)
    directory = os.open(path.parent, os.O_RDONLY)
    try:
        os.fsync(directory)  # the rename itself survives a power cut
    finally:
        os.close(directory)


def _row_line(row: dict) -> str:
    return json.dumps(row, sort_keys=True) + "\n"


class _RowWriter:
    """Appends JSON lines and makes each durable before returning.

    Nothing in the folder is touched before the first row arrives, that is once the run has started
    cleanly (settings checked, the first scene built): a bad argument leaves an existing result as it was.
    At that first row the old run is moved aside (``overwrite``: each file to ``NAME.old``), ``run.json``
    records what was asked, and the rows kept by a resume are written to a new file renamed over the old
    one, so a crash at any moment leaves every finished episode on disk."""

    def __init__(self, out_dir: Path, kept: Sequence[dict], record: dict, replace_old: bool):
        self._out_dir, self._kept, self._record, self._replace_old = out_dir, list(kept), record, replace_old
        self._f = None

    def _start(self) -> None:
        self._out_dir.mkdir(parents=True, exist_ok=True)
        if self._replace_old:
            for name in RESULT_FILES:
                old, aside = self._out_dir / name, self._out_dir / f"{name}.old"
                if old.exists():
                    os.replace(old, aside)
                elif aside.exists():
                    aside.unlink()  # from an older replaced run: the .old files describe one run
        _write_atomically(self._out_dir / RUN_JSON, json.dumps(self._record, indent=2, sort_keys=True) + "\n")
        rows_path = self._out_dir / EPISODES_FILE
        _write_atomically(rows_path, "".join(_row_line(r) for r in self._kept))
        self._f = open(rows_path, "a", encoding="utf-8")

    def write(self, row: dict) -> None:
        if self._f is None:
            self._start()
        self._f.write(_row_line(row))
        self._f.flush()
        os.fsync(self._f.fileno())

    def close(self) -> None:
        if self._f is not None:
            self._f.close()


def read_rows(path: Path) -> list[dict]:
    """The rows of an episodes.jsonl. A torn last line (a crash mid-write) is dropped; a line that does
    not parse anywhere else means the file was damaged, and raises ResultsError naming the line."""
    rows = []
    with open(path, encoding="utf-8", errors="replace") as f:
        lines = [(number, line.strip()) for number, line in enumerate(f, start=1) if line.strip()]
    for i, (number, line) in enumerate(lines):
        try:
            row = json.loads(line)
        except json.JSONDecodeError:
            row = None
        if isinstance(row, dict) and "kind" in row:
            rows.append(row)
        elif i < len(lines) - 1:
            raise ResultsError(
                f"{path} line {number} is not a result row ({line[:60]!r}); the file was damaged after it was "
                f"written: restore it from a copy, or rerun with --overwrite"
            )
    return rows


def _episode_key(row: dict) -> tuple[int, int]:
    return int(row["scene"]), int(row["seed"])


def _suite_scenes(config: RunConfig) -> list[int]:
    """The scene indices to run, checked against the suite."""
    from grasp_bench.scene.suites import get_suite

    if config.suite == "pile":
        scenes = list(config.scenes) if config.scenes is not None else [0]
        if any(s < 0 for s in scenes):
            raise ConfigError(f"pile scenes are indices >= 0 (each a new random pile), got {scenes}")
        return scenes
    n_scenes = len(get_suite(config.suite).scenes)
    scenes = list(config.scenes) if config.scenes is not None else list(range(n_scenes))
    bad = [s for s in scenes if not 0 <= s < n_scenes]
    if bad:
        raise ConfigError(f"suite '{config.suite}' has scenes 0..{n_scenes - 1}; got {bad}")
    return scenes


def make_env(config: RunConfig, privileged: bool = False, render_mode: str | None = None):
    """The registered Gym env that ``config`` describes (``privileged``: ground truth in ``info``;
    ``render_mode``: the env's, for recordings)."""
    import gymnasium as gym

    from grasp_bench.scene.grounding_suites import GROUNDED_SUITES, grounding_kind

    env_id = "ClutterClear-Pile-v0" if config.suite == "pile" else "ClutterClear-Delicate-v0"
    extra = {}
    if config.suite in GROUNDED_SUITES:  # one grounded grasp per episode (envs.grounded)
        env_id = f"GroundedGrasp-{grounding_kind(config.suite).capitalize()}-v0"
        extra = dict(config.grounding or {})
    elif config.grounding:
        raise ConfigError(f"grounding settings apply to the grounding suites only, not to {config.suite!r}")
    # The env applies the attempt cap itself (protocol.max_attempts); the spec's TimeLimit, meant for
    # plain Gym loops, must not cut a run whose configured cap is above it.
    return gym.make(env_id, config=config.bench.to_dict(), privileged=privileged, max_episode_steps=-1,
                    render_mode=render_mode, **extra)


def _check_out_dir(out_dir: Path) -> None:
    """``out_dir`` can hold results: a folder (or none yet) inside a folder this user may write to."""
    if out_dir.exists() and not out_dir.is_dir():
        raise ConfigError(f"--out {out_dir} is a file; pass a folder (it is created if missing)")
    existing = next(p for p in (out_dir, *out_dir.parents) if p.exists())
    if not existing.is_dir() or not os.access(existing, os.W_OK | os.X_OK):
        raise ConfigError(f"cannot write results under {existing} (permission denied); pass an --out you can write to")


def _run_record(config: RunConfig) -> dict:
    """What was asked, as run.json and summary.json record it: the run config, the object set and the
    checkpoint's hash."""
    from grasp_bench.scene.object_set import load_object_set
    from grasp_bench.scene.suites import get_suite

    scene = config.bench.scene
    loaded = load_object_set(scene.object_set if scene.suite == "pile" else get_suite(scene.suite).object_set)
    checkpoint_hash = None
    if config.checkpoint:
        try:
            checkpoint_hash = file_sha256(Path(config.checkpoint))
        except OSError:
            checkpoint_hash = None
    return {"config": config.to_dict(), "object_set": {"name": loaded.name, "content_hash": loaded.content_hash},
            "checkpoint_sha256": checkpoint_hash}


def _recorded_run(out_dir: Path) -> dict | None:
    """What an existing result folder says it was asked: run.json, or summary.json for runs written
    before run.json existed; None when neither is there (a run that crashed before either)."""
    for name in (RUN_JSON, SUMMARY_JSON):
        path = out_dir / name
        if path.exists():
            try:
                return json.loads(path.read_text(encoding="utf-8"))
            except json.JSONDecodeError as exc:
                raise ResultsError(f"{path} is not valid JSON ({exc}); rerun with --overwrite") from exc
    return None


def _run_differences(recorded: dict, record: dict) -> list[str]:
    """Each field on which a recorded run and the run asked for now differ, as "field: then -> now"."""
    then, now = recorded.get("config") or {}, record["config"]
    pairs = [("policy", then.get("policy"), now["policy"]),
             ("policy options", then.get("policy_options", {}), now["policy_options"]),
             ("checkpoint sha256", recorded.get("checkpoint_sha256"), record["checkpoint_sha256"]),
             ("object set sha256", (recorded.get("object_set") or {}).get("content_hash"),
              record["object_set"]["content_hash"]),
             ("seeds", then.get("seeds"), now["seeds"]), ("scenes", then.get("scenes"), now["scenes"]),
             ("grounding", then.get("grounding"), now.get("grounding"))]
    settings_then, settings_now = recorded_settings(then), recorded_settings(now)
    pairs += [(key, settings_then.get(key), value) for key, value in settings_now.items()]
    return [f"{name} was {old!r}, now {new!r}" for name, old, new in pairs if old != new]


def _check_same_run(out_dir: Path, rows: list[dict], config: RunConfig, scenes: list[int], record: dict) -> None:
    """Refuse to finish a run in ``out_dir`` with other arguments than it was started with."""
    fix = "rerun with the recorded values, or pass --overwrite (or another --out) to start a new run"
    recorded = _recorded_run(out_dir)
    if recorded is not None:
        differences = _run_differences(recorded, record)
        if differences:
            raise ResultsError(f"--resume: {out_dir} holds another run ({'; '.join(differences)}); {fix}")
    planned = {(scene, seed) for scene in scenes for seed in config.seeds}
    foreign = sorted({(r.get("scene"), r.get("seed")) for r in rows} - planned, key=str)
    if foreign:
        raise ResultsError(f"--resume: {out_dir} holds (scene, seed) {foreign[:5]}, which this run does not ask for; {fix}")
    policies = sorted({str(r.get("policy")) for r in rows} - {config.policy})
    if policies:
        raise ResultsError(f"--resume: {out_dir} holds rows of policy {policies[0]!r}, not {config.policy!r}; {fix}")


def _open_rows(out_dir: Path, config: RunConfig, scenes: list[int], resume: bool,
               overwrite: bool) -> tuple[_RowWriter, set[tuple[int, int]]]:
    """A writer for ``out_dir`` and the (scene, seed) episodes it already holds (kept on ``resume``).
    Only reads: every refusal happens here, before anything is written."""
    if resume and overwrite:
        raise ConfigError("--resume and --overwrite exclude each other: pass --resume to finish the run in --out, "
                          "--overwrite to replace it")
    _check_out_dir(out_dir)
    record = {"format": "grasp-bench-run/1", **_run_record(config)}
    rows_path = out_dir / EPISODES_FILE
    done: set[tuple[int, int]] = set()
    kept: list[dict] = []
    if rows_path.exists() and not overwrite:
        if not resume:
            raise ConfigError(
                f"{rows_path} exists; pass --resume to finish that run or --overwrite to start again"
            )
        old = read_rows(rows_path)
        _check_same_run(out_dir, old, config, scenes, record)
        done = {_episode_key(r) for r in old if r.get("kind") == "episode"}
        kept = [r for r in old if _episode_key(r) in done]
    replace_old = overwrite and any((out_dir / name).exists() for name in RESULT_FILES)
    return _RowWriter(out_dir, kept, record, replace_old), done


def run_suite(
    policy: "Policy | PolicySpec",
    config: RunConfig,
    out_dir: Path,
    *,
    resume: bool = False,
    overwrite: bool = False,
    on_attempt: Callable[[dict], None] | None = None,
    on_episode: Callable[[dict], None] | None = None,
    recorder=None,
) -> dict:
    """Evaluate ``policy`` on every (scene, seed) of ``config``; returns the summary dict.

    ``policy`` is a :class:`~grasp_bench.protocol.worker.PolicySpec` (or any picklable zero-argument
    callable returning a policy): it is built and run in a worker process, and a call past
    ``config.bench.protocol.plan_timeout_s`` is stopped and recorded as ``policy_timeout``. A policy
    object runs in this process, without a time limit (the in-process faults are still contained).

    ``resume`` keeps the finished episodes of an existing episodes.jsonl and runs the rest (refused
    when the folder holds a run with other settings, policy, checkpoint, seeds or scenes);
    ``overwrite`` starts afresh, moving the old files aside once the new run has started. Without
    either, an existing result folder is an error. A run that fails before its first row leaves
    ``out_dir`` untouched. ``on_attempt`` and ``on_episode`` receive each attempt's and each episode's
    row once it is written (the CLI's progress). ``recorder`` (``grasp_bench.recording.recorder``)
    watches every episode (rerun, video); None records nothing and costs nothing.
    """
    out_dir = Path(out_dir)
    scenes = _suite_scenes(config)
    writer, done = _open_rows(out_dir, config, scenes, resume, overwrite)
    if not hasattr(policy, "plan"):  # a spec: built in its worker, where a stuck call can be stopped
        policy = PolicyWorker(policy, config.bench.protocol.plan_timeout_s, name=config.policy)
    try:
        prepare_policy(policy, config)
        env = make_env(config, privileged=bool(getattr(policy, "requires_privileged", False)),
                       render_mode=None if recorder is None else recorder.render_mode)
    except BaseException:
        _close_policy(policy)
        raise
    try:
        for scene in scenes:
            for seed in config.seeds:
                if (scene, seed) in done:
                    continue
                for row in run_episode(env, policy, config, scene, seed, recorder):
                    writer.write(row)
                    callback = on_attempt if row["kind"] == "attempt" else on_episode
                    if callback is not None:
                        callback(row)
    finally:
        writer.close()
        env.close()
        _close_policy(policy)
    return write_summary(out_dir, config)


def prepare_policy(policy, config: RunConfig) -> None:
    """Call the policy's optional ``prepare(mesh_paths)`` once, before the first episode, with the visual
    mesh of every object of the run's object set (absolute paths). Per-object work (the ``labels``
    policy's grasp labels, 17-60 s an object when not cached) then happens here, not inside the first
    plans, where it would run past ``--plan-timeout``. In a worker it has its own limit (one hour)."""
    prepare = getattr(policy, "prepare", None)
    if not callable(prepare) or (isinstance(policy, PolicyWorker) and not policy.can_prepare):
        return
    from grasp_bench.scene.object_set import load_object_set
    from grasp_bench.scene.suites import get_suite

    name = config.bench.scene.object_set if config.suite == "pile" else get_suite(config.suite).object_set
    prepare(tuple(str(spec.visual_mesh) for spec in load_object_set(name).objects))


def _close_policy(policy) -> None:
    if isinstance(policy, PolicyWorker):
        policy.close()


POLICY_FAULTS = (Exception, SystemExit)
"""What a policy may raise without ending the run: any error, and ``sys.exit()`` (a plug-in's own
command-line habits). KeyboardInterrupt is the user's Ctrl-C and still stops the run (rows kept)."""


def _policy_fault(exc: BaseException, during: str = "") -> tuple[object, str | None]:
    """The action recording a policy's fault (or time-out) as a failed attempt, and its short traceback
    (the policy's own, when it ran in a worker)."""
    from grasp_bench.envs.clutter_clear import PolicyFailure
    from grasp_bench.outcome import Outcome

    if isinstance(exc, PolicyTimeout):
        return PolicyFailure(str(exc)[:500], Outcome.POLICY_TIMEOUT), None  # the message names the call
    if isinstance(exc, PolicyFault):
        return PolicyFailure(f"{during}{exc.type_name}: {exc}".strip()[:500]), exc.remote_traceback
    return PolicyFailure(f"{during}{type(exc).__name__}: {exc}".strip()[:500]), traceback.format_exc(limit=3)


def run_episode(env, policy, config: RunConfig, scene: int, seed: int, recorder=None) -> Iterator[dict]:
    """One episode through the public Gym API: yields each attempt's row as it happens, then the
    episode's row. Every fact in a row comes from the env's ``info``; this loop only times and writes.
    A policy fault (in ``reset`` or ``plan``) fails the attempts it concerns, never the run.
    ``recorder`` (``grasp_bench.recording.recorder.EpisodeRecorder``) sees the episode; None: nothing."""
    reset_seed = env_reset_seed(config.suite, scene, seed)
    obs, info = env.reset(seed=reset_seed, options={} if config.suite == "pile" else {"scene": scene})
    if recorder is not None:
        recorder.start_episode(env, f"{config.policy}-scene{scene}-seed{seed}", info)
    reset_fault = None
    try:
        policy.reset(policy_seed(scene, seed))
    except POLICY_FAULTS as exc:  # a policy that cannot start this episode fails each of its attempts
        reset_fault = _policy_fault(exc, during="reset() raised ")
    head = {"policy": config.policy, "suite": config.suite, "scene": scene, "scene_name": info["scene"]["name"],
            "seed": seed}
    first, done = info, False
    while not done:
        observation = Observation.from_gym(obs, info.get("privileged"))
        t0 = time.perf_counter()
        if reset_fault is not None:
            action, tb = reset_fault
        else:
            try:
                action, tb = policy.plan(observation), None
            except POLICY_FAULTS as exc:  # a faulty policy fails this attempt, never the run
                action, tb = _policy_fault(exc)
        t1 = time.perf_counter()
        if recorder is not None:
            recorder.before_step(observation, action)
        obs, _, terminated, truncated, info = env.step(action)
        timing = {"plan_s": round(t1 - t0, 4), "step_s": round(time.perf_counter() - t1, 4)}
        done = terminated or truncated
        # A grounded trial names its attempt (a grounding failure adds none to ``attempts``).
        row = {"kind": "attempt", **head, "attempt": info.get("attempt_index", info["attempts"] - 1), **info["attempt"],
               "size_class": info["size_class"], "objects_remaining": info["objects_remaining"], "timing": timing}
        if recorder is not None:
            recorder.after_step(row)
        yield row if tb is None else {**row, "traceback": tb}
    if recorder is not None:
        recorder.end_episode()
    yield {
        "kind": "episode", **head, "scene_spec": first["scene"],
        "objects_initial": info["objects_initial"], "objects_removed_by_success": info["successes"],
        "objects_remaining": info["objects_remaining"], "attempts": info["attempts"], "successes": info["successes"],
        "cleared": info["objects_remaining"] == 0, "end_reason": info["end_reason"],
        "size_classes_present": info["size_classes_present"], "size_classes_removed": info["size_classes_removed"],
        **({"prompt": info["prompt"], "grounding_failed": info["grounding_failed"]} if "prompt" in info else {}),
    }


def write_summary(out_dir: Path, config: RunConfig) -> dict:
    """Recompute the metrics from episodes.jsonl and write summary.json and summary.md (each replaced
    atomically)."""
    rows = read_rows(Path(out_dir) / EPISODES_FILE)
    summary = {
        # /2: the settings are the nested tree under config.bench (/1 had flat keys; both still read).
        "format": "grasp-bench-results/2",
        **_run_record(config),
        "versions": versions(),
        "metrics": compute_metrics(rows),
    }
    _write_atomically(Path(out_dir) / SUMMARY_JSON, json.dumps(summary, indent=2, sort_keys=True))
    _write_atomically(Path(out_dir) / SUMMARY_MD, render_markdown([(config.policy, summary)]))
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
    if path.is_file() and path.name not in RESULT_FILES:
        raise ConfigError(f"{path} is a file, not a result folder; pass the folder that `grasp-bench evaluate "
                          f"--out` wrote (it holds {EPISODES_FILE})")
    folder = path.parent if path.is_file() else path  # a result file names its folder
    rows_path = folder / EPISODES_FILE
    if not folder.exists():
        raise ConfigError(f"{folder} does not exist; pass a folder written by `grasp-bench evaluate` "
                          f"(it holds {EPISODES_FILE})")
    if not rows_path.exists():
        raise ConfigError(f"{folder} holds no {EPISODES_FILE}; point at a folder written by `grasp-bench evaluate`")
    rows = read_rows(rows_path)
    if not any(r.get("kind") == "episode" for r in rows):
        raise ResultsError(f"{rows_path} holds no finished episode yet; finish the run with `grasp-bench evaluate "
                           f"... --resume --out {folder}`")
    summary = {}
    for name in (SUMMARY_JSON, RUN_JSON):  # run.json: what a run that crashed before its summary was asked
        summary_path = folder / name
        if summary_path.exists():
            try:
                summary = json.loads(summary_path.read_text(encoding="utf-8"))
            except json.JSONDecodeError as exc:
                raise ConfigError(f"{summary_path} is not valid JSON ({exc})") from exc
            break
    if not summary:
        first = next(r for r in rows if r.get("kind") == "episode")
        # No summary.json nor run.json (a run of an older version that crashed): the rows name the suite.
        summary = {"config": {"policy": first["policy"], "suite": first["suite"],
                              "seeds": sorted({r["seed"] for r in rows if "seed" in r})}}
    summary["metrics"] = compute_metrics(rows)
    return summary
