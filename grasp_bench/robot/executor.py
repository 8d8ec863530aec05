"""The grasp executor: from a ranked GraspSet in the camera frame to one physically judged attempt.

Steps (one attempt):
1. grasps -> world frame -> Franka TCP targets (GraspNet gripper frame x = approach, y = closing);
2. drop grasps whose fingertips would end below the table (small shifts back along the approach are
   allowed: the clamp that keeps 1-2 cm tall objects graspable) and, in arm mode, grasps the FR3
   cannot reach at the pre-grasp and the grasp (batched IK, FR3 limits);
3. execute the best remaining grasp: pre-grasp 10 cm back along the approach, straight-line approach,
   force-capped close, lift, hold; the arm and fingers are simulated bodies that can push objects;
4. judge on the objects themselves (never on finger width): lifted above a threshold, off the table,
   touching both fingers through the hold.
The executor reports which objects left the table but removes none: what leaves the scene is the
episode's decision (``ClutterClearEnv``), after which ``retreat`` sends the robot home.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, replace

import numpy as np

from grasp_bench.grasp import GraspSet
from grasp_bench.outcome import AttemptResult, Outcome
from grasp_bench.pointcloud import FRANKA_HAND, GripperGeometry
from grasp_bench.recording.attempt_record import encode_proposals, finger_contacts, grasp_record, top_ranked
from grasp_bench.robot.config import MIN_CLEARANCE_RISE, MODES, ExecutorConfig
from grasp_bench.robot.kinematics import FR3Kinematics, converged
from grasp_bench.sim.backend import Arm, FloatingHand, Robot, World

__all__ = ["MODES", "OPENING_GRID_M", "Candidate", "ExecutorConfig", "GraspExecutor", "GraspFilter", "fingertip_points", "grasps_to_tcp"]

# GraspNet gripper frame (x approach, y closing, z height) -> Franka TCP frame (z approach, y finger
# motion, x = y cross z). Columns are the TCP axes written in the grasp frame.
R_GRASP_TCP = np.array([[0.0, 0.0, 1.0], [0.0, 1.0, 0.0], [-1.0, 0.0, 0.0]])
# The same grasp with the hand turned half a turn about the approach: the fingers are symmetric.
R_FLIP = np.diag([-1.0, -1.0, 1.0])
# Jaw openings are commanded on this grid (m). A network's regressed width carries its forward pass's last
# bits, which torch's kernel sets round differently (FineGrasp, 5 delicate scenes x 1024 grasps: up to
# 5.7e-8 m apart between AVX2 and scalar kernels), and the fingers' contact turns that into other outcomes
# as the IK's last bits did (kinematics.ANSWER_GRID_RAD). 10 um is 175 times that gap and a two-thousandth
# of the opening margin; with both grids FineGrasp's 25 delicate episodes went the same way on both kernel
# sets (results/cpu_kernels/command_grids/).
OPENING_GRID_M = 1e-5

@dataclass(frozen=True)
class Candidate:
    """A feasible grasp: its rank in the policy's set and the TCP poses to visit (world frame)."""

    rank: int
    width_m: float
    """The jaw opening used on the approach (the grasp's width plus the margin, capped at the stroke, on
    OPENING_GRID_M)."""
    grasp_width_m: float
    """The width the policy proposed."""
    T_world_tcp: np.ndarray
    T_world_pregrasp: np.ndarray
    q_grasp: np.ndarray | None
    q_pregrasp: np.ndarray | None


def grasps_to_tcp(grasps_world: GraspSet, fingertip_below_tcp_m: float) -> np.ndarray:
    """TCP poses (N x 4 x 4, world) that put the fingertips at ``t + depth * approach``."""
    T = np.tile(np.eye(4), (len(grasps_world), 1, 1))
    R = grasps_world.rotations
    T[:, :3, :3] = R @ R_GRASP_TCP
    approach = R[:, :, 0]
    T[:, :3, 3] = grasps_world.translations + (grasps_world.depths - fingertip_below_tcp_m)[:, None] * approach
    return T


