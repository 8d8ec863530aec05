"""Checkpoint comparison: paired bootstrap over (scene, seed) units, a verdict per metric, a regression gate.

Two result folders are compared only when they were made under the same protocol (suite, object-set
content hash, scenes and seeds, every setting of the config tree (``grasp_bench.config``) such as
noise tier, camera, executor, backend, and the grasp_bench and pybullet versions); anything else raises
:class:`IncomparableResultsError` naming the field and both values. The exception is what the comparison
is about: settings named in ``vary`` (``--vary sensor.noise``: the same policy under two sensor tiers) may
differ, and each comparison lists how they do.

The unit of resampling is one episode, identified by (scene, seed): both runs saw the same table
layout, so the pair is kept together. Each resample draws units with replacement and recomputes every
metric as a ratio of summed numerators and denominators over the drawn units (the way
:func:`~grasp_bench.protocol.metrics.compute_metrics` defines it over a whole run), never as a mean of
per-episode ratios, which would weight a two-attempt episode like a twelve-attempt one. The interval is
the percentile interval of the resampled differences (Efron & Tibshirani 1993, ch. 13).

Verdict per metric: ``better`` when the whole interval of (candidate - baseline) lies above 0, ``worse``
when it lies below 0, otherwise ``no detectable difference``. The gate (``--fail-if-worse
METRIC[:MARGIN]``) fails when the interval's upper bound lies below ``-MARGIN``: the data show, at 95 %
confidence, that the candidate lost more than MARGIN. docs/compare.md explains this choice and how many
seeds it takes to see a 10-point drop.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from grasp_bench.config import recorded_settings
from grasp_bench.errors import ConfigError
from grasp_bench.protocol.metrics import METRICS as METRIC_TABLE
from grasp_bench.protocol.metrics import Rate
from grasp_bench.protocol.runner import EPISODES_FILE, SUMMARY_JSON, read_rows

__all__ = [
    "METRICS", "BootstrapConfig", "Gate", "IncomparableResultsError", "ResultSet", "UnitCounts",
    "check_comparable", "compare_results", "load_result", "paired_bootstrap", "parse_gate",
    "render_markdown", "unit_counts",
]

METRICS = tuple(m.name for m in METRIC_TABLE)
"""Names of the metrics compared, in report order: the headline rates of protocol/metrics.py's table."""

# Below 5 seeds x 5 scenes the interval under-covers: 8-14 % false alarms at 5-15 episodes in
# benchmarks/power_analysis.py (results/power_analysis.json), against 3-8.5 % from 25 episodes on.
MIN_RELIABLE_UNITS = 25

BETTER, WORSE, NO_DIFFERENCE, NOT_MEASURED = "better", "worse", "no detectable difference", "not measured"

# Names of the settings readers look for first; every other setting of the config tree is compared
# too, named by its dotted path (a new field is covered without an edit here, and a summary written
# before a field existed reads as the field's default: config.recorded_settings).
_SETTING_LABELS = {"scene.suite": "suite", "sensor.noise": "noise tier", "sensor.camera": "camera",
                   "executor.mode": "executor mode", "physics.backend": "backend",
                   "scene.object_set": "pile object_set", "scene.pile_size": "pile size",
                   "executor.grip_force_n": "grip force (N)"}
_OBJECT_SET_FIELDS = (
    ("object_set", ("object_set", "name")),
    ("object_set content hash", ("object_set", "content_hash")),
)
_VERSION_FIELDS = (
    ("grasp_bench version", ("versions", "grasp_bench")),
    ("pybullet version", ("versions", "pybullet")),
)
# Recorded but allowed to differ: reported as a warning (a new commit is what a PR gate compares).
_WARN_FIELDS = (
    ("git commit", ("versions", "git_commit")),
    ("numpy version", ("versions", "numpy")),
    ("torch version", ("versions", "torch")),
    # None: a run from before the executor put its commands on grids (provenance.command_grids); its
    # marginal grasps need not end as they would now.
    ("command grids", ("versions", "command_grids")),
)


