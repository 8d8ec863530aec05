"""`GroundedGrasp-Object-v0` and `GroundedGrasp-Part-v0`: one grasp for a spoken prompt, the FineGrasp
paper's semantic-grasping trials.

An episode is one trial: reset drops a scene of the ``object-grounding`` or ``part-grounding`` suite
(seeded, as ``ClutterClear``) and returns the first frame, with the scene's prompt in ``info``. The one
step takes the policy's grasps for the whole scene and runs the paper's pipeline on them: the grounder
gives the prompt's mask, ``grounding.mask_filter`` keeps the grasps whose centre is in it, the best kept
grasp is executed, and ``evaluate`` judges it. Everything else (scene, camera, robot, executor, removal
of lifted objects) is ``ClutterClearEnv``'s, inherited unchanged.

Judging, in the order applied:
- **grounding failed**: the grounder raised (in ``reset`` or ``ground``), ran past
  ``grounder_timeout_s``, returned something ``grounding.base.check_mask`` refuses, found nothing, or
  gave a mask of which less than ``GROUNDING_PRECISION_MIN`` lies on the prompt's true object (or part).
  The robot does not move and the trial is excluded from the success rate (``attempts`` stays 0) and
  counted, as the paper excludes its grounding failures.
- **no grasp in the mask**: with the default fallback ``none`` the trial fails as ``no_grasp_in_mask``;
  with ``unfiltered`` the policy's whole set is executed and the row says so.
- **physics** (the executor): lifted and held through the hold, or the failure reason.
- **wrong object**: a success that lifted another object than the prompt's.
- **wrong part** (part prompts): the named object was held, but not both fingers touched the named
  part: for each finger, at least ``PART_FORCE_SHARE_MIN`` of its normal force on the object must act on
  convex pieces labelled with the part (``World`` reports the piece of each contact:
  ``sim.backend.contact_pieces``), read at the end of the hold, before the object is removed.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from grasp_bench.envs.clutter_clear import ClutterClearEnv, PolicyFailure
from grasp_bench.envs.episode import EndReason, EpisodeCounts, EpisodeStatus
from grasp_bench.errors import ConfigError, GraspBenchError
from grasp_bench.observation import Observation
from grasp_bench.outcome import AttemptResult, Outcome

__all__ = ["GroundedGraspEnv", "GROUNDING_PRECISION_MIN", "PART_FORCE_SHARE_MIN", "grounder_seed"]

GROUNDING_PRECISION_MIN = 0.5
"""Share of a mask's pixels that must lie on the prompt's true object or part for the grounding to count
as right; the benchmark's stand-in for the person who, in the paper, judged each grounding."""
PART_FORCE_SHARE_MIN = 0.5
"""Share of each finger's normal force on the object that must act on the named part."""
_GROUNDER_KEY = 0x6_0D_E5  # "grounds": the grounder's stream of SeedSequence([reset seed, key])


def grounder_seed(reset_seed: int, scene: int) -> int:
    """The seed a grounded episode gives its grounder: ``SeedSequence([reset_seed, scene, 0x60DE5])``'s
    first word (the scene too: a fixed suite's reset seed is the evaluation seed, the same in every scene)."""
    return int(np.random.SeedSequence([int(reset_seed), int(scene), _GROUNDER_KEY]).generate_state(1)[0])


def _checked_timeout(value) -> float | None:
    """``grounder_timeout_s`` as a float > 0 (or None); ConfigError naming the flag otherwise."""
    if value is None:
        return None
    try:
        seconds = float(value)
    except (TypeError, ValueError):
        seconds = float("nan")
    if isinstance(value, bool) or not np.isfinite(seconds) or seconds <= 0:
        raise ConfigError(f"grounder_timeout_s (--grounder-timeout) must be a number of seconds > 0, or None for "
                          f"no limit; got {value!r}")
    return seconds


def _grounder_error(exc: Exception, during: str = "") -> str:
    """A row's words (at most 500 characters) for what a grounder call raised: a timeout (its message
    names the call, the limit and the flag), else the grounder's own error type (also from a worker)
    and message; ``during`` names a call other than ``ground``."""
    from grasp_bench.grounding.worker import GrounderTimeout
    from grasp_bench.protocol.worker import WorkerFault

    if isinstance(exc, GrounderTimeout):
        return f"the grounder timed out: {exc}"[:500]
    name = exc.type_name if isinstance(exc, WorkerFault) else type(exc).__name__
    return f"the grounder raised {name}{during}: {exc}"[:500]


