"""benchmarks/pooled_rate.py: one policy's counts summed per (scene, seed) over runs, never double-weighted."""

from __future__ import annotations

import importlib.util
import json
from pathlib import Path

import pytest

from grasp_bench.errors import ConfigError

ROOT = Path(__file__).resolve().parents[1]
NULL = ROOT / "results" / "cpu_kernels" / "command_grids" / "null_margin"
GRIDS = ROOT / "results" / "delicate_grids"


def _load_script(monkeypatch):
    monkeypatch.syspath_prepend(str(ROOT / "benchmarks"))
    spec = importlib.util.spec_from_file_location("pooled_rate", ROOT / "benchmarks" / "pooled_rate.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_draws_of_the_same_seeds_add_up_per_unit(monkeypatch):
    script = _load_script(monkeypatch)
    draws = [GRIDS / "antipodal", *sorted(NULL.glob("antipodal_margin_*"))]
    counts, per_unit, runs = script.pooled_counts(draws)
    assert len(counts.units) == 25 and set(per_unit.values()) == {len(draws)}
    single, _, _ = script.pooled_counts([GRIDS / "antipodal"])
    # success is column 0 of compare.METRICS: the six draws' attempts summed, not averaged
    _, den = counts.totals()
    assert den[0] == sum(script.pooled_counts([d])[0].totals()[1][0] for d in draws)
    assert single.totals()[0][0] == 108 and single.totals()[1][0] == 138
    assert len(runs) == len(draws)


def _seed_subset(run: Path, seeds: set[int], out: Path) -> Path:
    """A copy of ``run`` holding only the episodes of ``seeds`` (a shorter run of the same command)."""
    out.mkdir()
    (out / "summary.json").write_bytes((run / "summary.json").read_bytes())
    rows = [line for line in (run / "episodes.jsonl").read_text().splitlines()
            if json.loads(line).get("seed") in seeds]
    (out / "episodes.jsonl").write_text("\n".join(rows) + "\n")
    return out


def test_uneven_draws_and_mixed_policies_are_refused(monkeypatch, tmp_path):
    script = _load_script(monkeypatch)
    seed0 = _seed_subset(GRIDS / "antipodal", {0}, tmp_path / "seed0")
    # seed 0 held by three runs and seeds 1-4 by two: seed 0's episodes would weigh more than the rest
    with pytest.raises(ConfigError, match="held by 2 runs and others by 3"):
        script.pooled_counts([GRIDS / "antipodal", NULL / "antipodal_margin_0.02001", seed0])
    with pytest.raises(ConfigError, match="different policies"):
        script.pooled_counts([GRIDS / "antipodal", GRIDS / "labels"])


def test_disjoint_seeds_widen_the_sample(monkeypatch, tmp_path):
    script = _load_script(monkeypatch)
    low = _seed_subset(GRIDS / "labels", {0, 1}, tmp_path / "low")
    high = _seed_subset(GRIDS / "labels", {2, 3, 4}, tmp_path / "high")
    counts, per_unit, _ = script.pooled_counts([low, high])
    whole, _, _ = script.pooled_counts([GRIDS / "labels"])
    assert set(per_unit.values()) == {1} and counts.units == whole.units
    assert (counts.numerators == whole.numerators).all() and (counts.denominators == whole.denominators).all()
