"""How much the FR3 IK's answers depend on the SIMD kernels torch dispatches to.

Solves the same reachable targets (forward kinematics of joint angles drawn uniformly between the limits) in one
subprocess per kernel set (``ATEN_CPU_CAPABILITY``: this machine's own and torch's scalar ``default``)
and compares the joint angles (rad): the solver's raw answers (``answer_grid_rad=0``) and the answers as
``FR3Kinematics.ik`` returns them, on ``ANSWER_GRID_RAD``. Exact agreement of the returned answers is what
makes closed-loop outcomes reproducible across CPUs (docs/seeds.md, "Same seed, other CPU").

    python benchmarks/ik_kernel_sensitivity.py --targets 200 --out results/ik_kernel_sensitivity.json
"""
from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

from _json_report import emit

from grasp_bench.robot.kinematics import ANSWER_GRID_RAD

_SOLVE = """
import sys, numpy as np, torch
torch.set_num_threads(1)
from grasp_bench.robot.description import load_fr3
from grasp_bench.robot.kinematics import FR3Kinematics
k = FR3Kinematics(load_fr3(), answer_grid_rad=float(sys.argv[3]))
q = np.random.default_rng(0).uniform(k.lower, k.upper, size=(int(sys.argv[2]), 7))  # the whole range
np.save(sys.argv[1], np.asarray(k.ik(k.fk(q), seed=0).q))
print(torch.backends.cpu.get_cpu_capability())
"""


def solve(capability: str | None, targets: int, folder: Path, grid: float) -> tuple[str, np.ndarray]:
    """Joint angles (targets x 7, rad) on ``grid`` (rad; 0: raw) from a subprocess whose torch runs
    ``capability``'s kernels."""
    env = dict(os.environ)
    env.pop("ATEN_CPU_CAPABILITY", None)
    if capability is not None:
        env["ATEN_CPU_CAPABILITY"] = capability
    out = folder / f"q_{capability or 'native'}_{grid:g}.npy"
    # cwd outside the checkout: `python -c` puts it first on sys.path, and a checkout's grasp_bench lacks the
    # data folders an installed (non-editable) one has.
    done = subprocess.run([sys.executable, "-c", _SOLVE, str(out), str(targets), repr(grid)], env=env, cwd=folder,
                          capture_output=True,
                          text=True, check=True)
    return done.stdout.strip().splitlines()[-1], np.load(out)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--targets", type=int, default=200)
    parser.add_argument("--out", type=Path, default=None)
    args = parser.parse_args()
    report: dict = {"targets": args.targets}
    with tempfile.TemporaryDirectory() as tmp:
        for name, grid in (("raw", 0.0), ("returned", ANSWER_GRID_RAD)):
            native, q_native = solve(None, args.targets, Path(tmp), grid)
            scalar, q_scalar = solve("default", args.targets, Path(tmp), grid)
            gap = np.abs(q_native - q_scalar).max(axis=1)  # per target, rad
            report["kernels"] = [native, scalar]
            report[name] = {"answer_grid_rad": grid, "identical": int((gap == 0).sum()),
                            "within_rad": {f"{t:g}": int((gap <= t).sum()) for t in (1e-12, 1e-9, 1e-6, 1e-3, 1e-1)},
                            "median_gap_rad": float(np.median(gap)), "max_gap_rad": float(gap.max())}
    emit(report, args.out)


if __name__ == "__main__":
    main()
