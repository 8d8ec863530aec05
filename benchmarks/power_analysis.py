"""How many seeds x 5 scenes make a 10-point drop in success rate detectable by `grasp-bench compare`?

Power by simulation, with the comparison's own paired bootstrap (grasp_bench.protocol.compare), from
real per-episode rows of the analytic baselines. Scenarios (each: a baseline A and a candidate B
evaluated on the same scenes x seeds, B's true success rate 10 points below A's):

- ``mix``: model-free. A's episodes of each scene are drawn from the real episodes of ``--baseline``
  on that scene; B's from a mixture of the same episodes (weight 1 - w) and the real episodes of
  ``--weaker`` (weight w), w chosen so the pooled success rate drops by 10 points.
- ``protocol``: the clear-the-table protocol simulated attempt by attempt (6 objects, stop when clear,
  after two consecutive failures, or at the 2 x 6 + 2 attempt cap), every attempt of scene s
  succeeding with probability p_s; p_s of A is the baseline's observed success rate on scene s, B's
  is shifted by one logit offset chosen so the expected pooled success rate drops by 10 points.
- ``protocol-mid``: as ``protocol`` with all scene logits of A moved so A's rate is 55 %: the
  hardest regime (binomial variance peaks near 50 %) where learned checkpoints are likely to sit.
- ``*-null``: the same without a shift, to measure the false-alarm rate (nominal 5 %).

A and B are drawn independently within each (scene, seed), i.e. the simulation credits the pairing
with nothing beyond the shared scene; real paired runs share the table layout as well, so these seed
counts are an upper bound where layouts are hard or easy for both checkpoints alike.

    python benchmarks/power_analysis.py --baseline RUNS/antipodal --weaker RUNS/random [--other RUNS/oracle]

Writes ``results/power_analysis.json``.
"""

from __future__ import annotations

import argparse
import json
import platform
import time
from functools import lru_cache
from pathlib import Path

import numpy as np

from grasp_bench.protocol.compare import METRICS, BootstrapConfig, UnitCounts, load_result, paired_bootstrap

RESULTS = Path(__file__).resolve().parents[1] / "results" / "power_analysis.json"
OBJECTS_PER_SCENE = 6
ATTEMPT_CAP = 2 * OBJECTS_PER_SCENE + 2  # ClutterClearEnv's default cap (envs/clutter_clear.py)
SUCCESS = METRICS.index("success_rate")


def _logit(p):
    return np.log(p) - np.log1p(-p)


def _expit(x):
    return 1.0 / (1.0 + np.exp(-x))


@lru_cache(maxsize=None)
def _expected_counts(p: float, remaining: int = OBJECTS_PER_SCENE, failures: int = 0, attempts: int = 0):
    """(E[successes], E[attempts]) of the rest of an episode from this state, attempts succeeding w.p. p."""
    if remaining == 0 or failures >= 2 or attempts >= ATTEMPT_CAP:
        return 0.0, 0.0
    s_ok, a_ok = _expected_counts(p, remaining - 1, 0, attempts + 1)
    s_fail, a_fail = _expected_counts(p, remaining, failures + 1, attempts + 1)
    return p * (1 + s_ok) + (1 - p) * s_fail, 1 + p * a_ok + (1 - p) * a_fail


def _pooled_rate(p_scenes) -> float:
    counts = [_expected_counts(float(p)) for p in p_scenes]
    return sum(s for s, _ in counts) / sum(a for _, a in counts)


def _solve(f, target: float, lo: float, hi: float) -> float:
    """x in [lo, hi] with f(x) = target for a monotone f (bisection)."""
    f_lo = f(lo)
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        if (f(mid) - target) * (f_lo - target) > 0:
            lo, f_lo = mid, f(mid)
        else:
            hi = mid
    return 0.5 * (lo + hi)


