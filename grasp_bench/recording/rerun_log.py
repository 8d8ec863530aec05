"""``--record rerun``: one ``.rrd`` file per episode, opened with ``rerun FILE.rrd``.

Per attempt (timeline ``attempt``): the policy's depth and RGB under the camera's pinhole, the point
cloud in the world frame, the examined proposals as gripper wireframes coloured by score (red low,
green high), the executed grasp (white) and the outcome as a text log. Through the attempt (timeline
``sim_time``, seconds of simulated time, every ``every_steps`` physics steps): each robot link's and
each object's pose, the phase, and the normal force on each finger. Meshes are logged once, static,
under the entities whose transforms move. Entity paths and timelines are fixed, and the recording id
is the episode's name, so two recordings of one seed differ only in rerun's own wall-clock
``log_time``. Needs the ``viz`` extra (rerun-sdk 0.41). One RecordingStream per episode, no global
recording (rerun's sinks docs: each process or worker holds its own stream).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from grasp_bench.errors import ConfigError
from grasp_bench.grasp import GraspSet
from grasp_bench.pointcloud import FRANKA_HAND, depth_to_points, transform_points
from grasp_bench.recording.attempt_record import decode_proposals

__all__ = ["RerunRecorder", "gripper_wireframes", "score_colours"]

_STEM_M = 0.04
"""Length of the line drawn behind the palm along the approach axis (only a visual cue of direction)."""
_POINT_STRIDE = 3
"""Every 3rd pixel in each direction goes into the logged cloud (~45k points of 848 x 480)."""


def gripper_wireframes(grasps: GraspSet, finger_length_m: float = FRANKA_HAND.finger_length_m) -> np.ndarray:
    """N x 6 x 3 line strips (the frame of ``grasps``): stem, palm, two fingers ending at the fingertips.

    GraspNet gripper frame: x approach, y closing; the fingertips lie ``depth`` past the grasp point
    along x, at +-width / 2 along y."""
    n = len(grasps)
    w, d = grasps.widths / 2, grasps.depths
    back = d - finger_length_m
    local = np.zeros((n, 6, 3))
    local[:, 0, 0] = back - _STEM_M                    # stem end
    local[:, 1, 0] = back                              # palm centre
    local[:, 2, 0], local[:, 2, 1] = back, -w          # palm, one side
    local[:, 3, 0], local[:, 3, 1] = d, -w             # that fingertip
    local[:, 4, 0], local[:, 4, 1] = back, w           # palm, other side (the strip runs back over the palm)
    local[:, 5, 0], local[:, 5, 1] = d, w              # other fingertip
    return np.einsum("nij,nkj->nki", grasps.rotations, local) + grasps.translations[:, None, :]


def score_colours(scores: np.ndarray) -> np.ndarray:
    """N x 3 uint8 from red (lowest score of the set) through yellow to green (highest)."""
    scores = np.asarray(scores, dtype=float)
    span = float(scores.max() - scores.min()) if scores.size else 0.0
    s = (scores - scores.min()) / span if span > 0 else np.ones_like(scores)
    red = np.clip(2.0 * (1.0 - s), 0.0, 1.0)
    green = np.clip(2.0 * s, 0.0, 1.0)
    return (np.stack([red, green, np.zeros_like(s)], axis=1) * 255).astype(np.uint8)


def _strips(wire: np.ndarray) -> list[np.ndarray]:
    """Each gripper as two strips: stem -> palm centre, and fingertip -> palm -> palm -> fingertip."""
    out = []
    for g in wire:
        out += [g[[0, 1]], g[[3, 2, 4, 5]]]
    return out


class RerunRecorder:
    """Writes ``<folder>/<episode>.rrd`` for every recorded episode."""

    render_mode = None

    def __init__(self, folder: Path, every_steps: int = 8):
        try:
            import rerun  # noqa: F401
        except ImportError as exc:
            raise ConfigError("--record rerun needs rerun-sdk: pip install 'grasp-bench[viz]'") from exc
        self.folder = Path(folder)
        self.every_steps = int(every_steps)
        """Physics steps between two logged poses (8 at 240 Hz: 30 poses per simulated second)."""
        self.paths: list[Path] = []
        self._stream = None
        self._env = None
        self._attempt = 0
        self._steps = 0
        self._phase = None

    # -- episode -----------------------------------------------------------------------------------
    def start_episode(self, env, name: str, info: dict) -> None:
        """Open the episode's ``.rrd`` and log the static scene: table, object and robot meshes."""
        import rerun as rr

        from grasp_bench.recording.robot_visuals import robot_visuals

        self.folder.mkdir(parents=True, exist_ok=True)
        path = self.folder / f"{name}.rrd"
        stream = rr.RecordingStream("grasp_bench", recording_id=name)
        stream.save(path)  # the file sink first: rerun's docs ask for it before any data is logged
        self._stream, self._env = stream, env.unwrapped
        self._attempt, self._steps, self._phase = 0, 0, None
        self.paths.append(path)
        stream.log("world", rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
        stream.log("log/scene", rr.TextLog(f"{name}: scene {info['scene']['name']}, "
                                           f"{info['objects_initial']} objects"), static=True)
        self._log_meshes()
        for k, visual in enumerate(robot_visuals(self._env.robot_description.urdf_path)):
            stream.log(f"world/robot/{visual.link}/visual_{k}",
                       rr.Mesh3D(vertex_positions=visual.vertices, triangle_indices=visual.triangles,
                                 albedo_factor=[*visual.rgb, 255]), static=True)
        self._env.add_observer(self._observe)
        self._log_poses()

    def end_episode(self) -> None:
        """Stop watching the env and close the file."""
        if self._env is not None:
            self._env.remove_observer(self._observe)
        if self._stream is not None:
            self._stream.flush()
            self._stream.disconnect()
        self._stream = self._env = None

    # -- static meshes and moving poses --------------------------------------------------------------
    def _log_meshes(self) -> None:
        """The table (static) and the objects (at the episode's start, so that clearing a removed object
        hides its mesh too)."""
        import rerun as rr

        self._set_sim_time()
        for inst in self._env.scene_meshes():
            index = inst.segment_id - 1
            entity = "world/table" if index < 0 else f"world/objects/{index}"
            mesh = rr.Mesh3D(vertex_positions=inst.vertices, triangle_indices=inst.triangles,
                             albedo_factor=[*inst.rgb, 255])
            self._stream.log(f"{entity}/mesh", mesh, static=index < 0)
            if index < 0:
                self._stream.log(entity, rr.Transform3D(translation=inst.T_world_body[:3, 3],
                                                        mat3x3=inst.T_world_body[:3, :3]), static=True)

    def _set_sim_time(self) -> None:
        dt = self._env.config.physics.time_step_s
        self._stream.set_time("sim_time", duration=self._steps * dt)
        self._stream.set_time("attempt", sequence=self._attempt)

    def _log_poses(self) -> None:
        """The robot links, the objects and the finger forces now."""
        import rerun as rr

        state = self._env.sim_state()
        s = self._stream
        self._set_sim_time()
        for link, T in state.link_poses.items():
            s.log(f"world/robot/{link}", rr.Transform3D(translation=T[:3, 3], mat3x3=T[:3, :3]))
        for index, T in state.object_poses.items():
            s.log(f"world/objects/{index}", rr.Transform3D(translation=T[:3, 3], mat3x3=T[:3, :3]))
        for side, contacts in state.finger_contacts.items():
            s.log(f"contacts/{side}_force_n", rr.Scalars(sum(f for _, f in contacts)))
        s.log("contacts/finger_width_m", rr.Scalars(state.finger_width_m))

    def _observe(self, phase: str) -> None:
        import rerun as rr

        self._steps += 1
        if phase != self._phase:
            self._phase = phase
            self._set_sim_time()
            self._stream.log("log/phase", rr.TextLog(f"attempt {self._attempt}: {phase}"))
        if self._steps % self.every_steps == 0:
            self._log_poses()

    # -- attempts ----------------------------------------------------------------------------------
    def before_step(self, observation, action) -> None:
        """The policy's view and its proposals, at the attempt's start."""
        import rerun as rr

        from grasp_bench.envs.action_space import as_grasp_set
        from grasp_bench.recording.attempt_record import top_ranked

        s = self._stream
        self._phase = None
        self._set_sim_time()
        T = observation.T_world_camera
        K = observation.intrinsics
        s.log("world/camera", rr.Transform3D(translation=T[:3, 3], mat3x3=T[:3, :3]))
        s.log("world/camera", rr.Pinhole(resolution=[K.width, K.height], focal_length=[K.fx, K.fy],
                                         principal_point=[K.cx, K.cy]))
        s.log("world/camera/depth", rr.DepthImage(observation.depth, meter=1.0))
        s.log("world/camera/rgb", rr.Image(observation.rgb))
        organised = depth_to_points(observation.depth, K)[::_POINT_STRIDE, ::_POINT_STRIDE].reshape(-1, 3)
        points = transform_points(T, organised[np.isfinite(organised).all(axis=1)])
        s.log("world/points", rr.Points3D(points, radii=0.0015, colors=[150, 150, 150]))
        try:
            grasps = as_grasp_set(action)
        except Exception:  # noqa: BLE001 - a failed policy call or an invalid action: nothing to draw
            grasps = GraspSet.empty()
        top = grasps[top_ranked(grasps, self._env.config.executor.max_candidates)]
        if len(top):
            world = top.transformed(T)
            colours = np.repeat(score_colours(world.scores), 2, axis=0)
            s.log("world/proposals", rr.LineStrips3D(_strips(gripper_wireframes(world)), colors=colours,
                                                     radii=0.0008))
        else:
            s.log("world/proposals", rr.Clear(recursive=False))
        s.log("world/executed_grasp", rr.Clear(recursive=False))

    def after_step(self, row: dict) -> None:
        """The executed grasp, the outcome, and the objects that left."""
        import rerun as rr

        s = self._stream
        self._set_sim_time()
        grasp = row.get("grasp")
        if grasp is not None:
            g = GraspSet.from_components(scores=[grasp["score"]], widths=[grasp["width_m"]], depths=[grasp["depth_m"]],
                                         rotations=np.asarray(grasp["T_world_grasp"])[None, :3, :3],
                                         translations=np.asarray(grasp["T_world_grasp"])[None, :3, 3])
            colour = [60, 220, 60] if row["outcome"] == "success" else [255, 255, 255]
            s.log("world/executed_grasp", rr.LineStrips3D(_strips(gripper_wireframes(g)), colors=colour, radii=0.002))
        physics = row.get("physics") or {}
        close = physics.get("contacts_at_close")
        forces = "" if close is None else (f"; at close left {close['left']['force_n']:.1f} N on "
                                           f"{close['left']['objects']}, right {close['right']['force_n']:.1f} N "
                                           f"on {close['right']['objects']}")
        level = "INFO" if row["outcome"] == "success" else "WARN"
        s.log("log/outcome", rr.TextLog(f"attempt {row['attempt']}: {row['outcome']} ({row.get('object_name')}); "
                                        f"failed phase {row.get('failed_phase')}; {row.get('detail', '')}{forces}",
                                        level=level))
        for index in row.get("removed", []):
            s.log(f"world/objects/{index}", rr.Clear(recursive=True))
        self._attempt += 1
        self._log_poses()
