"""Physical judging of grounded grasps (issue 19): the named part, the named object, the convex piece a
contact touches. Real simulations of hand-placed grasps on staged scenes (no policy involved)."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

import grasp_bench  # noqa: F401  (registers the envs)
from grasp_bench.errors import ConfigError
from grasp_bench.grasp import GraspSet
from grasp_bench.grounding.mask_filter import filter_grasps
from grasp_bench.grounding.prompt import resolve_target
from grasp_bench.scene.object_set import load_object_set
from grasp_bench.scene.pieces import load_convex_pieces
from grasp_bench.sim.backend import contact_pieces
from helpers import top_down_grasp_world

SEMANTIC = load_object_set("semantic")


def _stage(env, poses: dict[int, np.ndarray]) -> None:
    """Keep only the objects in ``poses``, put them there, let them settle and take a new frame: a test
    needs a scene it knows. (Reaches into the env: staging is not part of the public API.)"""
    u = env.unwrapped
    for index in u._world.object_indices:
        if index not in poses:
            u._world.remove_object(index)
    for index, T in poses.items():
        u._world.set_object_pose(index, T)
    u._world.settle()
    u._capture()


def _resting(name: str, xy, yaw_deg: float) -> np.ndarray:
    """The body pose of ``name`` resting upright (its body frame's z up) at ``xy`` turned by ``yaw_deg``."""
    pieces = load_convex_pieces(SEMANTIC.get(name).collision_mesh)
    T = np.eye(4)
    T[:3, :3] = Rotation.from_euler("z", yaw_deg, degrees=True).as_matrix()
    T[:3, 3] = (*xy, 0.001 - min(v[:, 2].min() for v, _ in pieces.meshes))
    return T


def _top_down(env, T_world_body: np.ndarray, point_body, closing_body, width_m: float, depth_m: float) -> GraspSet:
    """A vertical grasp (camera frame) at a body-frame point, closing along a body-frame direction."""
    u = env.unwrapped
    point = T_world_body[:3, :3] @ np.asarray(point_body) + T_world_body[:3, 3]
    closing = T_world_body[:3, :3] @ np.asarray(closing_body, float)
    closing[2] = 0.0
    closing /= np.linalg.norm(closing)
    approach = np.array([0.0, 0.0, -1.0])
    R = np.stack([approach, closing, np.cross(approach, closing)], axis=1)
    world = GraspSet.from_components([1.0], [width_m], [depth_m], R[None], point[None])
    return world.transformed(np.linalg.inv(u._frame.T_world_camera))


@pytest.fixture(scope="module", params=["pybullet", "sapien"])
def cup_env(request):
    """The part env on each backend (SAPIEN's hand reads the piece from PhysX's shape, PyBullet's finds
    it from the contact point: the same judging either way)."""
    if request.param == "sapien":
        pytest.importorskip("sapien")
    env = gym.make("GroundedGrasp-Part-v0", fallback="unfiltered", max_episode_steps=-1, backend=request.param)
    yield env
    env.close()


def _spy_on_sapien_pieces(env) -> list:
    """On SAPIEN, record each (reported piece, contact point in the body frame) the judge reads, so that a
    test can check PhysX's shape against ``scene.pieces``' look-up from the point; on PyBullet nothing
    (its piece is that look-up)."""
    world, seen = env.unwrapped._world, []
    if not hasattr(world, "contact_pieces_between"):
        return seen
    read = world.contact_pieces_between

    def recording(names, index):
        out = read(names, index)
        seen.extend((piece, point) for _, _, piece, point in out)
        return out

    world.contact_pieces_between = recording  # this env's world only; dropped with it at the next reset
    return seen


def _cup_trial(env, kind: str) -> dict:
    env.reset(seed=0, options={"scene": 1})  # "the handle of the cup"
    assert env.unwrapped._prompt.part == "handle"
    _stage(env, {0: _resting("cup", (0.5, 0.0), 90.0)})  # handle towards world +y, seen from the side
    spec = SEMANTIC.get("cup")
    pieces = load_convex_pieces(spec.collision_mesh)
    upper_arm = next(v for (v, _), part in zip(pieces.meshes, spec.parts) if part == "handle")
    body = np.concatenate([v for (v, _), part in zip(pieces.meshes, spec.parts) if part == "body"])
    T = env.unwrapped._world.object_pose(0)
    if kind == "handle":  # across the 10 mm handle's upper arm, from above
        point = (0.5 * (upper_arm[:, 0].min() + upper_arm[:, 0].max()), 0.0, upper_arm[:, 2].max())
        grasp = _top_down(env, T, point, (0.0, 1.0, 0.0), 0.025, 0.015)
    else:  # across the 3.5 mm wall at the rim, opposite the handle
        point = (body[:, 0].min() + 0.0017, 0.0, body[:, 2].max())
        grasp = _top_down(env, T, point, (1.0, 0.0, 0.0), 0.025, 0.02)
    target = resolve_target(env.unwrapped._prompt, env.unwrapped.privileged_state())
    in_mask = filter_grasps(grasp, target.mask, env.unwrapped._frame.intrinsics.K).to_dict()["n_in_mask"]
    seen = _spy_on_sapien_pieces(env)
    _, reward, terminated, _, info = env.step(grasp)
    assert terminated and info["end_reason"] == "trial_done"
    if seen:  # SAPIEN: PhysX's shape is a piece the point lies on (PyBullet's look-up would pick it, or,
        # on the seam of two touching pieces, which both contain the point, the lower one)
        reported = np.array([piece for piece, _ in seen])
        outside_m = pieces.outside_distance(np.stack([point for _, point in seen]))
        assert (outside_m[np.arange(len(seen)), reported] <= outside_m.min(axis=1) + 1e-4).all()
        looked_up = pieces.piece_of(np.stack([point for _, point in seen]))
        assert [spec.parts[k] for k in reported] == [spec.parts[k] for k in looked_up]
    return {**info["attempt"], "in_mask": in_mask, "reward": reward}


def test_a_grasp_on_the_cups_handle_counts_for_the_handle(cup_env):
    attempt = _cup_trial(cup_env, "handle")
    assert attempt["in_mask"] == 1  # the grasp centre is on the handle in the image
    assert attempt["outcome"] == "success", attempt["detail"]
    assert attempt["reward"] == 1.0
    for finger in attempt["part_contacts"].values():
        assert finger["parts"] == ["handle"] and finger["on_part_share"] == 1.0 and finger["force_n"] > 5.0


def test_a_grasp_on_the_cups_body_is_the_wrong_part(cup_env):
    attempt = _cup_trial(cup_env, "body")
    assert attempt["in_mask"] == 0 and attempt["mask_filter"]["fallback"] == "unfiltered"  # run anyway
    assert attempt["outcome"] == "wrong_part", attempt["detail"]
    assert attempt["reward"] == 0.0
    for finger in attempt["part_contacts"].values():  # held, by the body
        assert finger["parts"] == ["body"] and finger["force_n"] > 5.0


def test_a_lifted_wrong_object_is_wrong_object():
    env = gym.make("GroundedGrasp-Object-v0", fallback="unfiltered", max_episode_steps=-1)
    try:
        env.reset(seed=0, options={"scene": 0})  # "the orange duck" among 7 others
        u = env.unwrapped
        names = {i: u._world.object_spec(i).name for i in u._world.object_indices}
        duck = next(i for i, n in names.items() if n == "orange_duck")
        eraser = next(i for i, n in names.items() if n == "eraser")
        T_eraser = _resting("eraser", (0.5, 0.07), 0.0)
        _stage(env, {duck: _resting("orange_duck", (0.5, -0.07), 0.0), eraser: T_eraser})
        T_eraser = u._world.object_pose(eraser)
        spec = SEMANTIC.get("eraser")
        grasp = top_down_grasp_world(T_eraser, spec.dimensions_m, 0.04, T_eraser[2, 3] + 0.5 * spec.dimensions_m[2])
        _, reward, _, _, info = env.step(grasp.transformed(np.linalg.inv(u._frame.T_world_camera)))
    finally:
        env.close()
    attempt = info["attempt"]
    assert attempt["mask_filter"] == {"n_proposed": 1, "n_in_mask": 0, "fallback": "unfiltered"}
    assert attempt["outcome"] == "wrong_object" and attempt["object_name"] == "eraser", attempt["detail"]
    assert reward == 0.0 and info["attempts"] == 1 and info["successes"] == 0


def test_contact_points_are_assigned_to_the_piece_they_lie_on():
    # Points on the object's outer surface (where fingers touch), each a little outside it, as PyBullet's
    # 1 mm hull margin puts contact points.
    cream = SEMANTIC.get("hand_cream_tube")
    pieces = load_convex_pieces(cream.collision_mesh)
    assert len(pieces) == len(cream.parts)
    everything = np.concatenate([v for v, _ in pieces.meshes])
    cap_end = everything[np.argmin(everything[:, 0])] - (0.0008, 0.0, 0.0)
    crimp_end = everything[np.argmax(everything[:, 0])] + (0.0008, 0.0, 0.0)
    assert [cream.parts[k] for k in pieces.piece_of(np.stack([cap_end, crimp_end]))] == ["cap", "tube"]
    pliers = SEMANTIC.get("pliers")
    pieces = load_convex_pieces(pliers.collision_mesh)
    a, b = pliers.parts.index("handle_a"), pliers.parts.index("handle_b")
    outer_a = pieces.meshes[a][0][np.argmax(pieces.meshes[a][0][:, 1])] + (0.0, 0.0008, 0.0)
    outer_b = pieces.meshes[b][0][np.argmin(pieces.meshes[b][0][:, 1])] - (0.0, 0.0008, 0.0)
    nose_tip = np.concatenate([v for v, _ in pieces.meshes])[:, 0].max()
    tip = np.array([nose_tip + 0.0008, 0.0, 0.0])
    assert [pliers.parts[k] for k in pieces.piece_of(np.stack([outer_a, outer_b, tip]))] == ["handle_a", "handle_b", "head"]


def test_a_backend_without_contact_pieces_names_the_one_that_has_them():
    class NoPieces:
        pass

    with pytest.raises(ConfigError, match="physics.backend=pybullet"):
        contact_pieces(NoPieces(), 0)
