"""Evaluation sweeps on Ray (``grasp-bench sweep CONFIG``): a grid of ``evaluate`` runs, one Ray task each.

A sweep config (TOML, or YAML where PyYAML is installed) lists policies (each with its checkpoints and
policy-argument variants), noise tiers, suites, seeds and common settings; the grid is their product.
Each cell is one ``run_suite`` call, exactly what ``grasp-bench evaluate`` makes for the same
arguments (the same ``RunConfig``, the policy in its own worker process), writing the normal result
folder ``OUT/SUITE/NOISE/LABEL/``. So a cell's rows are a local run's rows, and ``show``, ``compare``
and ``evaluate --resume`` read its folder like any other.

Every cell runs with ``resume``: a retried task (Ray retries one whose worker died, or that raised
anything but a ``GraspBenchError``, up to ``retries`` times) keeps the episodes its failed attempt
finished and replays the rest, so no row is written twice; rerunning a finished sweep only rewrites
its summaries. A cell that still fails is reported with its error and leaves the others standing.
At the end ``OUT/sweep.json`` records the grid and each cell's outcome, and ``OUT/sweep.md`` holds the
comparison: one line per cell with the headline rates, then each suite's per-scene table
(``protocol/tables.py``).

Ray is the ``ray`` extra and is imported only here, inside ``run_sweep``. A local Ray is started
unless ``address`` names a running cluster; there every node needs this grasp-bench installed, and
``OUT`` should be on storage all nodes share, since each cell writes where its task runs.
"""

from __future__ import annotations

import json
import logging
import os
import re
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from grasp_bench.config import BenchConfig, _dotted, with_overrides
from grasp_bench.errors import ConfigError, GraspBenchError
from grasp_bench.protocol.metrics import METRICS
from grasp_bench.protocol.runner import RunConfig, _write_atomically, run_suite
from grasp_bench.protocol.tables import results_table
from grasp_bench.protocol.worker import PolicySpec

__all__ = ["SweepCell", "SweepConfig", "CellOutcome", "load_sweep_config", "parse_sweep_config", "run_cell",
           "run_sweep", "render_sweep_markdown"]

log = logging.getLogger(__name__)

SWEEP_JSON = "sweep.json"
SWEEP_MD = "sweep.md"
_TOP_KEYS = {"name", "out", "seeds", "scenes", "suites", "noise", "settings", "retries", "jobs", "policies"}
_POLICY_KEYS = {"name", "label", "args", "checkpoints"}
_LABEL_UNSAFE = re.compile(r"[^A-Za-z0-9._=,+-]+")


@dataclass(frozen=True)
class SweepCell:
    """One grid cell: the arguments of one ``grasp-bench evaluate`` run."""

    label: str
    """Column name in the tables and the last part of the result folder (unique per suite and noise)."""
    policy: str
    options: dict = field(default_factory=dict)
    """Policy arguments as ``--policy-arg KEY=VALUE`` passes them (strings)."""
    checkpoint: str | None = None
    """Absolute path of the weights, or None."""
    suite: str = "delicate"
    noise: str = "fast"
    seeds: tuple[int, ...] = (0,)
    scenes: tuple[int, ...] | None = None
    settings: dict = field(default_factory=dict)
    """``--set`` assignments (dotted path -> value) common to the grid."""
    jobs: int = 1
    """Worker processes for the cell's episodes (``evaluate --jobs``); the CPUs its Ray task asks for."""

    def folder(self, out: Path) -> Path:
        """The cell's result folder under the sweep folder ``out``."""
        return Path(out) / self.suite / self.noise / self.label

    def run_config(self) -> RunConfig:
        """The RunConfig that ``grasp-bench evaluate`` builds for these arguments (settings checked)."""
        bench = with_overrides(BenchConfig(), {**self.settings, "scene.suite": self.suite, "sensor.noise": self.noise})
        return RunConfig(policy=self.policy, seeds=self.seeds, scenes=self.scenes, policy_options=dict(self.options),
                         checkpoint=self.checkpoint, bench=bench)

    def to_dict(self) -> dict:
        """JSON-able, as sweep.json records it."""
        return {"label": self.label, "policy": self.policy, "options": dict(self.options),
                "checkpoint": self.checkpoint, "suite": self.suite, "noise": self.noise, "seeds": list(self.seeds),
                "scenes": None if self.scenes is None else list(self.scenes), "settings": dict(self.settings),
                "jobs": self.jobs}