class IncomparableResultsError(ConfigError):
    """Two result folders were made under different protocols; ``field`` names what differs.

    Derives from :class:`grasp_bench.errors.ConfigError`, so callers catching the library's errors
    catch it too.
    """

    def __init__(self, field_name: str, baseline_path: Path, baseline_value, candidate_path: Path, candidate_value,
                 hint: str = ""):
        self.field = field_name
        self.values = (baseline_value, candidate_value)
        message = (f"cannot compare {candidate_path} with baseline {baseline_path}: {field_name} differs: "
                   f"{baseline_value!r} (baseline) vs {candidate_value!r} (candidate)")
        if hint:
            message += f"; {hint}"
        super().__init__(message)


@dataclass(frozen=True)
class UnitCounts:
    """Per-unit numerators and denominators of every metric, units sorted by (scene, seed)."""

    units: tuple[tuple[int, int], ...]
    """(scene, seed) of each row of the arrays."""
    numerators: np.ndarray
    """n_units x len(METRICS) int64, columns in METRICS order."""
    denominators: np.ndarray
    """n_units x len(METRICS) int64."""

    def totals(self) -> tuple[np.ndarray, np.ndarray]:
        return self.numerators.sum(axis=0), self.denominators.sum(axis=0)


@dataclass(frozen=True)
class ResultSet:
    """One result folder, read for comparison."""

    path: Path
    summary: dict
    counts: UnitCounts

    @property
    def label(self) -> str:
        config = self.summary.get("config", {})
        label = str(config.get("policy", "?"))
        checkpoint = config.get("checkpoint")
        if checkpoint:
            label += f" @ {Path(checkpoint).name}"
        return label


@dataclass(frozen=True)
class BootstrapConfig:
    """How the intervals are computed (recorded in every report)."""

    resamples: int = 10_000
    """Bootstrap resamples of the (scene, seed) units."""
    seed: int = 0
    """Seed of the resampling generator: same inputs and seed, same intervals."""
    confidence: float = 0.95
    """Two-sided coverage of the percentile interval."""

    def __post_init__(self) -> None:
        if self.resamples < 100:
            raise ConfigError(f"bootstrap resamples must be >= 100, got {self.resamples}")
        if not 0.5 < self.confidence < 1:
            raise ConfigError(f"confidence must lie in (0.5, 1), got {self.confidence}")
        if self.seed < 0:
            raise ConfigError(f"bootstrap seed must be >= 0, got {self.seed}")


@dataclass(frozen=True)
class Gate:
    """``--fail-if-worse METRIC[:MARGIN]``: fail when the CI's upper bound of (candidate - baseline) < -margin."""

    metric: str
    margin: float = 0.0
    """Allowed loss, absolute rate (0.05 = 5 percentage points)."""

    def spec(self) -> str:
        return f"{self.metric}:{self.margin:g}"


def parse_gate(text: str) -> Gate:
    """``"success_rate"`` or ``"success_rate:0.05"`` -> Gate; unknown metrics and bad margins raise ConfigError."""
    name, _, margin_text = text.partition(":")
    name = name.strip()
    if name not in METRICS:
        raise ConfigError(f"--fail-if-worse: unknown metric {name!r}; choose one of {', '.join(METRICS)}")
    margin = 0.0
    if margin_text.strip():
        try:
            margin = float(margin_text)
        except ValueError:
            raise ConfigError(f"--fail-if-worse {text!r}: the margin is an absolute rate such as 0.05") from None
        if not 0.0 <= margin < 1.0:
            raise ConfigError(f"--fail-if-worse {text!r}: the margin is an absolute rate in [0, 1), e.g. 0.05")
    return Gate(name, margin)