def fingertip_points(T_world_tcp: np.ndarray, width_m: np.ndarray, fingertip_below_tcp_m: float,
                     hand: GripperGeometry = FRANKA_HAND) -> np.ndarray:
    """The 8 pad-tip corners (N x 8 x 3, world) of an open hand: the lowest points a grasp reaches.

    Pad tips lie ``fingertip_below_tcp_m`` along the approach (TCP z), at +-width/2 along TCP y (inner
    face) and ``hand.finger_width_m`` further out (outer face), and span +-``hand.pad_height_m`` / 2
    along TCP x (the grasp frame's height axis; robots/fr3/franka_hand.json)."""
    n = T_world_tcp.shape[0]
    pad_half_x_m = 0.5 * hand.pad_height_m
    corners = []
    for sy in (-1.0, 1.0):
        for dy in (0.0, hand.finger_width_m):  # inner face and outer face of the pad
            for sx in (-1.0, 1.0):
                corners.append((sx * pad_half_x_m, sy, dy, fingertip_below_tcp_m))
    pts = np.zeros((n, len(corners), 3))
    for k, (x, sy, dy, z) in enumerate(corners):
        local = np.stack([np.full(n, x), sy * (0.5 * width_m + dy), np.full(n, z)], axis=1)
        pts[:, k] = np.einsum("nij,nj->ni", T_world_tcp[:, :3, :3], local) + T_world_tcp[:, :3, 3]
    return pts