class GroundedGraspEnv(ClutterClearEnv):
    """``ClutterClearEnv`` for one prompt per episode; see the module docstring for the judging.

    Keyword arguments besides ``ClutterClearEnv``'s (whose ``suite`` must be a grounding suite):
      grounder: registered grounder name (``grasp_bench.grounders``; default "oracle").
      grounder_options: its constructor options (JSON-able).
      fallback: what runs when no grasp is in the mask, one of ``grounding.mask_filter.FALLBACKS``.
      grounder_timeout_s: seconds (> 0) one grounder call may take (its build: at least 10 min); the
        grounder then runs in its own process (``grounding.worker``), and a call past the limit is a
        grounding failure. None (default): the grounder runs in this process, unlimited (docs/grounding.md).
    Info: ``ClutterClearEnv``'s, plus ``prompt`` (reset and step), ``grounder``; the step's ``attempt``
    carries ``grounding`` (the target, the mask's pixels and precision, why it failed), ``mask_filter``
    (grasps proposed and in the mask, the fallback used) and, for part prompts, ``part_contacts``.
    """

    def __init__(self, suite: str = "object-grounding", grounder: str = "oracle", grounder_options: dict | None = None,
                 fallback: str = "none", grounder_timeout_s: float | None = None, **kwargs):
        from grasp_bench.grounding.mask_filter import FALLBACKS
        from grasp_bench.grounding.registry import make_grounder
        from grasp_bench.grounding.worker import GrounderSpec, GrounderWorker
        from grasp_bench.scene.grounding_suites import GROUNDED_SUITES, grounding_kind
        from grasp_bench.sensors.raycast import RaycastRenderer

        config = kwargs.get("config") or {}
        chosen = suite if suite is not None else (config.get("scene", {}) if isinstance(config, dict) else {}).get("suite")
        if chosen not in GROUNDED_SUITES:
            raise ConfigError(f"GroundedGraspEnv needs a grounding suite ({', '.join(GROUNDED_SUITES)}), got {chosen!r}")
        if fallback not in FALLBACKS:
            raise ConfigError(f"fallback must be one of {', '.join(FALLBACKS)}, got {fallback!r}")
        self.grounder_timeout_s = _checked_timeout(grounder_timeout_s)
        super().__init__(suite=chosen, **kwargs)
        self.kind = grounding_kind(chosen)
        if self.grounder_timeout_s is None:
            self.grounder = make_grounder(grounder, grounder_options)
        else:  # in its own process, where a hung call can be stopped (1-2 s to start; docs/grounding.md)
            self.grounder = GrounderWorker(GrounderSpec(grounder, dict(grounder_options or {})),
                                           self.grounder_timeout_s, name=grounder)
        self.grounder_name = grounder
        self.fallback = fallback
        self._piece_renderer = RaycastRenderer()
        self._pieces: dict = {}  # collision mesh path -> ConvexPieces
        self._piece_segmentation: np.ndarray | None = None
        self._prompt = None
        self._scene_index = 0
        self._reset_failure: str | None = None  # why the grounder's reset failed this episode, if it did
        self._resetting = False  # ClutterClearEnv.reset calls close() to drop the world: keep the grounder

    # -- episode set-up ----------------------------------------------------------------------------
    def _scene_spec_for(self, seed: int, options: dict):
        from grasp_bench.scene.grounding_suites import prompt_for
        from grasp_bench.seeding import suite_scene

        spec, seed_for_policy = super()._scene_spec_for(seed, options)
        scene = int(options.get("scene", suite_scene(seed, len(self._suite.scenes))))
        self._prompt = prompt_for(self.config.scene.suite, scene)
        self._scene_index = scene
        return spec, seed_for_policy

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        self._resetting = True
        try:
            obs, info = super().reset(seed=seed, options=options)
        finally:
            self._resetting = False
        self._reset_failure = None
        try:
            self.grounder.reset(grounder_seed(self._episode_seed, self._scene_index))
        except Exception as exc:  # a grounder that cannot start this trial fails it at grounding, never the run
            self._reset_failure = _grounder_error(exc, during=" in reset(seed)")
        return obs, {**info, "prompt": self._prompt.to_dict(), "grounder": self.grounder_name}

    def _capture(self) -> None:
        super()._capture()
        self._piece_segmentation = self._render_pieces()

    def _convex_pieces(self, spec):
        from grasp_bench.scene.pieces import load_convex_pieces

        if spec.collision_mesh not in self._pieces:
            self._pieces[spec.collision_mesh] = load_convex_pieces(spec.collision_mesh)
        return self._pieces[spec.collision_mesh]

    def _render_pieces(self) -> np.ndarray:
        """H x W int32: which convex piece of the object each pixel sees (-1: the table or nothing),
        from a noise-free render of the collision pieces in the policy camera's pixels."""
        from grasp_bench.sensors.raycast import MeshInstance

        instances, owner = [], [-1]  # segment 0: the table
        table, *objects = self._world.mesh_instances()
        instances.append(table)
        for inst in objects:
            index = inst.segment_id - 1
            for piece, (vertices, triangles) in enumerate(self._convex_pieces(self._world.object_spec(index)).meshes):
                owner.append(piece)
                instances.append(MeshInstance(vertices, triangles, inst.T_world_body, len(owner) - 1))
        frame = self._piece_renderer.render(instances, self.camera.intrinsics, self.camera.T_world_camera,
                                            self.config.sensor.noise_params.max_range_m, shade=False)
        lut = np.asarray(owner + [-1], dtype=np.int32)  # the background (-1) reads the last entry
        return lut[frame.segmentation]

    def privileged_state(self) -> dict:
        """``ClutterClearEnv``'s ground truth plus ``piece_segmentation`` (H x W, the convex piece of the
        object each pixel sees, -1 none) and ``object_parts`` (index -> part name per piece, empty for
        objects without parts): what the oracle grounder reads."""
        state = super().privileged_state()
        w = self._world
        state["piece_segmentation"] = self._piece_segmentation.copy()
        state["object_parts"] = {i: list(w.object_spec(i).parts) for i in w.object_indices}
        return state

    # -- the trial ---------------------------------------------------------------------------------
    def _ground(self, truth: dict):
        """(mask or None, the row's grounding facts, target) for this frame."""
        from grasp_bench.grounding.base import check_mask
        from grasp_bench.grounding.prompt import resolve_target

        target = resolve_target(self._prompt, truth)
        facts: dict = {"grounder": self.grounder_name, "target": target.to_dict()}
        if target.object_index is None or not target.mask.any():
            return None, {**facts, "failure": f"the prompt's target is not visible ({target.detail})"}, target
        if self._reset_failure is not None:
            return None, {**facts, "failure": self._reset_failure}, target
        frame = self._frame
        observation = Observation(depth=frame.depth, rgb=frame.rgb, intrinsics=frame.intrinsics,
                                  T_world_camera=frame.T_world_camera, workspace=self._scene_spec.workspace,
                                  privileged=truth if self.grounder.requires_privileged else {})
        try:
            answer = self.grounder.ground(self._prompt, observation)
        except Exception as exc:  # a faulty (or, in a worker, hung) grounder fails its trial, never the run
            return None, {**facts, "failure": _grounder_error(exc)}, target
        mask, why = check_mask(answer, frame.depth.shape)
        if mask is None:
            return None, {**facts, "failure": why}, target
        precision = float(np.count_nonzero(mask & target.mask)) / float(np.count_nonzero(mask))
        facts.update(mask_pixels=int(mask.sum()), precision=round(precision, 4), detail=answer.detail)
        if precision < GROUNDING_PRECISION_MIN:
            return None, {**facts, "failure": f"the mask is not the prompt's target ({precision:.0%} of it on the "
                                              f"target, below {GROUNDING_PRECISION_MIN:.0%})"}, target
        return mask, facts, target

    def _attempt(self, action) -> AttemptResult:
        from grasp_bench.envs.action_space import as_grasp_set
        from grasp_bench.grounding.mask_filter import filter_grasps
        from grasp_bench.seeding import executor_seed

        if isinstance(action, PolicyFailure):
            return super()._attempt(action)
        try:
            grasps = as_grasp_set(action)
        except (GraspBenchError, ValueError, TypeError) as exc:
            return AttemptResult(Outcome.POLICY_ERROR, detail=f"invalid action: {exc}", record={"failed_phase": "plan"})
        mask, grounding, target = self._ground(self.privileged_state())
        if mask is None:
            return AttemptResult(Outcome.GROUNDING_FAILED, detail=grounding["failure"],
                                 record={"failed_phase": "grounding", "grounding": grounding})
        filtered = filter_grasps(grasps, mask, self._frame.intrinsics.K)
        facts = {**filtered.to_dict(), "fallback": None}
        chosen, indices = filtered.kept, filtered.indices
        if len(chosen) == 0:
            if self.fallback == "none":
                return AttemptResult(Outcome.NO_GRASP_IN_MASK, n_proposed=len(grasps),
                                     detail=f"none of the {len(grasps)} proposed grasps has its centre in the mask",
                                     record={"failed_phase": "mask_filter", "grounding": grounding, "mask_filter": facts})
            chosen, indices, facts["fallback"] = grasps, np.arange(len(grasps)), "unfiltered"
        seed = executor_seed(self._episode_seed, self._counts.attempts)
        result = self._executor.execute(chosen, self._frame.T_world_camera, seed=seed)
        if result.grasp_rank is not None:  # the rank in the policy's own set, as in ClutterClear rows
            result = replace(result, grasp_rank=int(indices[result.grasp_rank]))
        result = replace(result, n_proposed=len(grasps),
                         record={**result.record, "grounding": grounding, "mask_filter": facts})
        return self._judge(result, target)

    def _judge(self, result: AttemptResult, target) -> AttemptResult:
        """A physical success re-judged against the prompt: wrong object, or (part prompts) wrong part."""
        if not result.outcome.is_success:
            return result
        if result.object_index != target.object_index:
            return replace(result, outcome=Outcome.WRONG_OBJECT,
                           detail=f"lifted {result.object_name}, not the prompt's {self._prompt.object}")
        if self.kind != "part":
            return result
        from grasp_bench.sim.backend import contact_pieces

        labels = self._world.object_spec(result.object_index).parts
        contacts = contact_pieces(self._robot, result.object_index)
        shares = {}
        for side, link in zip(("left", "right"), self._robot.finger_link_ids):
            forces = [(force, labels[piece]) for lk, force, piece in contacts if lk == link]
            total = sum(f for f, _ in forces)
            on_part = sum(f for f, part in forces if part in target.parts)
            shares[side] = {"force_n": round(total, 4), "on_part_share": round(on_part / total, 4) if total > 0 else 0.0,
                            "parts": sorted({part for f, part in forces if f > 0})}
        record = {**result.record, "part_contacts": shares}
        if all(s["on_part_share"] >= PART_FORCE_SHARE_MIN for s in shares.values()):
            return replace(result, record=record)
        touched = ", ".join(f"{side} finger on {'/'.join(s['parts']) or 'nothing'}" for side, s in shares.items())
        return replace(result, outcome=Outcome.WRONG_PART, record=record,
                       detail=f"held the {self._prompt.object} but not by its {'/'.join(target.parts)} ({touched})")

    def evaluate(self, result: AttemptResult) -> tuple[EpisodeCounts, EpisodeStatus]:
        """The tallies after the trial's one grasp (a grounding failure adds no attempt: it is excluded)
        and the end of the episode (``terminated``, ``trial_done``). Changes nothing."""
        if result.outcome is Outcome.GROUNDING_FAILED:
            counts = replace(self._counts, objects_remaining=len(self._world.object_indices))
        else:
            counts = self._counts.after_attempt(result.outcome.is_success, self._size_class(result.object_name),
                                                len(self._world.object_indices))
        return counts, EpisodeStatus(True, False, EndReason.TRIAL_DONE)

    def close(self) -> None:
        """Drop the world and, unless called by ``reset`` (which drops only the world), stop the
        grounder's process (a ``GrounderWorker``'s; idempotent)."""
        close_grounder = getattr(getattr(self, "grounder", None), "close", None)
        if close_grounder is not None and not getattr(self, "_resetting", False):
            close_grounder()
        super().close()

    def step(self, action):
        obs, reward, terminated, truncated, info = super().step(action)
        grounding_failed = info["attempt"]["outcome"] == Outcome.GROUNDING_FAILED.value
        # The row's attempt index: 0 for the trial's grasp, also when grounding failure left attempts at 0.
        return obs, reward, terminated, truncated, {**info, "prompt": self._prompt.to_dict(),
                                                   "grounder": self.grounder_name, "attempt_index": 0,
                                                   "grounding_failed": grounding_failed}