# -- reading ---------------------------------------------------------------------------------------
def unit_counts(rows: list[dict], source: str = "rows") -> UnitCounts:
    """Numerators/denominators per (scene, seed) from the finished-episode rows of one run.

    Row order does not matter; a unit that appears twice is an error (two runs concatenated).
    """
    per_unit: dict[tuple[int, int], tuple[list[int], list[int]]] = {}
    for row in rows:
        if row.get("kind") != "episode":
            continue
        key = (int(row["scene"]), int(row["seed"]))
        if key in per_unit:
            raise ConfigError(f"{source}: episode (scene {key[0]}, seed {key[1]}) appears twice; "
                              "a result folder holds each (scene, seed) once")
        counts = [m.count(row) for m in METRIC_TABLE]
        per_unit[key] = ([n for n, _ in counts], [d for _, d in counts])
    if not per_unit:
        raise ConfigError(f"{source} holds no finished episode; run `grasp-bench evaluate` to completion first")
    units = tuple(sorted(per_unit))
    num = np.array([per_unit[u][0] for u in units], dtype=np.int64)
    den = np.array([per_unit[u][1] for u in units], dtype=np.int64)
    return UnitCounts(units, num, den)


def load_result(path: Path | str) -> ResultSet:
    """A result folder written by ``grasp-bench evaluate`` (episodes.jsonl and summary.json)."""
    path = Path(path)
    if not path.is_dir():
        raise ConfigError(f"result folder {path} does not exist; pass a folder written by `grasp-bench evaluate --out`")
    rows_path, summary_path = path / EPISODES_FILE, path / SUMMARY_JSON
    if not rows_path.is_file():
        raise ConfigError(f"{path} holds no {EPISODES_FILE}; pass a folder written by `grasp-bench evaluate --out`")
    if not summary_path.is_file():
        raise ConfigError(f"{path} holds no {SUMMARY_JSON} (an unfinished run?); finish it with "
                          "`grasp-bench evaluate ... --resume` so its provenance is recorded")
    try:
        summary = json.loads(summary_path.read_text(encoding="utf-8"))
    except json.JSONDecodeError as exc:
        raise ConfigError(f"{summary_path} is not valid JSON ({exc})") from exc
    return ResultSet(path, summary, unit_counts(read_rows(rows_path), str(rows_path)))


def _lookup(summary: dict, keys: tuple[str, ...]):
    value = summary
    for key in keys:
        if not isinstance(value, dict):
            return None
        value = value.get(key)
    return value


def _settings(result: ResultSet) -> dict[str, object]:
    return recorded_settings(result.summary.get("config", {}))


def _protocol_values(baseline: ResultSet, candidate: ResultSet):
    """(label, baseline value, candidate value) of every protocol field, in report order."""
    sa, sb = _settings(baseline), _settings(candidate)
    yield "suite", sa["scene.suite"], sb["scene.suite"]
    for label, keys in _OBJECT_SET_FIELDS:
        yield label, _lookup(baseline.summary, keys), _lookup(candidate.summary, keys)
    for key in [*sa, *(k for k in sb if k not in sa)]:
        if key != "scene.suite":
            yield _SETTING_LABELS.get(key, key), sa.get(key), sb.get(key)
    for label, keys in _VERSION_FIELDS:
        yield label, _lookup(baseline.summary, keys), _lookup(candidate.summary, keys)
    if sa.get("physics.backend") == sb.get("physics.backend") == "sapien":
        # The SAPIEN engine's version matters only where both ran on it (PyBullet's is always recorded).
        yield "sapien version", _lookup(baseline.summary, ("versions", "sapien")), \
            _lookup(candidate.summary, ("versions", "sapien"))


