"""`ClutterClear-*-v0`: clear a cluttered table, one executed grasp per step.

An episode is one scene: reset drops the objects (seeded) and returns the first camera frame; each
step executes one grasp with the FR3 and returns the next frame. The env owns the episode: ``evaluate``
judges each attempt against the rules in ``envs/episode.py`` (terminated when the table is clear,
truncated after two consecutive failures, the FineGrasp protocol, or at the attempt cap), ``step``
removes what left the table, and ``info`` carries every per-attempt fact a result row needs.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Any

import gymnasium as gym
import numpy as np

from grasp_bench.envs.action_space import GraspRows, as_grasp_set
from grasp_bench.envs.episode import EpisodeCounts, EpisodeStatus, default_attempt_cap, episode_status
from grasp_bench.errors import ConfigError, GraspBenchError
from grasp_bench.grasp import GraspSet
from grasp_bench.observation import Observation
from grasp_bench.outcome import AttemptResult, Outcome
from grasp_bench.seeding import executor_seed, pile_episode, policy_seed, sensor_rng, suite_scene
from grasp_bench.sensors.noise import BACKEND_TIERS
from grasp_bench.workspace import ARRAY_SIZE as WORKSPACE_ARRAY_SIZE

@dataclass(frozen=True)
class PolicyFailure:
    """An action that records a failed attempt without moving the robot: what the runner sends when a
    policy raised or ran past its time limit, so the failure is counted with its reason and the episode
    goes on."""

    reason: str
    outcome: Outcome = Outcome.POLICY_ERROR
    """POLICY_ERROR, or POLICY_TIMEOUT for a call stopped at the plan time limit."""


class ClutterClearEnv(gym.Env):
    """A table of small objects, an FR3 with a Franka Hand, and a D435-like camera.

    Keyword arguments (all recorded in the env spec, all JSON-able):
      config: the settings tree (``grasp_bench.config.BenchConfig`` or its ``to_dict()``, partial
        trees allowed: missing fields keep their defaults).
      suite, object_set, pile_size, backend, noise, camera, executor_mode, max_attempts, grip_force_n:
        shorthands of the tree's most used fields (``grasp_bench.config.SHORTHANDS``; None: the
        tree's value). ``suite`` is "delicate" (5 fixed scenes; pick with ``reset(options={"scene":
        k})``) or "pile" (random piles of ``pile_size`` objects of ``object_set``).
      privileged: put ground truth in ``info["privileged"]`` after every reset and step (oracles only).
    Observation: {"depth": H x W float32 m, "rgb": H x W x 3 uint8, "K": 3 x 3, "T_world_camera": 4 x 4,
      "workspace": the scene's ``Workspace.as_array()``, 6 float64, read back by ``Observation.from_gym``}.
    Action: ``GraspRows`` (``envs/action_space.py``): an N x 17 float64 array of GraspNet-1B rows in the
      camera frame, any N >= 0, best first; a GraspSet is accepted too. ``action_space.sample()`` draws
      a few valid grasps over the workspace; ``action_space.contains`` is the env's own validity check,
      and an action outside it is recorded as a ``policy_error`` attempt, not raised. A custom space
      rather than a masked fixed-size Box, so that a policy's rows are an action as they are and
      samples are valid rotations; vector envs batch it as a Tuple (docs/gym_api.md).
    Privileged ground truth (segmentation, object poses and meshes) is kept out of the observation;
    oracle policies get it through one explicit channel, ``privileged=True`` (see ``privileged_state``).
    Info (reset and step): the tallies of ``EpisodeCounts`` (attempts, successes, objects and size
    classes present / removed) and ``end_reason`` (None while the episode goes on); reset adds the
    scene spec, the objects rejected at the drop and ``policy_seed``, the seed to pass to ``policy.reset``
    to reproduce the runner's episode (``grasp_bench.seeding.policy_seed``; docs/seeds.md); step adds
    ``attempt`` (the AttemptResult) and the
    ``size_class`` of the object it concerned.
    Episode end: ``terminated`` when the table is clear, ``truncated`` at two failures in a row or the
      attempt cap (the registered ``max_episode_steps`` is the default cap of the largest table).
      The observation of the step that ends an episode is the last frame again (no frame is rendered
      after the last attempt: nothing would plan on it);
      ``step()`` before ``reset()``, after the episode ended or after a ``reset()`` that raised raises
      ``gymnasium.error.ResetNeeded``. Bad constructor arguments raise ``ConfigError`` (or the
      object-set / scene error naming the problem) at construction, not at the first reset.
    """

    # rgb_array: the viewer camera's frame of the scene now (robot included); rgb_array_list: also the
    # frames through every attempt since the last render() (grasp_bench.recording.viewer).
    metadata = {"render_modes": ["rgb_array", "rgb_array_list"], "render_fps": 2}
    VIEWER_FPS = 15
    """Frames per simulated second that rgb_array_list keeps during an attempt."""

    def __init__(
        self,
        config: dict | None = None,
        suite: str | None = None,
        object_set: str | None = None,
        pile_size: int | None = None,
        backend: str | None = None,
        noise: str | None = None,
        camera: str | None = None,
        executor_mode: str | None = None,
        max_attempts: int | None = None,
        grip_force_n: float | None = None,
        privileged: bool = False,
        render_mode: str | None = None,
    ):
        from grasp_bench.config import resolve
        from grasp_bench.robot.description import load_fr3
        from grasp_bench.scene.suites import get_suite
        from grasp_bench.sensors.camera import D435Camera
        from grasp_bench.sensors.intrinsics import sensor_model_preset

        self.config = resolve(config, suite=suite, object_set=object_set, pile_size=pile_size, backend=backend,
                              noise=noise, camera=camera, executor_mode=executor_mode, max_attempts=max_attempts,
                              grip_force_n=grip_force_n)
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ConfigError(f"render_mode must be None or one of {self.metadata['render_modes']}")
        scene = self.config.scene
        self._suite = get_suite(scene.suite) if scene.suite != "pile" else None
        self.render_mode = render_mode
        if not isinstance(privileged, bool):
            raise ConfigError(f"privileged must be True or False, got {privileged!r}")
        self.privileged = privileged
        self.robot_description = load_fr3()
        sensor_config = self.config.sensor
        sensor = sensor_model_preset(sensor_config.camera)
        backend_tier = sensor_config.noise in BACKEND_TIERS
        # A backend's own sensor (sapien_stereo) gives the depth; the ray caster still gives RGB and
        # segmentation, so it renders those with the ideal tier and the depth is replaced in _capture.
        self.camera = D435Camera(sensor_model=sensor, mount=sensor_config.mount,
                                 noise_tier="ideal" if backend_tier else sensor_config.noise,
                                 noise_params=sensor_config.noise_params)
        self._backend_sensor = None
        if backend_tier:
            from grasp_bench.sim.sapien_stereo import require_render_device

            require_render_device()  # here, so a machine without a GPU is told before any episode runs
        h, w = sensor.intrinsics.height, sensor.intrinsics.width
        self.observation_space = gym.spaces.Dict(
            {
                "depth": gym.spaces.Box(0.0, sensor_config.noise_params.max_range_m, (h, w), np.float32),
                "rgb": gym.spaces.Box(0, 255, (h, w, 3), np.uint8),
                "K": gym.spaces.Box(0.0, 1e4, (3, 3), np.float64),
                "T_world_camera": gym.spaces.Box(-10.0, 10.0, (4, 4), np.float64),
                # float64, so the scene's Workspace comes back exactly (Observation.from_gym).
                "workspace": gym.spaces.Box(-10.0, 10.0, (WORKSPACE_ARRAY_SIZE,), np.float64),
            }
        )
        self.action_space = GraspRows(self.camera.T_world_camera)
        self._world = None
        self._robot = None
        self._executor = None
        self._kinematics = None
        self._frame = None
        self._observers: list = []
        """Callables run with the phase name after every physics step of an attempt (``add_observer``)."""
        self._viewer = None  # the render() camera, built at the first render
        self._viewer_frames: list[np.ndarray] = []
        self._viewer_steps = 0
        if render_mode == "rgb_array_list":
            self._observers.append(self._keep_viewer_frame)
        self._counts = EpisodeCounts()
        self._scene_spec = None
        self._object_set = None
        self._sensor_rng: np.random.Generator | None = None
        self._episode_over = True
        """True before the first reset, after a terminated/truncated step and after a reset that raised."""
        if scene.suite == "pile":
            from grasp_bench.scene.clutter import random_pile_spec

            random_pile_spec(scene.object_set, scene.pile_size, 0)  # an unknown set or a bad size fails here

    # -- episode set-up ----------------------------------------------------------------------------
    def _scene_spec_for(self, seed: int, options: dict) -> tuple[Any, int]:
        """The episode's SceneSpec and the seed its policy gets (``grasp_bench.seeding``)."""
        from grasp_bench.scene.clutter import random_pile_spec

        known = {"scene", "pile_size"}
        unknown = set(options) - known
        if unknown:
            raise ConfigError(f"unknown reset options {sorted(unknown)}; known: {sorted(known)}")
        for key in known & set(options):
            if isinstance(options[key], bool) or not isinstance(options[key], (int, np.integer)):
                raise ConfigError(f"reset option {key!r} takes an int, got {options[key]!r}")
        if self._suite is not None:
            scene = int(options.get("scene", suite_scene(seed, len(self._suite.scenes))))
            return self._suite.scene_spec(scene, seed), policy_seed(scene, seed)
        size = int(options.get("pile_size", self.config.scene.pile_size))
        return random_pile_spec(self.config.scene.object_set, size, seed), policy_seed(*pile_episode(seed))

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        self._episode_over = True  # until this reset has succeeded
        super().reset(seed=seed)
        from grasp_bench.robot.executor import GraspExecutor
        from grasp_bench.robot.kinematics import FR3Kinematics
        from grasp_bench.scene.cache import settled_scene
        from grasp_bench.scene.object_set import load_object_set
        from grasp_bench.sim.backend import make_robot, make_world, populate

        episode_seed = int(seed) if seed is not None else int(self.np_random.integers(2**31 - 1))
        spec, episode_policy_seed = self._scene_spec_for(episode_seed, dict(options or {}))
        object_set = load_object_set(spec.object_set)
        settled = settled_scene(spec, physics=self.config.physics, object_set=object_set)  # cached on disk
        self.close()
        self._world = make_world(self.config.physics)
        populate(self._world, settled, object_set)
        self._robot = make_robot(self._world, self.robot_description, self.config.executor.mode)
        if self.config.executor.mode == "arm" and self._kinematics is None:
            self._kinematics = FR3Kinematics(self.robot_description)
        self._executor = GraspExecutor(self._world, self._robot, self.config.executor, self._kinematics)
        self._executor.observer = self._notify if self._observers else None  # None: recording costs nothing
        self._viewer_frames, self._viewer_steps = [], 0
        self._scene_spec = spec
        self._object_set = object_set
        # One generator per consumer, derived from the episode seed (the policy's seed goes in info).
        self._sensor_rng = sensor_rng(episode_seed)
        self._episode_seed = episode_seed
        self._counts = EpisodeCounts.start([object_set.get(name).size_class for name in settled.object_names])
        self._capture()
        self._episode_over = False
        info = {"scene": spec.to_dict(), "rejected_objects": list(settled.rejected), **self._counts.to_dict(),
                "end_reason": None, "policy_seed": episode_policy_seed}
        return self._observation(), self._with_privileged(info)

    # -- helpers -----------------------------------------------------------------------------------
    def _capture(self) -> None:
        instances = self._world.mesh_instances()
        frame = self.camera.capture(instances, self._sensor_rng)
        if self.config.sensor.noise in BACKEND_TIERS:
            frame = replace(frame, depth=self._backend_depth(instances))
        self._frame = frame

    def _backend_depth(self, instances) -> np.ndarray:
        """Depth (H x W metres, 0 = no return) of SAPIEN's active-stereo sensor at the camera's pose,
        drawing the world's posed meshes; built on first use, its IR noise seeded from the sensor stream."""
        from grasp_bench.sim.sapien_stereo import SapienStereoCamera, stereo_settings

        if self._backend_sensor is None:
            settings = stereo_settings(self.camera.sensor_model, self.config.sensor.noise_params,
                                       ir_noise_seed=int(self._sensor_rng.integers(2**31)))
            self._backend_sensor = SapienStereoCamera(settings, self.camera.T_world_camera)
        return self._backend_sensor.capture(instances)

    def _observation(self) -> dict:
        # Fresh arrays on every call: a step that clears the table shows the last frame again, and
        # Gymnasium asks that no two returns share an object (callers keep what they are given).
        f = self._frame
        return Observation(depth=f.depth, rgb=f.rgb, intrinsics=f.intrinsics, T_world_camera=f.T_world_camera,
                           workspace=self._scene_spec.workspace).to_gym()

    def _with_privileged(self, info: dict) -> dict:
        return {**info, "privileged": self.privileged_state()} if self.privileged else info

    def privileged_state(self) -> dict:
        """Ground truth for oracles: segmentation (H x W, 0 table, i + 1 object i, -1 none), object
        names, world poses and visual mesh paths, keyed by scene index."""
        w = self._world
        return {
            "segmentation": self._frame.segmentation.copy(),
            "object_names": {i: w.object_spec(i).name for i in w.object_indices},
            "object_poses": w.object_poses(),
            "object_meshes": {i: str(w.object_spec(i).visual_mesh) for i in w.object_indices},
        }

    @property
    def scene_spec(self):
        return self._scene_spec

    @property
    def counts(self) -> EpisodeCounts:
        return self._counts

    def _cap(self) -> int:
        if self.config.protocol.max_attempts is not None:
            return self.config.protocol.max_attempts
        return default_attempt_cap(self._counts.objects_initial)

    def _size_class(self, object_name: str | None) -> str | None:
        return None if object_name is None else self._object_set.get(object_name).size_class

    # -- the step ----------------------------------------------------------------------------------
    def evaluate(self, result: AttemptResult) -> tuple[EpisodeCounts, EpisodeStatus]:
        """Judge an executed attempt (its lifted objects already removed) against the episode rules:
        the tallies after it and whether the episode terminates or is truncated, and why.

        The one place the success contract and the stop rules are applied; it changes nothing."""
        counts = self._counts.after_attempt(
            result.outcome.is_success, self._size_class(result.object_name), len(self._world.object_indices)
        )
        return counts, episode_status(counts, self._cap())

    def step(self, action):
        if self._episode_over or self._world is None:
            raise gym.error.ResetNeeded(
                "step() needs a running episode: call reset() first (before the first step, after "
                "terminated or truncated, and after a reset() that raised)")
        result = self._attempt(action)
        # What left the table leaves the scene (a protocol decision), before the robot retreats and
        # the rest settles: the same order of simulator calls as ever, so episodes stay bit-identical.
        for index in result.removed:
            self._world.remove_object(index)
        self._executor.retreat()
        self._counts, status = self.evaluate(result)
        self._episode_over = status.terminated or status.truncated
        if not self._episode_over:  # a frame after the last attempt would never be seen: not rendered
            self._capture()
        info = {
            "attempt": result.to_dict(),
            "size_class": self._size_class(result.object_name),
            **self._counts.to_dict(),
            "end_reason": None if status.end_reason is None else status.end_reason.value,
        }
        reward = float(result.outcome.is_success)
        return self._observation(), reward, status.terminated, status.truncated, self._with_privileged(info)

    def _attempt(self, action) -> AttemptResult:
        if isinstance(action, PolicyFailure):
            return AttemptResult(action.outcome, detail=action.reason, record={"failed_phase": "plan"})
        try:
            grasps = as_grasp_set(action)
        except (GraspBenchError, ValueError, TypeError) as exc:
            return AttemptResult(Outcome.POLICY_ERROR, detail=f"invalid action: {exc}", record={"failed_phase": "plan"})
        seed = executor_seed(self._episode_seed, self._counts.attempts)
        return self._executor.execute(grasps, self._frame.T_world_camera, seed=seed)

    # -- watching (recordings, render) ------------------------------------------------------------
    def add_observer(self, observer) -> None:
        """Call ``observer(phase)`` after every physics step of each attempt (phase: "pregrasp",
        "approach", "close", "lift", "hold"). For recordings: an observer may read ``sim_state()`` but
        must change nothing, so a watched episode gives the same rows as one that is not."""
        self._observers.append(observer)
        if self._executor is not None:
            self._executor.observer = self._notify

    def remove_observer(self, observer) -> None:
        """Stop calling an observer added by ``add_observer``."""
        self._observers.remove(observer)
        if self._executor is not None and not self._observers:
            self._executor.observer = None

    def _notify(self, phase: str) -> None:
        for observer in self._observers:
            observer(phase)

    def sim_state(self):
        """The simulated scene now (``grasp_bench.recording.sim_state.SimState``: object and robot link
        poses, finger contacts), world frame; read-only. None before the first reset."""
        from grasp_bench.recording.sim_state import read_sim_state

        return None if self._world is None else read_sim_state(self._world, self._robot)

    def scene_meshes(self) -> list:
        """The table (segment 0) and each object (segment index + 1) as ``MeshInstance`` values at their
        world poses now; empty before the first reset."""
        return [] if self._world is None else self._world.mesh_instances()

    def _viewer_frame(self) -> np.ndarray:
        if self._viewer is None:
            from grasp_bench.recording.viewer import ViewerCamera

            self._viewer = ViewerCamera.for_robot(self.robot_description)
        return self._viewer.render(self.scene_meshes(), self.sim_state())

    def _keep_viewer_frame(self, phase: str) -> None:
        self._viewer_steps += 1
        every = max(1, round(1.0 / (self.VIEWER_FPS * self.config.physics.time_step_s)))
        if self._viewer_steps % every == 0:
            self._viewer_frames.append(self._viewer_frame())

    def render(self):
        """``rgb_array``: H x W x 3 uint8 from a viewer camera beside the table that shows the robot (the
        policy's camera is unchanged), rendered now, so the frame after the last attempt is fresh.
        ``rgb_array_list``: the frames kept through the attempts since the last call (``VIEWER_FPS``
        per simulated second), then the one of now. None without a render mode or a scene."""
        if self.render_mode is None or self._world is None:
            return None
        frame = self._viewer_frame()
        if self.render_mode == "rgb_array":
            return frame
        frames, self._viewer_frames = [*self._viewer_frames, frame], []
        return frames

    def close(self) -> None:
        if self._world is not None:
            self._world.close()
            self._world = None


def scene_observation(scene: int = 0, seed: int = 0, privileged: bool = False, **env_kwargs) -> Observation:
    """The first camera frame of delicate scene ``scene`` under evaluation seed ``seed``, exactly as an
    evaluation would see it (same env, same seeds): for trying a policy on one frame."""
    env = ClutterClearEnv(suite="delicate", privileged=privileged, **env_kwargs)
    try:
        obs, info = env.reset(seed=seed, options={"scene": scene})
        return Observation.from_gym(obs, info.get("privileged"))
    finally:
        env.close()