class GraspFilter:
    """Turns a ranked camera-frame GraspSet into feasible candidates (table clearance, then IK)."""

    def __init__(self, config: ExecutorConfig, kinematics: FR3Kinematics | None, T_world_base: np.ndarray,
                 count_all: bool = True):
        self.config = config
        self.count_all = count_all
        """``best()``: count every feasible grasp (the rows' ``n_feasible`` as ever) or solve lazily."""
        self.kinematics = kinematics
        self.T_world_base = np.asarray(T_world_base, dtype=float)
        self.T_base_world = np.linalg.inv(self.T_world_base)

    def _cleared(self, grasps: GraspSet, T_world_camera: np.ndarray, fingertip_below_tcp_m: float,
                 max_width_m: float):
        """The top-ranked grasps that clear the table: (ranked, world grasps, widths, T_tcp, T_pre, keep)."""
        cfg = self.config
        ranked = np.argsort(-grasps.scores, kind="stable")[: cfg.max_candidates]
        if ranked.size == 0:
            return None
        world = grasps[ranked].transformed(T_world_camera)
        T_tcp = grasps_to_tcp(world, fingertip_below_tcp_m)
        widths = np.minimum(np.round(np.clip(world.widths + cfg.open_margin_m, 0.0, max_width_m) / OPENING_GRID_M)
                            * OPENING_GRID_M, max_width_m)
        approach = T_tcp[:, :3, 2]
        # Table clearance: shift back along the approach until the lowest pad corner clears the table.
        low = fingertip_points(T_tcp, widths, fingertip_below_tcp_m)[:, :, 2].min(axis=1)
        deficit = np.maximum(0.0, cfg.table_clearance_m - low)
        rise_per_m = -approach[:, 2]  # moving back along the approach raises the hand by this per metre
        with np.errstate(divide="ignore", invalid="ignore"):
            shift = np.where(deficit > 0, deficit / rise_per_m, 0.0)
        ok = (deficit == 0) | ((rise_per_m > MIN_CLEARANCE_RISE) & (shift <= cfg.max_clearance_shift_m))
        T_tcp[:, :3, 3] -= np.where(ok, shift, 0.0)[:, None] * approach
        T_pre = T_tcp.copy()
        T_pre[:, :3, 3] -= cfg.pregrasp_distance_m * approach
        keep = np.flatnonzero(ok)
        if keep.size == 0:
            return None
        return ranked, world, widths, T_tcp, T_pre, keep

    @staticmethod
    def _variants(keep: np.ndarray, T_tcp: np.ndarray, T_pre: np.ndarray) -> list:
        """Both hand orientations (the fingers are symmetric) of each kept grasp, unflipped first."""
        variants = []
        for i in keep:
            for flip in (np.eye(3), R_FLIP):
                Tg, Tp = T_tcp[i].copy(), T_pre[i].copy()
                Tg[:3, :3] = Tg[:3, :3] @ flip
                Tp[:3, :3] = Tp[:3, :3] @ flip
                variants.append((i, Tg, Tp))
        return variants

    def candidates(self, grasps: GraspSet, T_world_camera: np.ndarray, fingertip_below_tcp_m: float,
                   max_width_m: float, seed: int = 0) -> list[Candidate]:
        """Feasible candidates in rank order (best first): every examined grasp's IK solved."""
        cleared = self._cleared(grasps, T_world_camera, fingertip_below_tcp_m, max_width_m)
        if cleared is None:
            return []
        ranked, world, widths, T_tcp, T_pre, keep = cleared
        if self.kinematics is None:  # floating hand: anything above the table is reachable
            return [Candidate(int(ranked[i]), float(widths[i]), float(world.widths[i]), T_tcp[i], T_pre[i], None, None)
                    for i in keep]
        variants = self._variants(keep, T_tcp, T_pre)
        return self._solved(cleared, variants, self.kinematics.ik(self._targets(variants), seed=seed))

    def _targets(self, variants: list) -> np.ndarray:
        """The IK batch of ``variants`` (base frame): every grasp pose, then every pre-grasp pose."""
        return np.stack([self.T_base_world @ v[1] for v in variants] + [self.T_base_world @ v[2] for v in variants])

    @staticmethod
    def _solved(cleared, variants: list, ik) -> list[Candidate]:
        """The candidates of ``variants`` whose grasp and pre-grasp ``ik`` solved, in rank order."""
        ranked, world, widths = cleared[:3]
        m = len(variants)
        out: list[Candidate] = []
        done: set[int] = set()
        for k, (i, Tg, Tp) in enumerate(variants):
            if i in done or not (ik.success[k] and ik.success[m + k]):
                continue
            done.add(i)
            out.append(Candidate(int(ranked[i]), float(widths[i]), float(world.widths[i]), Tg, Tp, ik.q[k], ik.q[m + k]))
        out.sort(key=lambda c: list(ranked).index(c.rank))
        return out

    def best(self, grasps: GraspSet, T_world_camera: np.ndarray, fingertip_below_tcp_m: float,
             max_width_m: float, seed: int = 0) -> tuple[Candidate | None, int]:
        """The candidate ``candidates()`` would put first, and how many grasps count as feasible.

        ``count_all`` (the default): the count is ``len(candidates())``. The batch of ``candidates()``
        is solved from the seed configuration alone first (its first round, the same computation, so
        the same answers; a target solved there keeps its answer in the full solve). When every
        examined grasp has a hand orientation solved there and the best grasp's unflipped pair is
        among them, that is the answer; otherwise the full solve runs, continued from that first
        round rather than solving it twice. Exact, but the first round of
        all 4 x N targets is most of the IK time: it saves ~7 % of the filter.
        ``count_all=False``: only the best grasp's unflipped pair is solved (2 targets); when both
        converge to the solver's own tolerance (an answer that does not depend on the rest of the
        batch) that grasp runs, with the joint angles ``candidates()`` gives it, and the count is the
        grasps that clear the table, whose reachability was not examined. 3-4x less IK per attempt,
        but the recorded ``n_feasible`` then differs from today's wherever IK rejects an examined grasp
        (results/delicate/oracle, labels, random; not antipodal).
        """
        cleared = self._cleared(grasps, T_world_camera, fingertip_below_tcp_m, max_width_m)
        if cleared is None:
            return None, 0
        ranked, world, widths, T_tcp, T_pre, keep = cleared
        if self.kinematics is None:  # floating hand: anything above the table is reachable
            i = keep[0]
            return Candidate(int(ranked[i]), float(widths[i]), float(world.widths[i]), T_tcp[i], T_pre[i], None,
                             None), len(keep)
        if not self.count_all:
            i = keep[0]
            ik = self.kinematics.ik(np.stack([self.T_base_world @ T_tcp[i], self.T_base_world @ T_pre[i]]),
                                    seed=seed, seed_only=True)
            if converged(ik).all():
                return Candidate(int(ranked[i]), float(widths[i]), float(world.widths[i]), T_tcp[i].copy(),
                                 T_pre[i].copy(), ik.q[0], ik.q[1]), len(keep)
            found = self.candidates(grasps, T_world_camera, fingertip_below_tcp_m, max_width_m, seed=seed)
            return (found[0] if found else None), len(found)
        variants = self._variants(keep, T_tcp, T_pre)
        targets = self._targets(variants)
        first = self.kinematics.ik(targets, seed=seed, seed_only=True)
        m = len(variants)
        pair_solved = (first.success[:m] & first.success[m:]).reshape(-1, 2)  # (grasps, [unflipped, flipped])
        if not (pair_solved[0, 0] and pair_solved.any(axis=1).all()):
            # candidates()' full solve, continued from the first round just solved, not redone.
            found = self._solved(cleared, variants, self.kinematics.ik(targets, seed=seed, first_round=first))
            return (found[0] if found else None), len(found)
        i, Tg, Tp = variants[0]
        return Candidate(int(ranked[i]), float(widths[i]), float(world.widths[i]), Tg, Tp, first.q[0], first.q[m]), len(keep)


