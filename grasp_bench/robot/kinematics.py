"""FR3 forward and inverse kinematics of the TCP, batched, with pytorch-kinematics on the CPU.

Poses are 4x4 homogeneous matrices ``T_base_tcp`` (TCP frame in the robot base frame ``fr3_link0``):
TCP z = approach direction, y = finger motion. Joint vectors follow ``RobotDescription.arm_joints``.

IK is pytorch-kinematics' damped least squares (``PseudoInverseIK``), projected onto the FR3 joint
limits at every step. It starts from the seed configuration (by default the ready pose); targets it
does not solve are retried from uniformly sampled restarts drawn from a ``torch.Generator`` seeded by
``seed``, so the same targets, seed configuration and seed give the same answer, and the global torch
RNG is neither read nor changed. A solution counts as a success only if it meets both tolerances *and*
lies inside the FR3 joint limits.
"""

from __future__ import annotations

import xml.etree.ElementTree as ET
from dataclasses import dataclass

import numpy as np
import pytorch_kinematics as pk
import torch
from pytorch_kinematics.ik import _ik_step_kernel
from pytorch_kinematics.transforms.rotation_conversions import matrix_to_quaternion

from grasp_bench.errors import ConfigError, RobotDescriptionError
from grasp_bench.robot.description import RobotDescription

__all__ = ["ANSWER_GRID_RAD", "FR3Kinematics", "IKResult", "converged"]

# (random restarts, max iterations, stop a target once all its restarts stall) per round. Round 0 runs
# from the seed configuration alone; later rounds only for the targets still unsolved. Tuned on 256
# top-down targets in front of the robot and 512 random reachable poses (robots/fr3/README.md, "IK"):
# the seed alone solves nearly all top-down targets; the restarts catch poses whose solution lies
# across a joint limit from the seed. Stall-stopping the restarts lost 2% of the random poses (the
# projected steps crawl along a limit), so those rounds run to their iteration cap.
_ROUNDS = ((0, 40, True), (7, 60, False), (32, 120, False))
# The solver runs to these tolerances (m, rad), far below any caller's, and stops early once a restart
# gets there or stops improving: it would otherwise return the first iterate inside the caller's
# tolerance, usually right at its edge (0.3 mm, 0.5 deg), and a grasp wants the pose itself.
_SOLVER_TOL = (1e-6, 1e-5)
# IK answers leave the solver rounded to this grid (rad). torch's CPU kernel sets (AVX2, AVX-512, scalar)
# round the solver's last bits differently: over 500 targets its raw answers differed by a median 7e-16 rad
# and at most 4e-9 rad (benchmarks/ik_kernel_sensitivity.py), and contact physics turned that into other
# outcomes at marginal grasps (13 of 25 antipodal episodes agreed between AVX2 and scalar kernels). On a
# grid 25 times the largest gap the answers are equal bit for bit, and with the jaw opening on its grid too
# (executor.OPENING_GRID_M) every episode agreed (results/cpu_kernels/command_grids/). A step of 1e-7 rad
# moves the TCP by well under a micrometre, a thousandth of the callers' 1 mm tolerance.
ANSWER_GRID_RAD = 1e-7


def converged(result: "IKResult") -> np.ndarray:
    """(B,) bool: the targets solved to the solver's own tolerance, not just the caller's.

    A first-round answer that converged is the iterate at which it converged, whatever else is in the
    batch (each problem stops on its own); one that only met the caller's tolerance is the last
    iterate, which depends on how long the rest of its batch kept the solver running."""
    # 0.9 of the solver's tolerance: pytorch-kinematics measures the rotation as the angle of a
    # quaternion difference, this module as a geodesic angle; both agree to ~1e-9 of the value, and a
    # doubtful case only costs the caller a full solve.
    return result.success & (result.pos_error_m < 0.9 * _SOLVER_TOL[0]) & (result.rot_error_rad < 0.9 * _SOLVER_TOL[1])


@dataclass(frozen=True)
class IKResult:
    """A batch of IK answers, one row per target."""

    q: np.ndarray
    """(B, 7) joint angles (rad), inside the FR3 limits; for a failed target the closest attempt."""
    success: np.ndarray
    """(B,) bool: position and rotation tolerances met and ``q`` within the joint limits."""
    pos_error_m: np.ndarray
    """(B,) distance between the reached and the target TCP position (m)."""
    rot_error_rad: np.ndarray
    """(B,) angle of the rotation between the reached and the target TCP orientation (rad)."""