@dataclass(frozen=True)
class SweepConfig:
    """A parsed, checked sweep config: the grid's cells and how to run them."""

    name: str
    cells: tuple[SweepCell, ...]
    out: Path | None = None
    """Sweep folder from the config (``--out`` overrides it); relative to the working directory."""
    retries: int = 2
    """How often Ray retries a cell whose task failed (its finished episodes are kept)."""


# -- reading a config ------------------------------------------------------------------------------
def _error(source: str, key: str, problem: str) -> ConfigError:
    return ConfigError(f"sweep config {source}: {key}: {problem}")


def _int_list(source: str, key: str, value, allow_range: bool) -> tuple[int, ...]:
    expected = "a non-empty list of whole numbers >= 0" + (' or a range like "0-9"' if allow_range else "")
    if allow_range and isinstance(value, str):
        low, sep, high = value.partition("-")
        if not (sep and low.strip().isdigit() and high.strip().isdigit() and int(low) <= int(high)):
            raise _error(source, key, f"expected {expected}, got {value!r}")
        value = list(range(int(low), int(high) + 1))
    if isinstance(value, int) and not isinstance(value, bool):
        value = [value]
    if (not isinstance(value, list) or not value
            or any(isinstance(v, bool) or not isinstance(v, int) or v < 0 for v in value)):
        raise _error(source, key, f"expected {expected}, got {value!r}")
    return tuple(dict.fromkeys(value))


def _str_list(source: str, key: str, value) -> tuple[str, ...]:
    if isinstance(value, str):
        value = [value]
    if not isinstance(value, list) or not value or not all(isinstance(v, str) and v for v in value):
        raise _error(source, key, f"expected a non-empty list of names, got {value!r}")
    return tuple(dict.fromkeys(value))


def _option_text(value) -> str:
    """A policy argument as the CLI's ``--policy-arg KEY=VALUE`` would pass it (so run.json matches)."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, list):
        return ",".join(_option_text(v) for v in value)
    return str(value)


def _variants(source: str, key: str, value) -> list[dict[str, str]]:
    if value is None:
        return [{}]
    tables = [value] if isinstance(value, Mapping) else value
    if not isinstance(tables, list) or not tables or not all(isinstance(t, Mapping) for t in tables):
        raise _error(source, key, f"expected a table of policy arguments or a list of them, got {value!r}")
    out = []
    for table in tables:
        bad = [k for k, v in table.items() if isinstance(v, Mapping) or v is None]
        if bad:
            raise _error(source, f"{key}.{bad[0]}", "a policy argument takes a number, string, bool or list")
        out.append({str(k): _option_text(v) for k, v in table.items()})
    return out


def _label(policy: str, checkpoint: str | None, options: dict[str, str]) -> str:
    parts = [policy]
    if checkpoint:
        parts.append(Path(checkpoint).stem)
    parts += [f"{k}={v}" for k, v in sorted(options.items())]
    return _LABEL_UNSAFE.sub("_", "-".join(parts)).strip("._") or policy


def _read_file(path: Path) -> dict:
    if not path.is_file():
        raise ConfigError(f"sweep config {path} does not exist; pass a .toml (or .yaml) file "
                          f"(an example: benchmarks/sweep_example.toml)")
    text = path.read_text(encoding="utf-8")
    if path.suffix.lower() in (".yaml", ".yml"):
        try:
            import yaml
        except ImportError:
            raise ConfigError(f"sweep config {path}: reading YAML needs PyYAML (pip install pyyaml); "
                              f"or write the config as TOML") from None
        try:
            data = yaml.safe_load(text)
        except yaml.YAMLError as exc:
            raise ConfigError(f"sweep config {path} is not valid YAML: {exc}") from None
    else:
        import tomllib

        try:
            data = tomllib.loads(text)
        except tomllib.TOMLDecodeError as exc:
            raise ConfigError(f"sweep config {path} is not valid TOML: {exc}") from None
    if not isinstance(data, dict):
        raise ConfigError(f"sweep config {path}: expected a table of keys at the top, got {type(data).__name__}")
    return data


def load_sweep_config(path: Path | str) -> SweepConfig:
    """Read and check a sweep config file (TOML, or YAML by its .yaml/.yml suffix). Checkpoint paths
    are relative to the file's folder. Raises ConfigError naming the offending key."""
    path = Path(path)
    return parse_sweep_config(_read_file(path), source=str(path), base_dir=path.resolve().parent)