class ArmMotion:
    """Moves the FR3 arm: teleport to the pre-grasp configuration, straight TCP lines by batched IK."""

    def __init__(self, robot: Arm, kinematics: FR3Kinematics, T_base_world: np.ndarray):
        self.robot = robot
        self.kinematics = kinematics
        self.T_base_world = T_base_world

    def place_at_pregrasp(self, candidate: Candidate) -> None:
        self.robot.reset_arm(candidate.q_pregrasp)

    def plan_line(self, T_from: np.ndarray, T_to: np.ndarray, n: int):
        """Joint waypoints (n x 7) along the straight TCP line (one batched IK seeded at the current
        configuration, so every waypoint stays on the same arm branch); None if any is unreachable."""
        s = np.arange(1, n + 1) / n
        T = np.tile(T_to, (n, 1, 1))
        T[:, :3, 3] = T_from[:3, 3] + s[:, None] * (T_to[:3, 3] - T_from[:3, 3])
        result = self.kinematics.ik(self.T_base_world @ T, q_seed=self.robot.arm_q())
        return result.q if result.success.all() else None

    def path(self, plan):
        """The joint path (n + 1 x 7, rad) from the current configuration through the waypoints."""
        return np.vstack([self.robot.arm_q(), plan])

    def command(self, path, s: float) -> None:
        """Command the point at fraction ``s`` in [0, 1] of ``path``."""
        x = s * (len(path) - 1)
        i = min(int(np.floor(x)), len(path) - 2)
        self.robot.command_arm(path[i] + (x - i) * (path[i + 1] - path[i]))

    def home(self) -> None:
        self.robot.reset_arm(np.asarray(self.robot.description.ready_q))


class HandMotion:
    """Moves the free-floating hand: its carrying constraint follows straight TCP lines."""

    def __init__(self, hand: FloatingHand):
        self.robot = hand

    def place_at_pregrasp(self, candidate: Candidate) -> None:
        self.robot.teleport_tcp(candidate.T_world_pregrasp)

    def plan_line(self, T_from: np.ndarray, T_to: np.ndarray, n: int):
        return (T_from.copy(), T_to.copy())

    def path(self, plan):
        """The TCP line (from, to), world frame: the plan itself."""
        return plan

    def command(self, path, s: float) -> None:
        """Carry the TCP to fraction ``s`` in [0, 1] of the line ``path``."""
        T_from, T_to = path
        T = T_to.copy()
        T[:3, 3] = T_from[:3, 3] + s * (T_to[:3, 3] - T_from[:3, 3])
        self.robot.command_tcp(T)

    def home(self) -> None:
        self.robot.home()