def _rpy_matrix(rpy: tuple[float, float, float]) -> np.ndarray:
    """URDF fixed-axis roll-pitch-yaw: R = Rz(yaw) Ry(pitch) Rx(roll)."""
    r, p, y = rpy
    cr, sr, cp, sp, cy, sy = np.cos(r), np.sin(r), np.cos(p), np.sin(p), np.cos(y), np.sin(y)
    return np.array([[cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
                     [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
                     [-sp, cp * sr, cp * cr]])


def _floats(text: str | None, default: tuple[float, ...]) -> tuple[float, ...]:
    return default if text is None else tuple(float(v) for v in text.split())


class _SerialRevoluteChain(pk.SerialChain):
    """pytorch-kinematics' serial chain with a leaner forward kinematics for chains of fixed joints
    and revolute joints about their frame's z axis, numbered root to tip (the FR3 arm).

    pk's ``_fk_impl`` builds each joint's 4x4 rotation from a general axis (~40 small ops), takes
    ``static offset @ rotation`` and walks the tree level by level, gathering parents and scattering
    results with index tensors, multiplying every fixed frame's offset by an identity. At IK batch
    sizes (~100 targets) those ops' overhead costs more than the arithmetic. Here each frame's pose is
    one product with its predecessor's, and a z-axis joint's ``offset @ Rz(q)`` is written out: its
    columns are ``S0 c + S1 s``, ``S1 c - S0 s``, ``S2 (c + (1 - c))`` and ``S3`` (S: the offset's
    columns), exactly the sums pk's 4x4 product forms from its rotation entries (c, -s, s, c,
    c + (1 - c) and exact zeros and ones; adding a product with a zero changes no sum). A fixed
    frame's local transform is its static offset itself, as ``offset @ identity`` is exactly. The
    results differ from pk's at most in the sign of a zero, which no later 4x4 product can see, so the
    poses are bit-identical to pk's (tests/test_kinematics_fast.py) and so are the IK answers
    computed from them. Any other chain, or a ``q`` that needs gradients, takes pk's own path.
    """

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        levels = [level.tolist() for level in self._bfs_levels]
        parents = self._direct_parent_idx.tolist()
        types = self.joint_type_indices.tolist()
        self._revolute_frames = [f for f in range(self._num_frames) if types[f] == 1]
        self._revolute_joints = self._joint_indices_clamped[self._revolute_frames]
        z = torch.zeros_like(self.axes)
        z[:, 2] = 1.0
        self._serial_fast = (not self._has_prismatic and bool(self._revolute_frames) and 0 not in self._revolute_frames
                             and levels == [[f] for f in range(self._num_frames)]
                             and parents == [-1] + list(range(self._num_frames - 1)) and torch.equal(self.axes, z))
        # (n_revolute, 1, 4, 4): the static offsets of the revolute frames, broadcast over the batch.
        self._revolute_offsets = self._static_offsets[self._revolute_frames].unsqueeze(1)

    def forward_kinematics_tensor(self, th: torch.Tensor, analytical_grad: bool = True) -> torch.Tensor:
        """(num_frames, B, 4, 4) base-frame poses of every frame for joint angles ``th`` (B, 7) in rad."""
        if not self._serial_fast or th.requires_grad:
            return super().forward_kinematics_tensor(th, analytical_grad)
        B = th.shape[0]
        c, s = torch.cos(th), torch.sin(th)  # on th itself, as pk takes them (the same kernels, the same bits)
        c22 = c + (1 - c)
        c, s, c22 = (t[:, self._revolute_joints].T.unsqueeze(-1) for t in (c, s, c22))  # (n_revolute, B, 1)
        S = self._revolute_offsets
        revolute = torch.stack([S[..., 0] * c + S[..., 1] * s, S[..., 1] * c - S[..., 0] * s, S[..., 2] * c22,
                                S[..., 3].expand(-1, B, -1)], dim=-1)
        local = {f: revolute[k] for k, f in enumerate(self._revolute_frames)}
        offsets = self._static_offsets
        world = [offsets[0].expand(B, 4, 4)]
        for f in range(1, self._num_frames):
            world.append(world[-1] @ (local[f] if f in local else offsets[f].expand(B, 4, 4)))
        return torch.stack(world)


def _build_chain(urdf_text: str, base_link: str, tip_link: str, dtype: torch.dtype) -> pk.SerialChain:
    """The serial chain base_link -> tip_link, with joint offsets computed in float64.

    pytorch-kinematics' own URDF parser turns every rpy into a float32 quaternion (6e-8 rad of error
    per joint, ~1e-7 m at the TCP) before any ``.to(float64)``, and writes a stderr warning for each
    tag it does not know (<contact>, named <visual>s). Kinematics needs only the joints, so the chain
    is built here from the URDF's joint elements.
    """
    root = ET.fromstring(urdf_text)
    by_child = {j.find("child").get("link"): j for j in root.findall("joint")}
    path = []
    link = tip_link
    while link != base_link:
        if link not in by_child:
            raise KeyError(f"no joint path from {base_link} to {tip_link} (stuck at {link})")
        path.append(by_child[link])
        link = path[-1].find("parent").get("link")
    base = pk.Frame(base_link, link=pk.Link(base_link), joint=pk.Joint(dtype=dtype))
    parent = base
    for joint in reversed(path):
        origin = joint.find("origin")
        T = np.eye(4)
        if origin is not None:
            T[:3, :3] = _rpy_matrix(_floats(origin.get("rpy"), (0.0, 0.0, 0.0)))
            T[:3, 3] = _floats(origin.get("xyz"), (0.0, 0.0, 0.0))
        kind = joint.get("type")
        if kind not in ("revolute", "prismatic", "fixed"):
            raise ValueError(f"joint {joint.get('name')} has unsupported type {kind!r}")
        limit = joint.find("limit")
        limits = None if limit is None else (float(limit.get("lower", 0)), float(limit.get("upper", 0)))
        axis = joint.find("axis")
        pk_joint = pk.Joint(joint.get("name"), offset=pk.Transform3d(matrix=torch.tensor(T, dtype=dtype)),
                            joint_type=kind, axis=_floats(None if axis is None else axis.get("xyz"), (1.0, 0.0, 0.0)),
                            dtype=dtype, limits=limits)
        child = joint.find("child").get("link")
        frame = pk.Frame(child, link=pk.Link(child), joint=pk_joint)
        parent.add_child(frame)
        parent = frame
    return _SerialRevoluteChain(pk.Chain(base, dtype=dtype), tip_link, dtype=dtype)


def _solve_active_rows(solver: pk.PseudoInverseIK, q: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
    """``solver.solve`` (pk's ``PseudoInverseIK``, run with ``early_stopping_any_converged``, a float
    ``lr`` and no line search) that steps only the restarts that have not yet converged.

    ``q``: (n * R, 7) starts, R consecutive rows per target; ``target``: (n, 4, 4). Returns pk's
    ``solutions`` (n * R, 7), bit for bit. pk steps every row of the batch until the last target
    stops, and then keeps only each row's first converged iterate ("sticky" convergence), so the
    steps of converged rows are wasted: ~55 % of a filter batch's row-iterations. Each row's
    arithmetic is pk's own kernels (the Jacobian, ``_ik_step_kernel``, the clamped step), which act
    row by row, so leaving rows out changes no other row (tests/test_kinematics_fast.py compares
    with ``solver.solve``). What pk's bookkeeping decides is kept: a target stops when one of its
    restarts converges or, with ``early_stopping_no_improvement="all"``, when all of its restarts
    went ``patience`` steps without a new smallest error; the batch stops when no target is left or
    at ``max_iterations``; a row that never converged returns its last iterate. pk's final error
    check is skipped: it only copies that last iterate into the unconverged rows.
    """
    n = target.shape[0]
    R = q.shape[0] // n
    chain = solver.chain
    problem = torch.arange(n).repeat_interleave(R)
    target_pos, target_wxyz = target[:, :3, 3], matrix_to_quaternion(target[:, :3, :3])
    solutions = q.clone()
    converged = torch.zeros(n * R, dtype=torch.bool)
    remaining = torch.ones(n, dtype=torch.bool)
    stall = solver.early_stopping_no_improvement
    if (stall not in (None, "all") or not solver.early_stopping_any_converged or solver.line_search is not None
            or not isinstance(solver.lr, float) or solver.enforce_joint_limits):
        raise ValueError("_solve_active_rows reproduces PseudoInverseIK only with early_stopping_any_converged, "
                         "early_stopping_no_improvement None or 'all', a float lr, no line search and "
                         "enforce_joint_limits=False")
    err_min = counter = None
    for _ in range(solver.max_iterations):
        if not remaining.any():
            break
        rows = torch.nonzero(~converged).flatten()
        of = problem[rows]
        q_a = q[rows]
        J, m = chain.jacobian_tensor(q_a, True)
        dq, dx = _ik_step_kernel(m, target_pos[of], target_wxyz[of], J, solver._reg_matrix, 1, solver.lm_damping,
                                 solver._task_weight)
        err = dx.squeeze(2)
        now = (err[..., :3].norm(dim=-1) < solver.pos_tolerance) & (err[..., 3:].norm(dim=-1) < solver.rot_tolerance)
        solutions[rows] = q_a
        converged[rows[now]] = True
        remaining[of[now]] = False
        if stall == "all":
            size = err.norm(dim=-1)
            if err_min is None:
                err_min, counter = torch.zeros(n * R, dtype=size.dtype), torch.zeros(n * R, dtype=size.dtype)
                err_min[rows] = size
            else:
                improved = size < err_min[rows]
                err_min[rows] = torch.where(improved, size, err_min[rows])
                counter[rows] = torch.where(improved, torch.zeros_like(size), counter[rows] + 1)
            remaining[of[counter[rows] > solver.early_stopping_no_improvement_patience]] = False
        q_a = q_a.add(dq.squeeze(2), alpha=solver.lr)
        if solver.clamp_to_limits:
            q_a = torch.clamp(q_a, chain.low, chain.high)
        q[rows] = q_a
    rows = torch.nonzero(~converged).flatten()
    solutions[rows] = q[rows]
    return solutions


def _rotation_angle(R_a: torch.Tensor, R_b: torch.Tensor) -> torch.Tensor:
    """Geodesic angle between rotation matrices (..., 3, 3); atan2 keeps it accurate near 0 and pi."""
    R = R_a.transpose(-1, -2) @ R_b
    cos = (R.diagonal(dim1=-2, dim2=-1).sum(-1) - 1.0) / 2.0
    vee = torch.stack([R[..., 2, 1] - R[..., 1, 2], R[..., 0, 2] - R[..., 2, 0], R[..., 1, 0] - R[..., 0, 1]], -1)
    return torch.atan2(vee.norm(dim=-1) / 2.0, cos)


class FR3Kinematics:
    """Batched FK/IK of the serial chain ``description.base_link`` -> ``description.tcp_link``.

    ``dtype``: float64 (default) because the solver's internal 1e-6 m tolerance sits at float32's
    resolution, and float32 was no faster here (a batch of 256 top-down targets takes the same time).
    FK matches PyBullet to 5e-8 m; that is PyBullet's own single-precision build.
    """

    def __init__(self, description: RobotDescription, *, dtype: torch.dtype = torch.float64,
                 answer_grid_rad: float = ANSWER_GRID_RAD):
        """``answer_grid_rad``: the grid IK answers are rounded to (rad; 0: the solver's raw answers, which
        are reproducible on one CPU kernel set only; see ANSWER_GRID_RAD)."""
        if not (answer_grid_rad >= 0 and np.isfinite(answer_grid_rad)):
            raise ConfigError(f"answer_grid_rad must be a finite value >= 0 (rad), got {answer_grid_rad!r}.")
        self.answer_grid_rad = float(answer_grid_rad)
        try:
            text = description.urdf_path.read_text(encoding="utf-8")
            chain = _build_chain(text, description.base_link, description.tcp_link, dtype)
        except (OSError, ET.ParseError, KeyError, ValueError) as exc:
            raise RobotDescriptionError(
                f"cannot build the kinematic chain from {description.urdf_path} ({exc}); reload the "
                "description with grasp_bench.robot.load_fr3().") from exc
        names = tuple(chain.get_joint_parameter_names(exclude_fixed=True))
        if names != tuple(description.arm_joints):
            raise RobotDescriptionError(
                f"chain {description.base_link} -> {description.tcp_link} has joints {names}, expected "
                f"{description.arm_joints}.")
        limits = description.arm_limits
        self.description = description
        self.dtype = dtype
        self.lower = np.asarray(limits.lower, dtype=np.float64)
        """(7,) lower joint limits (rad)."""
        self.upper = np.asarray(limits.upper, dtype=np.float64)
        """(7,) upper joint limits (rad)."""
        self._lower = torch.tensor(self.lower, dtype=dtype)
        self._upper = torch.tensor(self.upper, dtype=dtype)
        # pytorch-kinematics projects onto chain.low/high; make them the FR3 limits explicitly rather
        # than trusting whatever URDF the chain came from.
        chain.low = self._lower.clone()
        chain.high = self._upper.clone()
        self._chain = chain
        self._joint_limits = torch.stack([self._lower, self._upper], dim=1)  # (7, 2) as pk wants
        self._ready = torch.tensor(description.ready_q, dtype=dtype)

    # -- forward kinematics ------------------------------------------------------------------------
    def _as_q(self, q: np.ndarray, what: str) -> tuple[torch.Tensor, bool]:
        arr = np.asarray(q, dtype=np.float64)
        single = arr.ndim == 1
        arr = arr.reshape(1, -1) if single else arr
        if arr.ndim != 2 or arr.shape[1] != 7 or not np.isfinite(arr).all():
            raise ConfigError(f"{what} must be a finite (7,) or (B, 7) array of joint angles, got shape "
                              f"{np.shape(q)}.")
        return torch.as_tensor(arr, dtype=self.dtype), single

    def _fk(self, q: torch.Tensor) -> torch.Tensor:
        return self._chain.forward_kinematics(q).get_matrix()

    def fk(self, q: np.ndarray) -> np.ndarray:
        """``T_base_tcp`` for joint angles ``q`` (rad): (7,) -> (4, 4), (B, 7) -> (B, 4, 4)."""
        qt, single = self._as_q(q, "q")
        with torch.inference_mode():
            T = self._fk(qt).numpy().astype(np.float64)
        return T[0] if single else T

    # -- inverse kinematics ------------------------------------------------------------------------
    def _errors(self, q: torch.Tensor, target: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        T = self._fk(q)
        return (T[:, :3, 3] - target[:, :3, 3]).norm(dim=-1), _rotation_angle(T[:, :3, :3], target[:, :3, :3])

    def _within(self, q: torch.Tensor) -> torch.Tensor:
        return ((q >= self._lower) & (q <= self._upper)).all(dim=-1)

    def _solve(self, starts: torch.Tensor, target: torch.Tensor, iterations: int, stop_stalled: bool) -> torch.Tensor:
        """(n, R, 7) start configurations for n targets -> (n, R, 7) solutions, within the limits."""
        n, R, _ = starts.shape
        solver = pk.PseudoInverseIK(
            self._chain, retry_configs=starts[0], joint_limits=self._joint_limits,
            pos_tolerance=_SOLVER_TOL[0], rot_tolerance=_SOLVER_TOL[1], max_iterations=iterations,
            early_stopping_any_converged=True, early_stopping_no_improvement="all" if stop_stalled else None,
            # Projected steps instead of pk's post-hoc wrap-clamp-refine (10 extra iterations per call).
            enforce_joint_limits=False, clamp_to_limits=True)
        solutions = _solve_active_rows(solver, starts.reshape(n * R, 7).clone(),
                                       pk.Transform3d(matrix=target, dtype=self.dtype).get_matrix())
        return torch.clamp(solutions.view(n, R, 7), self._lower, self._upper)

    def ik(self, targets: np.ndarray, q_seed: np.ndarray | None = None, seed: int = 0,
           pos_tol_m: float = 1e-3, rot_tol_rad: float = 1e-2, seed_only: bool = False,
           first_round: IKResult | None = None) -> IKResult:
        """Joint angles that put the TCP at ``targets`` ((4, 4) or (B, 4, 4) ``T_base_tcp``).

        ``q_seed`` ((7,) or (B, 7), default the ready pose) is tried first; among the restarts that
        succeed, the one closest to it in joint space is returned. ``seed`` drives the restarts.
        ``seed_only``: run the first round alone (from ``q_seed``, no random restarts): the answers of
        the targets it solves are those of the full call, which never revisits a solved target.
        ``first_round``: what a ``seed_only`` call with these very arguments returned; the full call
        then starts after its first round (which draws no random numbers), with the same answers as
        a full call from scratch, instead of solving that round again.
        """
        T = np.asarray(targets, dtype=np.float64)
        T = T.reshape(1, 4, 4) if T.shape == (4, 4) else T
        if T.ndim != 3 or T.shape[1:] != (4, 4) or not np.isfinite(T).all():
            raise ConfigError(f"targets must be a finite (4, 4) or (B, 4, 4) array, got shape {np.shape(targets)}.")
        if not (pos_tol_m > 0 and rot_tol_rad > 0):
            raise ConfigError("pos_tol_m and rot_tol_rad must be positive.")
        B = T.shape[0]
        if B == 0:
            empty = np.zeros(0)
            return IKResult(q=np.zeros((0, 7)), success=np.zeros(0, dtype=bool), pos_error_m=empty,
                            rot_error_rad=empty.copy())
        if q_seed is None:
            q0 = self._ready.expand(B, 7)
        else:
            q0, _ = self._as_q(q_seed, "q_seed")
            if q0.shape[0] not in (1, B):
                raise ConfigError(f"q_seed has {q0.shape[0]} rows for {B} targets; pass (7,) or (B, 7).")
            q0 = q0.expand(B, 7)
        q0 = torch.clamp(q0, self._lower, self._upper)
        target = torch.as_tensor(T, dtype=self.dtype)

        def badness(pos: torch.Tensor, rot: torch.Tensor) -> torch.Tensor:
            return pos / pos_tol_m + rot / rot_tol_rad

        gen = torch.Generator(device="cpu").manual_seed(int(seed))
        rounds = _ROUNDS[:1] if seed_only else _ROUNDS
        if first_round is None:
            q_best = q0.clone()
            pos_best, rot_best = self._errors(q0, target)
            ok_best = torch.zeros(B, dtype=torch.bool)
            todo = torch.arange(B)
        else:
            if first_round.q.shape != (B, 7):
                raise ConfigError(f"first_round has {first_round.q.shape[0]} rows for {B} targets.")
            q_best = torch.as_tensor(first_round.q, dtype=self.dtype).clone()
            pos_best = torch.as_tensor(first_round.pos_error_m, dtype=self.dtype).clone()
            rot_best = torch.as_tensor(first_round.rot_error_rad, dtype=self.dtype).clone()
            ok_best = torch.as_tensor(first_round.success).clone()
            todo = torch.nonzero(~ok_best).flatten()
            rounds = rounds[1:]
        # inference_mode, not no_grad: the same kernels, but each op skips the autograd and view /
        # version tracking that no_grad still passes through: ~20 % of a solve made of hundreds of
        # tiny ops (the 94 IK calls of an antipodal delicate seed-0 run, replayed).
        with torch.inference_mode():
            for n_random, iterations, stop_stalled in rounds:
                if todo.numel() == 0:
                    break
                n = todo.numel()
                if n_random == 0:
                    starts = q0[todo].unsqueeze(1)
                else:
                    u = torch.rand((n, n_random, 7), generator=gen, dtype=self.dtype)
                    starts = self._lower + (self._upper - self._lower) * u
                R = starts.shape[1]
                q = self._solve(starts, target[todo], iterations, stop_stalled)
                pos, rot = self._errors(q.reshape(n * R, 7), target[todo].repeat_interleave(R, dim=0))
                pos, rot = pos.view(n, R), rot.view(n, R)
                ok = (pos <= pos_tol_m) & (rot <= rot_tol_rad) & self._within(q)
                # Successful restarts: nearest to the seed. Otherwise: smallest normalised error.
                distance = (q - q0[todo].unsqueeze(1)).norm(dim=-1)
                pick = torch.where(ok, distance, 1e6 + badness(pos, rot)).argmin(dim=1)
                rows = torch.arange(n)
                c_q, c_pos, c_rot, c_ok = q[rows, pick], pos[rows, pick], rot[rows, pick], ok[rows, pick]
                better = c_ok | (badness(c_pos, c_rot) < badness(pos_best[todo], rot_best[todo]))
                idx = todo[better]
                q_best[idx], pos_best[idx], rot_best[idx], ok_best[idx] = (
                    c_q[better], c_pos[better], c_rot[better], c_ok[better])
                todo = todo[~c_ok]
            if self.answer_grid_rad > 0:
                # The errors and success are those of the answer as returned (rounding can lose a
                # success at a tolerance's edge, never make one).
                q_best = self._on_grid(q_best)
                pos_best, rot_best = self._errors(q_best, target)
                ok_best = ok_best & (pos_best <= pos_tol_m) & (rot_best <= rot_tol_rad)
        return IKResult(q=q_best.numpy().astype(np.float64), success=ok_best.numpy().copy(),
                        pos_error_m=pos_best.numpy().astype(np.float64),
                        rot_error_rad=rot_best.numpy().astype(np.float64))

    def _on_grid(self, q: torch.Tensor) -> torch.Tensor:
        """``q`` rounded to ``answer_grid_rad`` and kept inside the limits. Rounding is elementwise IEEE
        arithmetic, the same on every kernel set, and a value already on the grid stays where it is."""
        g = self.answer_grid_rad
        return torch.clamp(torch.round(q / g) * g, self._lower, self._upper)