def parse_sweep_config(data: Mapping[str, Any], source: str = "<sweep>", base_dir: Path | None = None) -> SweepConfig:
    """The grid a config mapping describes: policies x checkpoints x argument variants x suites x noise
    tiers, each cell running every seed. Every cell's settings are checked here, before anything runs."""
    base_dir = Path.cwd() if base_dir is None else Path(base_dir)
    unknown = sorted(set(data) - _TOP_KEYS)
    if unknown:
        raise _error(source, unknown[0], f"unknown key; known: {', '.join(sorted(_TOP_KEYS))}")
    if "policies" not in data:
        raise _error(source, "policies", "missing: add at least one [[policies]] table with a name")
    axes = _axes(source, data)
    for key, value, low in (("retries", data.get("retries", 2), 0), ("jobs", axes["jobs"], 1)):
        if isinstance(value, bool) or not isinstance(value, int) or value < low:
            raise _error(source, key, f"expected a whole number >= {low}, got {value!r}")
    out = data.get("out")
    if out is not None and (not isinstance(out, str) or not out):
        raise _error(source, "out", f"expected a folder path, got {out!r}")
    policies = data["policies"]
    if isinstance(policies, Mapping):
        policies = [policies]
    if not isinstance(policies, list) or not policies:
        raise _error(source, "policies", "expected a list of [[policies]] tables, each with a name")
    cells = [cell for i, entry in enumerate(policies) for cell in _entry_cells(source, i, entry, base_dir, axes)]
    seen: set[tuple[str, str, str]] = set()
    for cell in cells:
        key = (cell.suite, cell.noise, cell.label)
        if key in seen:
            raise _error(source, "policies", f"two cells would write {'/'.join(key)}; give the entries distinct labels")
        seen.add(key)
        _check_settings(source, "settings", cell.run_config)  # a combination the parts allow may not fit
    return SweepConfig(name=str(data.get("name", Path(source).stem)), cells=tuple(cells),
                       out=Path(out) if out else None, retries=data.get("retries", 2))


def _axes(source: str, data: Mapping[str, Any]) -> dict[str, Any]:
    """The grid's shared keys, each checked: seeds, scenes, suites, noise tiers, settings, jobs."""
    settings = data.get("settings", {})
    if not isinstance(settings, Mapping):
        raise _error(source, "settings", f"expected a table of SECTION.FIELD = VALUE, got {settings!r}")
    settings = _dotted(settings)
    for path, listed in (("scene.suite", "suites"), ("sensor.noise", "noise")):
        if path in settings:
            raise _error(source, f"settings.{path}", f"set it with the top-level {listed} list")
    axes = {
        "seeds": _int_list(source, "seeds", data.get("seeds", [0]), allow_range=True),
        "scenes": _int_list(source, "scenes", data["scenes"], allow_range=False) if "scenes" in data else None,
        "suites": _str_list(source, "suites", data.get("suites", ["delicate"])),
        "noises": _str_list(source, "noise", data.get("noise", [BenchConfig().sensor.noise])),
        "settings": settings, "jobs": data.get("jobs", 1),
    }
    _check_settings(source, "settings", settings)
    for suite in axes["suites"]:
        _check_settings(source, "suites", {"scene.suite": suite})
    for noise in axes["noises"]:
        _check_settings(source, "noise", {"sensor.noise": noise})
    return axes


def _entry_cells(source: str, i: int, entry, base_dir: Path, axes: dict[str, Any]) -> list[SweepCell]:
    """The cells of the ``i``-th ``[[policies]]`` table: its checkpoints x argument variants x suites x
    noise tiers."""
    from grasp_bench.policies.registry import available_policies

    where = f"policies[{i}]"
    if not isinstance(entry, Mapping):
        raise _error(source, where, f"expected a table with a name, got {entry!r}")
    bad = sorted(set(entry) - _POLICY_KEYS)
    if bad:
        raise _error(source, f"{where}.{bad[0]}", f"unknown key; known: {', '.join(sorted(_POLICY_KEYS))}")
    policy = entry.get("name")
    if not isinstance(policy, str) or not policy:
        raise _error(source, f"{where}.name", "missing: name a registered policy (`grasp-bench list`)")
    known = available_policies()
    if policy not in known:
        raise _error(source, f"{where}.name", f"no policy {policy!r} is registered; known: {', '.join(sorted(known))}")
    checkpoints: list[str | None] = [None]
    if "checkpoints" in entry:
        checkpoints = []
        for ck in _str_list(source, f"{where}.checkpoints", entry["checkpoints"]):
            ck_path = (base_dir / ck).expanduser().resolve()
            if not ck_path.is_file():
                raise _error(source, f"{where}.checkpoints", f"{ck_path} does not exist (paths are relative "
                             f"to the config's folder)")
            checkpoints.append(str(ck_path))
    variants = _variants(source, f"{where}.args", entry.get("args"))
    label = entry.get("label")
    if label is not None and (not isinstance(label, str) or not _LABEL_UNSAFE.sub("", label)):
        raise _error(source, f"{where}.label", f"expected a short name, got {label!r}")
    several = len(checkpoints) * len(variants) > 1
    cells = []
    for checkpoint in checkpoints:
        for options in variants:
            auto = _label(policy, checkpoint, options)
            cell_label = auto if label is None else _LABEL_UNSAFE.sub("_", label)
            if label is not None and several:  # the label names the entry; the variant tells cells apart
                cell_label += "-" + auto.removeprefix(policy).lstrip("-")
            cells += [SweepCell(label=cell_label, policy=policy, options=options, checkpoint=checkpoint, suite=suite,
                                noise=noise, seeds=axes["seeds"], scenes=axes["scenes"],
                                settings=dict(axes["settings"]), jobs=axes["jobs"])
                      for suite in axes["suites"] for noise in axes["noises"]]
    return cells