def _simulate_protocol(rng, p_units: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Numerators/denominators (METRICS columns) of one simulated episode per entry of ``p_units``."""
    shape = p_units.shape
    remaining = np.full(shape, OBJECTS_PER_SCENE)
    failures = np.zeros(shape, dtype=np.int64)
    attempts = np.zeros(shape, dtype=np.int64)
    for _ in range(ATTEMPT_CAP):
        active = (remaining > 0) & (failures < 2)
        ok = rng.random(shape) < p_units
        attempts += active
        remaining -= active & ok
        failures = np.where(active, np.where(ok, 0, failures + 1), failures)
    successes = OBJECTS_PER_SCENE - remaining
    num = np.stack([successes, remaining == 0, successes, successes], axis=-1)
    den = np.stack([attempts, np.ones(shape, dtype=np.int64), np.full(shape, OBJECTS_PER_SCENE),
                    np.full(shape, OBJECTS_PER_SCENE)], axis=-1)
    return num.astype(np.int64), den.astype(np.int64)


def _per_scene_episodes(result) -> dict[int, tuple[np.ndarray, np.ndarray]]:
    counts = result.counts
    scenes = np.array([s for s, _ in counts.units])
    return {int(s): (counts.numerators[scenes == s], counts.denominators[scenes == s]) for s in np.unique(scenes)}


def _mix_weight(base: dict, weak: dict, drop: float) -> float:
    def rate(w):
        num = sum((1 - w) * base[s][0][:, SUCCESS].mean() + w * weak[s][0][:, SUCCESS].mean() for s in base)
        den = sum((1 - w) * base[s][1][:, SUCCESS].mean() + w * weak[s][1][:, SUCCESS].mean() for s in base)
        return num / den

    if rate(1.0) > rate(0.0) - drop:
        raise SystemExit(f"--weaker is not {100 * drop:g} points below --baseline; choose a weaker run")
    return _solve(rate, rate(0.0) - drop, 0.0, 1.0)


def _draw_episodes(rng, pools: dict, scenes, n_seeds: int, n_sims: int, weak: dict | None = None, w: float = 0.0):
    """(n_sims, units, metrics) numerators/denominators, units ordered scene-major like UnitCounts."""
    nums, dens = [], []
    for s in scenes:
        num, den = pools[s]
        pick = rng.integers(0, len(num), size=(n_sims, n_seeds))
        n_s, d_s = num[pick], den[pick]
        if weak is not None and w > 0:
            wnum, wden = weak[s]
            wpick = rng.integers(0, len(wnum), size=(n_sims, n_seeds))
            use_weak = (rng.random((n_sims, n_seeds)) < w)[..., None]
            n_s = np.where(use_weak, wnum[wpick], n_s)
            d_s = np.where(use_weak, wden[wpick], d_s)
        nums.append(n_s)
        dens.append(d_s)
    return np.concatenate(nums, axis=1), np.concatenate(dens, axis=1)


def _power(draw_a, draw_b, n_units: int, n_sims: int, resamples: int, margin: float, seed: int) -> dict:
    units = tuple((u, 0) for u in range(n_units))
    worse = better = gate = noninferior = 0
    diffs = []
    for i in range(n_sims):
        a = UnitCounts(units, draw_a[0][i], draw_a[1][i])
        b = UnitCounts(units, draw_b[0][i], draw_b[1][i])
        m = paired_bootstrap(a, b, BootstrapConfig(resamples=resamples, seed=seed + i))["success_rate"]
        worse += m["verdict"] == "worse"
        better += m["verdict"] == "better"
        gate += m["ci_high"] < -margin
        noninferior += m["ci_low"] > -margin
        diffs.append(m["difference"])
    return {"p_worse": worse / n_sims, "p_better": better / n_sims, "p_gate_fails": gate / n_sims,
            "p_noninferior": noninferior / n_sims,
            "mean_observed_difference": float(np.mean(diffs))}


def _pairing_correlation(a, b) -> dict | None:
    """Correlation of per-episode success rates of two real runs on the same (scene, seed) units."""
    if a.counts.units != b.counts.units:
        return None
    ra = a.counts.numerators[:, SUCCESS] / a.counts.denominators[:, SUCCESS]
    rb = b.counts.numerators[:, SUCCESS] / b.counts.denominators[:, SUCCESS]
    scenes = np.array([s for s, _ in a.counts.units])
    within_a = ra - np.array([ra[scenes == s].mean() for s in scenes])
    within_b = rb - np.array([rb[scenes == s].mean() for s in scenes])
    return {"runs": [str(a.path), str(b.path)], "units": len(ra),
            "overall": float(np.corrcoef(ra, rb)[0, 1]), "within_scene": float(np.corrcoef(within_a, within_b)[0, 1])}


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--baseline", required=True, help="result folder of the reference policy (e.g. antipodal)")
    parser.add_argument("--weaker", required=True, help="result folder of a weaker policy, same units (e.g. random)")
    parser.add_argument("--other", help="a third run on the same units, for the pairing correlation (e.g. oracle)")
    parser.add_argument("--seeds", type=int, nargs="+", default=[1, 2, 3, 5, 8, 10, 15, 20, 30])
    parser.add_argument("--drop", type=float, default=0.10, help="true drop in success rate to detect")
    parser.add_argument("--sims", type=int, default=400, help="simulated experiments per cell")
    parser.add_argument("--resamples", type=int, default=2000, help="bootstrap resamples per experiment")
    parser.add_argument("--margin", type=float, default=0.05, help="the CI gate's margin to report")
    parser.add_argument("--out", type=Path, default=RESULTS)
    args = parser.parse_args(argv)

    t0 = time.perf_counter()
    base_run, weak_run = load_result(args.baseline), load_result(args.weaker)
    base, weak = _per_scene_episodes(base_run), _per_scene_episodes(weak_run)
    scenes = sorted(base)
    p_scene = np.array([base[s][0][:, SUCCESS].sum() / base[s][1][:, SUCCESS].sum() for s in scenes])
    p_scene = np.clip(p_scene, 0.02, 0.98)  # an all-success scene would pin its logit at infinity
    w = _mix_weight(base, weak, args.drop)

    def shifted(offset):
        return _expit(_logit(p_scene) + offset)

    mid_offset = _solve(lambda x: _pooled_rate(shifted(x)), 0.55, -8.0, 8.0)
    scenarios = {}
    for name, a_offset in (("protocol", 0.0), ("protocol-mid", mid_offset)):
        rate_a = _pooled_rate(shifted(a_offset))
        delta = _solve(lambda x: _pooled_rate(shifted(a_offset + x)), rate_a - args.drop, -8.0, 0.0)
        scenarios[name] = {"p_a": shifted(a_offset), "p_b": shifted(a_offset + delta),
                           "rate_a": rate_a, "rate_b": _pooled_rate(shifted(a_offset + delta)),
                           "logit_shift": delta}
    rng = np.random.default_rng(20240611)
    table = []
    for n_seeds in args.seeds:
        n_units = n_seeds * len(scenes)
        row = {"seeds": n_seeds, "units": n_units}
        draw_a = _draw_episodes(rng, base, scenes, n_seeds, args.sims)
        draw_b = _draw_episodes(rng, base, scenes, n_seeds, args.sims, weak, w)
        draw_null = _draw_episodes(rng, base, scenes, n_seeds, args.sims)
        row["mix"] = _power(draw_a, draw_b, n_units, args.sims, args.resamples, args.margin, 0)
        row["mix-null"] = _power(draw_a, draw_null, n_units, args.sims, args.resamples, args.margin, 0)
        for name, sc in scenarios.items():
            p_a = np.repeat(sc["p_a"], n_seeds)[None, :].repeat(args.sims, axis=0)
            p_b = np.repeat(sc["p_b"], n_seeds)[None, :].repeat(args.sims, axis=0)
            sim_a, sim_b, sim_null = (_simulate_protocol(rng, p_a), _simulate_protocol(rng, p_b),
                                      _simulate_protocol(rng, p_a))
            row[name] = _power(sim_a, sim_b, n_units, args.sims, args.resamples, args.margin, 0)
            row[f"{name}-null"] = _power(sim_a, sim_null, n_units, args.sims, args.resamples, args.margin, 0)
        table.append(row)

    def needed(name, key="p_worse"):
        return next((r["seeds"] for r in table if r[name][key] >= 0.8), None)

    names = ["mix", "protocol", "protocol-mid"]
    out = {
        "benchmark": "power of `grasp-bench compare` to detect a drop in success rate",
        "question": f"seeds x {len(scenes)} scenes for 80 % power to call a {100 * args.drop:g}-point drop 'worse' "
                    "(95 % paired bootstrap CI below 0, i.e. alpha 0.05 two-sided)",
        "inputs": {
            "baseline": {"path": str(base_run.path), "policy": base_run.label,
                         "success_rate": float(base_run.counts.totals()[0][SUCCESS] / base_run.counts.totals()[1][SUCCESS]),
                         "episodes": len(base_run.counts.units)},
            "weaker": {"path": str(weak_run.path), "policy": weak_run.label,
                       "success_rate": float(weak_run.counts.totals()[0][SUCCESS] / weak_run.counts.totals()[1][SUCCESS]),
                       "episodes": len(weak_run.counts.units)},
            "object_set_hash": base_run.summary.get("object_set", {}).get("content_hash"),
            "git_commit": base_run.summary.get("versions", {}).get("git_commit"),
        },
        "settings": {"drop": args.drop, "sims_per_cell": args.sims, "bootstrap_resamples": args.resamples,
                     "gate_margin": args.margin, "rng_seed": 20240611},
        "scenarios": {
            "mix": {"weaker_weight": w},
            **{name: {"p_a_per_scene": [round(float(x), 4) for x in sc["p_a"]],
                      "p_b_per_scene": [round(float(x), 4) for x in sc["p_b"]],
                      "expected_rate_a": sc["rate_a"], "expected_rate_b": sc["rate_b"],
                      "logit_shift": sc["logit_shift"]} for name, sc in scenarios.items()},
        },
        "table": table,
        "seeds_for_80_percent_power": {name: needed(name) for name in names},
        "seeds_for_80_percent_gate": {name: needed(name, "p_gate_fails") for name in names},
        "machine": {"python": platform.python_version(), "numpy": np.__version__},
        "wall_s": round(time.perf_counter() - t0, 1),
    }
    if args.other:
        other = load_result(args.other)
        out["pairing_correlation"] = [c for c in (_pairing_correlation(base_run, other),
                                                  _pairing_correlation(base_run, weak_run)) if c]
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(out, indent=2) + "\n", encoding="utf-8")
    print(f"{'seeds':>5} {'units':>5}  " + "  ".join(f"{n + ' power/gate':>24}" for n in names)
          + "   false alarms under the null (mix, protocol, mid)")
    for r in table:
        cells = "  ".join(f"{100 * r[n]['p_worse']:11.1f}% /{100 * r[n]['p_gate_fails']:9.1f}%" for n in names)
        nulls = ", ".join(f"{100 * (r[n + '-null']['p_worse'] + r[n + '-null']['p_better']):.1f}%" for n in names)
        print(f"{r['seeds']:>5} {r['units']:>5}  {cells}   {nulls}")
    print(f"wrote {args.out} ({out['wall_s']} s)")


if __name__ == "__main__":
    main()