def _varied_labels(baseline: ResultSet, candidate: ResultSet, vary) -> dict[str, tuple[str, object, object]]:
    """Protocol label -> (setting key, baseline value, candidate value) of the settings ``vary`` names: dotted
    keys of the config tree or sections of it (``sensor.mount``). The scene settings cannot vary (the
    pairs must be the same tables); an unknown name raises ConfigError listing the known ones."""
    sa, sb = _settings(baseline), _settings(candidate)
    keys = [*sa, *(k for k in sb if k not in sa)]
    out = {}
    for name in vary:
        matched = [k for k in keys if k == name or k.startswith(f"{name}.")]
        if not matched or name.startswith("scene."):
            raise ConfigError(f"--vary {name}: not a setting that may differ between paired runs; name a config "
                              f"key or section outside scene.* (e.g. sensor.noise, sensor.mount): "
                              f"{', '.join(k for k in keys if not k.startswith('scene.'))}")
        for key in matched:
            out[_SETTING_LABELS.get(key, key)] = (key, sa.get(key), sb.get(key))
    return out


def varied_settings(baseline: ResultSet, candidate: ResultSet, vary=()) -> dict[str, list]:
    """Setting key -> [baseline value, candidate value] of the ``vary`` settings that differ."""
    return {key: [a, b] for key, a, b in _varied_labels(baseline, candidate, vary).values() if a != b}


def check_comparable(baseline: ResultSet, candidate: ResultSet, vary=()) -> list[str]:
    """Raise IncomparableResultsError on the first protocol field that differs, other than the settings
    named in ``vary`` (see :func:`_varied_labels`); return warnings."""
    varied = _varied_labels(baseline, candidate, vary)
    for label, a, b in _protocol_values(baseline, candidate):
        if a != b and label not in varied:
            hint = ("re-evaluate the baseline with this version (or the candidate with the baseline's)"
                    if "version" in label else
                    "pass --vary physics.backend to compare the physics engines on purpose (docs/backends.md)"
                    if label == "backend" else "evaluate both under the same settings")
            raise IncomparableResultsError(label, baseline.path, a, candidate.path, b, hint)
    seeds_a = sorted(_lookup(baseline.summary, ("config", "seeds")) or [])
    seeds_b = sorted(_lookup(candidate.summary, ("config", "seeds")) or [])
    if seeds_a != seeds_b:
        raise IncomparableResultsError("seeds", baseline.path, seeds_a, candidate.path, seeds_b,
                                       "evaluate both with the same --seeds")
    scenes_a = sorted({s for s, _ in baseline.counts.units})
    scenes_b = sorted({s for s, _ in candidate.counts.units})
    if scenes_a != scenes_b:
        raise IncomparableResultsError("scenes", baseline.path, scenes_a, candidate.path, scenes_b,
                                       "evaluate both with the same --scenes")
    if baseline.counts.units != candidate.counts.units:
        a, b = set(baseline.counts.units), set(candidate.counts.units)
        raise IncomparableResultsError(
            "(scene, seed) episodes", baseline.path, sorted(a - b), candidate.path, sorted(b - a),
            "the lists show the episodes only one side finished; finish the run with --resume")
    warnings = []
    for label, keys in _WARN_FIELDS:
        a, b = _lookup(baseline.summary, keys), _lookup(candidate.summary, keys)
        if a != b:
            warnings.append(f"{label} differs: {a!r} (baseline) vs {b!r} (candidate)")
    kernels = _kernel_warning(_lookup(baseline.summary, ("versions", "cpu_kernels")),
                              _lookup(candidate.summary, ("versions", "cpu_kernels")))
    if kernels:
        warnings.append(kernels)
    return warnings


