"""IK answers on a grid: the same joint angles whatever SIMD kernels torch dispatches to.

The solver's raw answers differ in their last bits between kernel sets (benchmarks/ik_kernel_sensitivity.py);
contact physics turns that into other outcomes at marginal grasps (docs/seeds.md, "Same seed, other CPU").
"""

from __future__ import annotations

import os
import subprocess
import sys

import numpy as np
import pytest
import torch

from grasp_bench.errors import ConfigError
from grasp_bench.robot.description import load_fr3
from grasp_bench.robot.kinematics import ANSWER_GRID_RAD, FR3Kinematics

# Solves the same 40 reachable targets over the whole joint range and prints the answers' bytes in hex.
_SOLVE = """
import sys, numpy as np, torch
torch.set_num_threads(1)
from grasp_bench.robot.description import load_fr3
from grasp_bench.robot.kinematics import FR3Kinematics
k = FR3Kinematics(load_fr3(), answer_grid_rad=float(sys.argv[1]))
q = np.random.default_rng(7).uniform(k.lower, k.upper, size=(40, 7))
r = k.ik(k.fk(q), seed=0)
print(torch.backends.cpu.get_cpu_capability())
print(np.ascontiguousarray(r.q).tobytes().hex())
print(r.success.tobytes().hex())
"""


@pytest.fixture(scope="module")
def kin():
    return FR3Kinematics(load_fr3())


def _solve_in(capability: str | None, grid: float, cwd) -> tuple[str, str, str]:
    env = dict(os.environ)
    env.pop("ATEN_CPU_CAPABILITY", None)
    if capability is not None:
        env["ATEN_CPU_CAPABILITY"] = capability
    # Outside the checkout: `python -c` puts the working directory first on sys.path, and the checkout's
    # grasp_bench lacks the data folders an installed one has.
    done = subprocess.run([sys.executable, "-c", _SOLVE, repr(grid)], env=env, capture_output=True, text=True,
                          timeout=300, cwd=cwd)
    assert done.returncode == 0, done.stderr[-2000:]
    kernels, q_hex, ok_hex = done.stdout.strip().splitlines()[-3:]
    return kernels, q_hex, ok_hex


def test_answers_are_bit_equal_on_this_machines_kernels_and_torchs_scalar_ones(tmp_path):
    native = _solve_in(None, ANSWER_GRID_RAD, tmp_path)
    scalar = _solve_in("default", ANSWER_GRID_RAD, tmp_path)
    assert scalar[0] == "DEFAULT"
    assert native[1:] == scalar[1:], f"IK answers differ between {native[0]} and {scalar[0]} kernels"


def test_answers_lie_on_the_grid_or_on_a_limit_and_their_errors_are_their_own(kin):
    rng = np.random.default_rng(3)
    targets = kin.fk(rng.uniform(kin.lower, kin.upper, size=(16, 7)))
    result = kin.ik(targets, seed=0)
    assert result.success.all()
    steps = result.q / ANSWER_GRID_RAD
    at_limit = (result.q == kin.lower) | (result.q == kin.upper)
    assert ((np.abs(steps - np.round(steps)) < 1e-6) | at_limit).all()
    reached = kin.fk(result.q)
    np.testing.assert_allclose(np.linalg.norm(reached[:, :3, 3] - targets[:, :3, 3], axis=1), result.pos_error_m,
                               rtol=0, atol=1e-12)
    # Rounding moves the TCP by under a micrometre: far below the callers' 1 mm, and below the solver's 1e-6 m.
    raw = FR3Kinematics(kin.description, answer_grid_rad=0.0).ik(targets, seed=0)
    moved = np.linalg.norm(reached[:, :3, 3] - kin.fk(raw.q)[:, :3, 3], axis=1)
    assert 0 < moved.max() < 1e-6


def test_an_answer_on_the_grid_stays_where_it_is(kin):
    rng = np.random.default_rng(5)
    targets = kin.fk(rng.uniform(kin.lower, kin.upper, size=(8, 7)))
    first = kin.ik(targets, seed=0)
    again = kin.ik(kin.fk(first.q), q_seed=first.q, seed=0)
    regridded = kin._on_grid(torch.as_tensor(first.q)).numpy()
    np.testing.assert_array_equal(regridded, first.q)
    np.testing.assert_allclose(again.q, first.q, rtol=0, atol=2 * ANSWER_GRID_RAD)


def test_no_grid_gives_the_solvers_raw_answers(kin):
    raw = FR3Kinematics(kin.description, answer_grid_rad=0.0)
    rng = np.random.default_rng(3)
    targets = kin.fk(rng.uniform(kin.lower, kin.upper, size=(16, 7)))
    q_raw, q_grid = raw.ik(targets, seed=0).q, kin.ik(targets, seed=0).q
    steps = q_raw / ANSWER_GRID_RAD
    assert (np.abs(steps - np.round(steps)) > 1e-3).any()  # raw answers are not on the grid
    np.testing.assert_allclose(q_grid, q_raw, rtol=0, atol=ANSWER_GRID_RAD / 2 + 1e-15)


@pytest.mark.parametrize("grid", [-1e-7, float("nan"), float("inf")])
def test_a_bad_grid_is_a_clear_error(kin, grid):
    with pytest.raises(ConfigError, match="answer_grid_rad"):
        FR3Kinematics(kin.description, answer_grid_rad=grid)