class GraspExecutor:
    """Executes grasps with the simulated FR3 (``mode="arm"``) or a free Franka Hand (``"floating"``).

    ``world`` and ``robot`` are any backend's (``grasp_bench.sim.backend``): an ``Arm`` in arm mode, a
    ``FloatingHand`` in floating mode.
    """

    WAYPOINTS = 8

    def __init__(self, world: World, robot: Robot, config: ExecutorConfig | None = None,
                 kinematics: FR3Kinematics | None = None):
        self.world = world
        self.robot = robot
        self.config = config or ExecutorConfig()
        if self.config.mode == "arm":
            self.kinematics = kinematics or FR3Kinematics(robot.description)
            T_world_base = robot.T_world_base
            self.filter = GraspFilter(self.config, self.kinematics, T_world_base)
            self.motion = ArmMotion(robot, self.kinematics, self.filter.T_base_world)
        else:
            self.kinematics = None
            self.filter = GraspFilter(self.config, None, np.eye(4))
            self.motion = HandMotion(robot)
        self.dt = world.physics.time_step_s
        self._away = False
        """True from an attempt that moved the robot until ``retreat``."""
        self.observer: Callable[[str], None] | None = None
        """Called with the phase name ("pregrasp", "approach", "close", "lift", "hold") after every
        physics step of an attempt, for recordings; it may read the world but must not change it.
        None (the default): never called, and the attempt steps exactly as it always has."""

    # -- helpers -----------------------------------------------------------------------------------
    def _robot_in_contact(self, force_limit: float | None) -> bool:
        """True if the robot touches the table, or any object with more than ``force_limit`` N."""
        if self.robot.contacts_with_table():
            return True
        if force_limit is None:
            return False
        for index in self.world.object_indices:
            if any(f > force_limit for _, f in self.robot.contacts_with_object(index)):
                return True
        return False

    def _robot_touches_scene(self) -> bool:
        """True if the robot has any contact point with the table or an object. For a pose reached by a
        teleport, before any step: there PyBullet's collision detection reports the points where a link
        is inside an object but 0 N on each (no solve has run), so a force test cannot see them
        (docs/backends.md, "PyBullet's pre-grasp check")."""
        if self.robot.contacts_with_table():
            return True
        return any(self.robot.contacts_with_object(index) for index in self.world.object_indices)

    def _step(self, n: int, phase: str) -> None:
        """``world.step(n)``; one step at a time when an observer watches (the same physics)."""
        if self.observer is None:
            self.world.step(n)
            return
        for _ in range(n):
            self.world.step()
            self.observer(phase)

    def _follow(self, plan, duration_s: float, watch_collisions: bool, phase: str) -> bool:
        """Track a planned line over ``duration_s``, then settle 0.1 s; False on a collision."""
        path = self.motion.path(plan)  # built once, not at every step
        steps = max(1, int(round(duration_s / self.dt)))
        for k in range(1, steps + 1):
            self.motion.command(path, k / steps)
            self.world.step()
            if self.observer is not None:
                self.observer(phase)
            if watch_collisions and k % 4 == 0 and self._robot_in_contact(self.config.collision_force_n):
                return False
        self._step(int(round(0.1 / self.dt)), phase)
        return True

    def _between_fingers(self) -> set[int]:
        """Scene indices of objects touching both fingers."""
        left, right = self.robot.finger_link_ids
        held = set()
        for index in self.world.object_indices:
            links = {link for link, _ in self.robot.contacts_with_object(index)}
            if left in links and right in links:
                held.add(index)
        return held

    def _lifted(self, z_before: dict[int, float]) -> set[int]:
        on_table = self.world.objects_touching_table()
        return {
            i for i in self.world.object_indices
            if i not in on_table and self.world.object_pose(i)[2, 3] - z_before[i] >= self.config.lift_success_m
        }

    # -- one attempt -------------------------------------------------------------------------------
    def execute(self, grasps: GraspSet, T_world_camera: np.ndarray, seed: int = 0) -> AttemptResult:
        """Run the best feasible grasp of ``grasps`` (camera frame) and judge it; see the module doc."""
        cfg = self.config
        desc = self.robot.description
        n = len(grasps)
        if n == 0:
            return AttemptResult(Outcome.NO_GRASP, detail="the policy proposed no grasp", record={"failed_phase": "plan"})
        # What the filter examines, kept exactly in the row (a replay feeds it back; attempt_record).
        record: dict = {"proposals": encode_proposals(grasps, top_ranked(grasps, cfg.max_candidates))}
        c, n_feasible = self.filter.best(grasps, T_world_camera, desc.fingertip_below_tcp_m, 2 * desc.finger_max_m,
                                         seed=seed)
        base = dict(n_proposed=n, n_feasible=n_feasible)
        if c is None:
            return AttemptResult(Outcome.UNREACHABLE, detail="no examined grasp clears the table and is reachable",
                                 record={**record, "failed_phase": "filter"}, **base)
        base.update(grasp_rank=c.rank, grasp_width_m=c.grasp_width_m)
        record["grasp"] = grasp_record(grasps[[c.rank]].transformed(T_world_camera), c.rank, c.T_world_tcp, c.width_m)
        physics: dict = {}
        z_before = {i: float(self.world.object_pose(i)[2, 3]) for i in self.world.object_indices}
        name = lambda i: self.world.object_spec(i).name  # noqa: E731

        def rise() -> dict[str, float]:
            """How far each object (by scene index) rose since the attempt began (m)."""
            return {str(i): round(float(self.world.object_pose(i)[2, 3]) - z_before[i], 6)
                    for i in self.world.object_indices}

        def fail(outcome: Outcome, detail: str, phase: str, obj: int | None = None) -> AttemptResult:
            extra = {} if obj is None else dict(object_index=obj, object_name=name(obj))
            done = {**record, "failed_phase": phase, "physics": physics}
            return self._finish(AttemptResult(outcome, detail=detail, record=done, **extra, **base), z_before)

        # Pre-grasp: the hand is placed there directly (the move from home happens high above the
        # clutter and is not what the benchmark measures); touching anything there is a collision.
        self.motion.place_at_pregrasp(c)
        self.robot.reset_fingers(c.width_m)
        self.world.update_contacts()
        if self.observer is not None:
            self.observer("pregrasp")
        if self._robot_touches_scene():
            return fail(Outcome.COLLISION, "the hand touches the scene at the pre-grasp", "pregrasp")

        approach = self.motion.plan_line(c.T_world_pregrasp, c.T_world_tcp, self.WAYPOINTS)
        if approach is None:
            return fail(Outcome.UNREACHABLE, "the straight approach leaves the FR3's reach", "approach")
        if not self._follow(approach, cfg.pregrasp_distance_m / cfg.approach_speed_mps, watch_collisions=True,
                            phase="approach"):
            return fail(Outcome.COLLISION, "contact above the force limit, or with the table, during the approach",
                        "approach")

        self.robot.command_fingers(0.0, cfg.grip_force_n)
        self._step(int(round(cfg.close_time_s / self.dt)), "close")
        indices = self.world.object_indices
        physics["finger_width_after_close_m"] = round(float(self.robot.finger_width()), 6)
        physics["contacts_at_close"] = finger_contacts([self.robot.contacts_with_object(i) for i in indices],
                                                       self.robot.finger_link_ids, indices)
        held = self._between_fingers()
        if not held:
            return fail(Outcome.EMPTY_CLOSE, "no object between both pads after closing", "close")
        target = max(held, key=lambda i: z_before[i])  # the topmost held object if several

        T_lift = self.robot.tcp_pose()
        T_up = T_lift.copy()
        T_up[2, 3] += cfg.lift_height_m
        lift = self.motion.plan_line(T_lift, T_up, self.WAYPOINTS)
        if lift is None:
            return fail(Outcome.UNREACHABLE, "the lift leaves the FR3's reach", "lift", target)
        self._follow(lift, cfg.lift_height_m / cfg.lift_speed_mps, watch_collisions=False, phase="lift")
        physics["rise_after_lift_m"] = rise()
        lifted = self._lifted(z_before)
        if len(lifted) >= 2:
            return fail(Outcome.DOUBLE, f"objects {sorted(lifted)} came off the table", "lift", target)
        held_lifted = lifted & self._between_fingers()
        if not held_lifted:
            return fail(Outcome.SLIPPED, "the object stayed behind during the lift", "lift", target)
        obj = next(iter(held_lifted))
        self._step(int(round(cfg.hold_time_s / self.dt)), "hold")
        physics["rise_after_hold_m"] = rise()
        if obj not in (self._lifted(z_before) & self._between_fingers()):
            return fail(Outcome.DROPPED, "the object left the fingers during the hold", "hold", obj)
        done = {**record, "failed_phase": None, "physics": physics}
        return self._finish(AttemptResult(Outcome.SUCCESS, object_index=obj, object_name=name(obj), record=done,
                                          **base), z_before)

    def _finish(self, result: AttemptResult, z_before: dict[int, float]) -> AttemptResult:
        """Record what left the table; the robot stays where the attempt ended until ``retreat``."""
        self._away = True
        return replace(result, removed=tuple(sorted(self._lifted(z_before))))

    def retreat(self) -> None:
        """Send the robot home with open fingers and let the remaining objects settle; a no-op when
        the last attempt never moved the robot (no grasp, none reachable)."""
        if not self._away:
            return
        self._away = False
        self.motion.home()
        self.robot.reset_fingers(2 * self.robot.description.finger_max_m)
        if self.world.object_indices:
            self.world.settle(min_time_s=0.1, timeout_s=self.config.settle_after_s)