def _kernel_warning(baseline_kernels, candidate_kernels) -> str | None:
    """A note when the two runs may not have run on the same CPU kernels (None: they did, by their record).

    Not a refusal: another machine is a fair place to run a benchmark, but outcomes are bit-exact per kernel
    set only (an IK solve rounds its last bits otherwise and a marginal grasp ends otherwise), so a
    difference between runs from two machines holds the machine's share as well as the checkpoint's.
    """
    if baseline_kernels == candidate_kernels and baseline_kernels is not None:
        return None
    if baseline_kernels is None and candidate_kernels is None:
        return None  # two runs from before the record: nothing to say that is not said of every old run
    unrecorded = [side for side, k in (("baseline", baseline_kernels), ("candidate", candidate_kernels)) if k is None]
    what = (f"the {unrecorded[0]} does not record its CPU kernels (a run from before versions.cpu_kernels)"
            if unrecorded else
            f"CPU kernels differ: {baseline_kernels!r} (baseline) vs {candidate_kernels!r} (candidate)")
    return (f"{what}; since the executor's command grids the outcomes of antipodal and the three shipped "
            "networks on the delicate suite agree between AVX2 and scalar kernels, other policies' need not, and "
            "before the grids torch's scalar kernels alone moved antipodal's success rate by -9.0 [-15.1, -3.9] points "
            "(docs/seeds.md, \"Same seed, other CPU\"); for a gate, evaluate baseline and candidate on one machine "
            "(compare --policy ... --policy ...)")


# -- statistics ------------------------------------------------------------------------------------
def _resample_weights(rng: np.random.Generator, n_units: int, n_resamples: int) -> np.ndarray:
    """n_resamples x n_units counts: how often each unit is drawn in each resample (rows sum to n_units)."""
    idx = rng.integers(0, n_units, size=(n_resamples, n_units))
    offsets = (np.arange(n_resamples) * n_units)[:, None]
    return np.bincount((idx + offsets).ravel(), minlength=n_resamples * n_units).reshape(n_resamples, n_units)


def _ratio(num: np.ndarray, den: np.ndarray) -> np.ndarray:
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(den > 0, num / np.where(den > 0, den, 1), np.nan)