def _check_settings(source: str, key: str, assignments: Mapping | Callable[[], object]) -> None:
    """Apply ``assignments`` to the default tree (or call a builder), re-raising its ConfigError under ``key``."""
    try:
        assignments() if callable(assignments) else with_overrides(BenchConfig(), assignments)
    except GraspBenchError as exc:
        raise _error(source, key, str(exc)) from None


# -- running ---------------------------------------------------------------------------------------
@dataclass(frozen=True)
class CellOutcome:
    """How one cell ended: its folder and metrics, or the error that stopped it."""

    cell: SweepCell
    folder: Path
    metrics: dict | None = None
    """``compute_metrics`` of the cell's rows (None: the cell failed)."""
    error: str | None = None
    wall_s: float | None = None
    """Seconds from submitting the cell to its result (queueing on the cluster included)."""

    @property
    def ok(self) -> bool:
        return self.metrics is not None


def run_cell(cell: SweepCell, folder: str | Path) -> dict:
    """Run one cell into ``folder`` as ``grasp-bench evaluate --resume`` would; returns the summary
    dict. The body of each Ray task, and usable without Ray."""
    config = cell.run_config()
    policy = PolicySpec(cell.policy, dict(cell.options), cell.checkpoint)
    if cell.jobs > 1:
        from grasp_bench.protocol.jobs import run_suite_jobs

        return run_suite_jobs(policy, config, Path(folder), cell.jobs, resume=True)
    return run_suite(policy, config, Path(folder), resume=True)


def _cell_task(cell: SweepCell, folder: str) -> tuple[str, object]:
    """What a Ray task runs: ("ok", metrics), or ("error", message) for a GraspBenchError, which a
    retry would only repeat. Anything else raises, and Ray retries the task."""
    import os

    for var in ("OMP_NUM_THREADS", "MKL_NUM_THREADS"):  # as the CLI: one thread per process
        os.environ.setdefault(var, "1")
    try:
        return "ok", run_cell(cell, folder)["metrics"]
    except GraspBenchError as exc:
        return "error", f"{type(exc).__name__}: {exc}"


def _import_ray():
    try:
        import ray
    except ImportError:
        raise ConfigError("grasp-bench sweep runs its cells on Ray, which is not installed: "
                          "pip install 'grasp-bench[ray]'") from None
    return ray


def _failure_text(exc: BaseException) -> str:
    lines = [line for line in str(exc).strip().splitlines() if line.strip()]
    return f"{type(exc).__name__}: " + ("\n".join(lines[-6:]) if lines else "no message")


