"""The IK speed-ups give pytorch-kinematics' answers bit for bit: the lean serial FK, and a full
solve continued from its first round rather than redoing it."""

from __future__ import annotations

import numpy as np
import pytest
import pytorch_kinematics as pk
import torch

from grasp_bench.errors import ConfigError
from grasp_bench.robot.description import load_fr3
from grasp_bench.robot.kinematics import FR3Kinematics, IKResult, _solve_active_rows


@pytest.fixture(scope="module")
def desc(tmp_path_factory):
    return load_fr3("auto", cache_dir=tmp_path_factory.mktemp("robots"))


@pytest.fixture(scope="module")
def kin(desc):
    return FR3Kinematics(desc)


@pytest.fixture(scope="module")
def kin_pk(desc):
    """The same kinematics on pytorch-kinematics' own FK path (the reference)."""
    reference = FR3Kinematics(desc)
    reference._chain._serial_fast = False
    return reference


def _targets(kin: FR3Kinematics) -> np.ndarray:
    """Random reachable poses (some need the random restarts) and one beyond the 855 mm reach."""
    rng = np.random.default_rng(42)
    reachable = kin.fk(kin.lower + (kin.upper - kin.lower) * rng.random((24, 7)))
    far = np.eye(4)
    far[:3, 3] = (1.5, 0.0, 0.3)
    return np.concatenate([reachable, far[None]])


def _assert_same(a: IKResult, b: IKResult) -> None:
    for field in ("q", "success", "pos_error_m", "rot_error_rad"):
        np.testing.assert_array_equal(getattr(a, field), getattr(b, field), err_msg=field)


def test_the_fr3_chain_takes_the_lean_path(kin):
    assert kin._chain._serial_fast


@pytest.mark.parametrize("batch", [1, 7, 96, 500])
def test_fk_is_bit_identical_to_pytorch_kinematics(kin, batch):
    rng = np.random.default_rng(batch)
    q = rng.uniform(kin.lower - 0.5, kin.upper + 0.5, (batch, 7))
    q[0] = 0.0  # exact zeros: sin(0) = 0 and the signs of zeros
    th = torch.as_tensor(q)
    lean = kin._chain.forward_kinematics_tensor(th)
    generic = pk.SerialChain.forward_kinematics_tensor(kin._chain, th)
    assert lean.shape == generic.shape == (kin._chain._num_frames, batch, 4, 4)
    assert torch.equal(lean, generic)
    assert torch.equal(torch.signbit(lean), torch.signbit(generic))


def test_ik_answers_are_bit_identical_to_pytorch_kinematics_fk(kin, kin_pk):
    targets = _targets(kin)
    _assert_same(kin.ik(targets, seed=3), kin_pk.ik(targets, seed=3))
    seed_q = np.asarray(kin.description.ready_q)
    _assert_same(kin.ik(targets[:8], q_seed=seed_q, seed_only=True), kin_pk.ik(targets[:8], q_seed=seed_q, seed_only=True))


def test_gradients_still_flow_through_pytorch_kinematics(kin):
    th = torch.zeros(2, 7, dtype=torch.float64, requires_grad=True)
    kin._chain.forward_kinematics_tensor(th)[-1, :, :3, 3].sum().backward()
    assert th.grad is not None and torch.isfinite(th.grad).all() and th.grad.abs().sum() > 0


def test_continuing_from_the_first_round_gives_the_full_answers(kin):
    targets = _targets(kin)
    first = kin.ik(targets, seed=5, seed_only=True)
    full = kin.ik(targets, seed=5)
    # The case the continuation exists for: targets the first round leaves to the restarts.
    assert (~first.success & full.success).any() and not full.success[-1]
    _assert_same(kin.ik(targets, seed=5, first_round=first), full)
    with pytest.raises(ConfigError):
        kin.ik(targets[:3], seed=5, first_round=first)


@pytest.mark.parametrize("restarts, iterations, stop_stalled", [(1, 40, True), (7, 60, False), (3, 30, True)])
def test_stepping_only_unconverged_rows_gives_pytorch_kinematics_solutions(kin, restarts, iterations, stop_stalled):
    targets = torch.as_tensor(_targets(kin))
    n = targets.shape[0]
    gen = torch.Generator().manual_seed(restarts)
    starts = kin._lower + (kin._upper - kin._lower) * torch.rand((n, restarts, 7), generator=gen, dtype=torch.float64)
    solver = pk.PseudoInverseIK(
        kin._chain, retry_configs=starts[0], joint_limits=kin._joint_limits, pos_tolerance=1e-6, rot_tolerance=1e-5,
        max_iterations=iterations, early_stopping_any_converged=True,
        early_stopping_no_improvement="all" if stop_stalled else None, enforce_joint_limits=False,
        clamp_to_limits=True)
    solver.initial_config = starts.reshape(n * restarts, 7)
    reference = solver.solve(pk.Transform3d(matrix=targets, dtype=torch.float64)).solutions.reshape(n * restarts, 7)
    ours = _solve_active_rows(solver, starts.reshape(n * restarts, 7).clone(), targets)
    assert torch.equal(ours, reference)
    solver.line_search = pk.BacktrackingLineSearch()
    with pytest.raises(ValueError):
        _solve_active_rows(solver, starts.reshape(n * restarts, 7).clone(), targets)