def paired_bootstrap(baseline: UnitCounts, candidate: UnitCounts, config: BootstrapConfig = BootstrapConfig()) -> dict:
    """Difference candidate - baseline per metric with its percentile CI, from a paired unit bootstrap.

    Both arguments must hold the same units (check_comparable ensures it). Returns
    ``{metric: {"baseline", "candidate", "difference", "ci_low", "ci_high", "verdict", "undefined_resamples"}}``
    where rates are floats or None when a denominator is 0.
    """
    if baseline.units != candidate.units:
        raise ConfigError("paired_bootstrap needs the same (scene, seed) units on both sides")
    n = len(baseline.units)
    k = len(METRICS)
    # Columns: baseline numerators, baseline denominators, candidate numerators, candidate denominators.
    table = np.concatenate([baseline.numerators, baseline.denominators, candidate.numerators,
                            candidate.denominators], axis=1).astype(np.float64)
    rng = np.random.default_rng(config.seed)
    # Chunks keep the weight matrix near 16 MB whatever the number of units.
    chunk = max(1, min(config.resamples, 2_000_000 // max(n, 1)))
    diffs = np.empty((config.resamples, k))
    for start in range(0, config.resamples, chunk):
        stop = min(start + chunk, config.resamples)
        sums = _resample_weights(rng, n, stop - start) @ table
        diffs[start:stop] = (_ratio(sums[:, 2 * k:3 * k], sums[:, 3 * k:])
                             - _ratio(sums[:, :k], sums[:, k:2 * k]))
    alpha = 1.0 - config.confidence
    num_a, den_a = baseline.totals()
    num_b, den_b = candidate.totals()
    out = {}
    for j, metric in enumerate(METRICS):
        rate_a = float(num_a[j] / den_a[j]) if den_a[j] else None
        rate_b = float(num_b[j] / den_b[j]) if den_b[j] else None
        column = diffs[:, j]
        defined = column[~np.isnan(column)]
        entry = {
            "baseline": {"numerator": int(num_a[j]), "denominator": int(den_a[j]), "value": rate_a},
            "candidate": {"numerator": int(num_b[j]), "denominator": int(den_b[j]), "value": rate_b},
            "difference": None, "ci_low": None, "ci_high": None, "verdict": NOT_MEASURED,
            "undefined_resamples": int(column.size - defined.size),
        }
        if rate_a is not None and rate_b is not None and defined.size:
            low, high = np.quantile(defined, [alpha / 2, 1 - alpha / 2])
            entry.update(difference=rate_b - rate_a, ci_low=float(low), ci_high=float(high),
                         verdict=BETTER if low > 0 else WORSE if high < 0 else NO_DIFFERENCE)
        out[metric] = entry
    return out


def _gate_result(gate: Gate, entry: dict, candidate: ResultSet) -> dict:
    high = entry["ci_high"]
    if high is None:
        # A gate on a metric the suite cannot measure is a configuration mistake, not a pass.
        raise ConfigError(f"--fail-if-worse {gate.spec()}: {gate.metric} is undefined for {candidate.path} or its "
                          "baseline (a denominator of 0, e.g. no objects of that size class); gate another metric")
    return {"gate": gate.spec(), "metric": gate.metric, "margin": gate.margin, "ci_high": high,
            "failed": bool(high < -gate.margin)}


# -- the comparison --------------------------------------------------------------------------------
@dataclass
class Comparison:
    """One candidate against the baseline."""

    candidate: ResultSet
    metrics: dict
    gates: list[dict] = field(default_factory=list)
    warnings: list[str] = field(default_factory=list)

    @property
    def failed(self) -> bool:
        return any(g["failed"] for g in self.gates)


def compare_results(paths, gates=(), bootstrap: BootstrapConfig = BootstrapConfig(), vary=()) -> dict:
    """Compare every result folder of ``paths[1:]`` against ``paths[0]``; returns the report dict.
    ``vary``: settings allowed to differ (the treatment, e.g. ``("sensor.noise",)``), reported per candidate.

    Every folder is checked against the baseline before any statistics are computed, so an
    incomparable folder fails the whole comparison. The report is JSON-able; ``report["gate_failed"]``
    says whether any gate failed.
    """
    paths = [Path(p) for p in paths]
    if len(paths) < 2:
        raise ConfigError("compare needs a baseline and at least one candidate (two or more result folders)")
    gates = [g if isinstance(g, Gate) else parse_gate(g) for g in gates]
    results = [load_result(p) for p in paths]
    baseline = results[0]
    vary = tuple(vary)
    warnings = [check_comparable(baseline, r, vary) for r in results[1:]]
    comparisons = []
    for candidate, warn in zip(results[1:], warnings):
        metrics = paired_bootstrap(baseline.counts, candidate.counts, bootstrap)
        comparisons.append(Comparison(candidate, metrics, [_gate_result(g, metrics[g.metric], candidate) for g in gates], warn))
    scenes = sorted({s for s, _ in baseline.counts.units})
    seeds = sorted({s for _, s in baseline.counts.units})
    settings = _settings(baseline)
    notes = []
    if len(baseline.counts.units) < MIN_RELIABLE_UNITS:
        notes.append(f"only {len(baseline.counts.units)} paired episodes: below {MIN_RELIABLE_UNITS} the percentile "
                     "bootstrap calls a difference more often than 5 % of the time when there is none, and a "
                     "10-point drop is rarely detected (docs/compare.md); evaluate more seeds")
    return {
        "format": "grasp-bench-compare/1",
        "protocol": {
            "suite": settings["scene.suite"], "scenes": scenes, "seeds": seeds, "units": len(baseline.counts.units),
            "noise": settings["sensor.noise"], "camera": settings["sensor.camera"],
            "executor_mode": settings["executor.mode"], "backend": settings["physics.backend"],
            "settings": settings,
            "object_set": baseline.summary.get("object_set"),
            "versions": {k: baseline.summary.get("versions", {}).get(k) for k in ("grasp_bench", "pybullet")},
        },
        "bootstrap": {"method": "paired percentile bootstrap over (scene, seed) units, ratio of sums",
                      "resamples": bootstrap.resamples, "seed": bootstrap.seed, "confidence": bootstrap.confidence},
        "gate_rule": "fail when the CI upper bound of (candidate - baseline) < -margin",
        "baseline": _describe(baseline),
        "comparisons": [
            {"candidate": _describe(c.candidate), "metrics": c.metrics, "gates": c.gates, "warnings": c.warnings,
             "gate_failed": c.failed, **({"varied": varied_settings(baseline, c.candidate, vary)} if vary else {})}
            for c in comparisons
        ],
        "notes": notes,
        "gate_failed": any(c.failed for c in comparisons),
    }


def _describe(result: ResultSet) -> dict:
    config = result.summary.get("config", {})
    return {"path": str(result.path), "label": result.label, "policy": config.get("policy"),
            "checkpoint": config.get("checkpoint"), "checkpoint_sha256": result.summary.get("checkpoint_sha256"),
            "git_commit": result.summary.get("versions", {}).get("git_commit")}


# -- the report ------------------------------------------------------------------------------------
def _points(x: float) -> str:
    return f"{100 * x:+.1f}"


def render_markdown(report: dict) -> str:
    """The comparison as Markdown: one table per candidate, then the gates (fit for a PR comment)."""
    proto, boot = report["protocol"], report["bootstrap"]
    base = report["baseline"]
    lines = [
        f"## Checkpoint comparison against baseline `{base['label']}` ({base['path']})",
        "",
        f"Suite `{proto['suite']}`, scenes {proto['scenes']}, seeds {proto['seeds']} ({proto['units']} paired "
        f"(scene, seed) episodes), noise `{proto['noise']}`, camera `{proto['camera']}`, executor "
        f"`{proto['executor_mode']}`, backend `{proto['backend']}`. Differences are candidate - baseline in "
        f"percentage points with a {100 * boot['confidence']:g} % paired bootstrap CI "
        f"({boot['resamples']} resamples over episodes, seed {boot['seed']}).",
    ]
    for comp in report["comparisons"]:
        cand = comp["candidate"]
        lines += ["", f"### `{cand['label']}` ({cand['path']})", "",
                  *([f"Varied: {', '.join(f'`{k}` {a!r} -> {b!r}' for k, (a, b) in comp['varied'].items())}.", ""]
                    if comp.get("varied") else []),
                  "| metric | baseline | candidate | difference, pts [95 % CI] | verdict |",
                  "|---|---|---|---|---|"]
        for metric in METRIC_TABLE:
            m = comp["metrics"][metric.name]
            diff = ("n/a" if m["difference"] is None else
                    f"{_points(m['difference'])} [{_points(m['ci_low'])}, {_points(m['ci_high'])}]")
            verdict = f"**{m['verdict']}**" if m["verdict"] in (BETTER, WORSE) else m["verdict"]
            baseline, candidate = Rate.from_dict(m["baseline"]).text(), Rate.from_dict(m["candidate"]).text()
            lines.append(f"| {metric.label} | {baseline} | {candidate} | {diff} | {verdict} |")
        for gate in comp["gates"]:
            state = "**FAILED**" if gate["failed"] else "passed"
            relation = "<" if gate["failed"] else ">="
            lines.append(f"\nGate `{gate['gate']}`: {state} (CI upper bound {_points(gate['ci_high'])} pts "
                         f"{relation} -{100 * gate['margin']:g} pts).")
        for warning in comp["warnings"]:
            lines.append(f"\nNote: {warning}.")
    for note in report.get("notes", []):
        lines += ["", f"Note: {note}."]
    if any(c["gates"] for c in report["comparisons"]):
        lines += ["", "Regression gate: " + ("**FAILED**" if report["gate_failed"] else "passed") + "."]
    return "\n".join(lines) + "\n"