def run_sweep(config: SweepConfig, out: Path | str, *, address: str | None = None, num_cpus: int | None = None,
              on_cell: Callable[[CellOutcome], None] | None = None, ray_logs: bool = False) -> list[CellOutcome]:
    """Run every cell of ``config`` as a Ray task, write ``sweep.json`` and ``sweep.md`` into ``out``
    and return each cell's outcome in grid order.

    ``address``: a running Ray cluster ("auto", "ray://host:10001", ...); None starts a local Ray with
    ``num_cpus`` CPUs (default: all). If Ray is already initialised in this process it is used as it is
    and left running. ``on_cell`` receives each outcome as it arrives (the CLI's progress);
    ``ray_logs`` forwards the workers' output to this process."""
    ray = _import_ray()
    out = Path(out).resolve()  # tasks may run in another working directory, or on another node
    out.mkdir(parents=True, exist_ok=True)
    started = not ray.is_initialized()
    if started:
        kwargs = {"include_dashboard": False, "log_to_driver": ray_logs, "logging_level": logging.WARNING}
        # ray.init puts the current directory on every worker's sys.path. Run from a source checkout
        # with a non-editable install, that checkout's grasp_bench/ (without the data folders mapped in at
        # install time) would shadow the installed package in the workers; the output folder is neutral.
        here = os.getcwd()
        os.chdir(out)
        try:
            if address is None:
                ray.init(num_cpus=num_cpus, **kwargs)
            else:
                ray.init(address=address, **kwargs)
        finally:
            os.chdir(here)
    try:
        task = ray.remote(_cell_task)
        submitted = time.perf_counter()
        pending = {}
        for index, cell in enumerate(config.cells):
            ref = task.options(num_cpus=cell.jobs, max_retries=config.retries, retry_exceptions=True,
                               name=f"sweep:{cell.suite}/{cell.noise}/{cell.label}").remote(cell, str(cell.folder(out)))
            pending[ref] = index
        outcomes: list[CellOutcome | None] = [None] * len(config.cells)
        while pending:
            done, _ = ray.wait(list(pending), num_returns=1)
            index = pending.pop(done[0])
            cell = config.cells[index]
            folder, wall = cell.folder(out), round(time.perf_counter() - submitted, 2)
            try:
                status, payload = ray.get(done[0])
            except Exception as exc:  # noqa: BLE001 - retries exhausted: report the cell, keep the others
                status, payload = "error", _failure_text(exc)
            outcome = (CellOutcome(cell, folder, metrics=payload, wall_s=wall) if status == "ok"
                       else CellOutcome(cell, folder, error=str(payload), wall_s=wall))
            outcomes[index] = outcome
            if on_cell is not None:
                on_cell(outcome)
    finally:
        if started:
            ray.shutdown()
    write_sweep_files(config, out, outcomes)
    return outcomes


# -- the comparison --------------------------------------------------------------------------------
def _cell_name(cell: SweepCell, cells: Sequence[SweepCell]) -> str:
    """A column title: the label, with the noise tier and suite where the grid has several."""
    name = cell.label
    if len({c.noise for c in cells}) > 1:
        name += f" @ {cell.noise}"
    return name


def render_sweep_markdown(config: SweepConfig, outcomes: Sequence[CellOutcome], out: Path) -> str:
    """The sweep's comparison in Markdown: one line per cell (rates from its rows), then per suite the
    per-scene table of every finished cell."""
    cells = [o.cell for o in outcomes]
    seeds = sorted({s for c in cells for s in c.seeds})
    lines = [f"Sweep `{config.name}`: {len(cells)} cells, seeds {seeds}.", ""]
    metrics = METRICS
    header = ["cell", "suite", "noise", *(m.label for m in metrics), "folder"]
    lines += ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    for o in outcomes:
        if o.ok:
            rates = [m.rate(o.metrics).text() for m in metrics]
        else:
            rates = ["failed"] + [""] * (len(metrics) - 1)
        lines.append(f"| {o.cell.label} | {o.cell.suite} | {o.cell.noise} | " + " | ".join(rates)
                     + f" | {o.folder.relative_to(out).as_posix()} |")
    failed = [o for o in outcomes if not o.ok]
    for o in failed:
        first = (o.error or "").splitlines()[0] if o.error else ""
        lines += ["", f"Failed: `{o.folder.relative_to(out).as_posix()}`: {first}"]
    for suite in dict.fromkeys(c.suite for c in cells):
        columns = [(_cell_name(o.cell, cells), o.metrics) for o in outcomes if o.ok and o.cell.suite == suite]
        if columns:
            lines += ["", f"Suite `{suite}`, per scene (successes/attempts):", "", results_table(columns).rstrip("\n")]
    return "\n".join(lines) + "\n"


def write_sweep_files(config: SweepConfig, out: Path, outcomes: Sequence[CellOutcome]) -> None:
    """``sweep.json`` (the grid, each cell's folder, outcome and headline rates) and ``sweep.md``."""
    record = {"format": "grasp-bench-sweep/1", "name": config.name, "retries": config.retries, "cells": [
        {**o.cell.to_dict(), "folder": o.folder.relative_to(out).as_posix(), "ok": o.ok, "error": o.error,
         "rates": None if not o.ok else {m.name: m.rate(o.metrics).to_dict() for m in METRICS}}
        for o in outcomes]}
    _write_atomically(out / SWEEP_JSON, json.dumps(record, indent=2, sort_keys=True) + "\n")
    _write_atomically(out / SWEEP_MD, render_sweep_markdown(config, outcomes, out))
