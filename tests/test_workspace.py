"""One workspace type: the scene, the camera mount, the point-cloud crop and the Observation share it."""

import json

import numpy as np
import pytest

from grasp_bench.errors import ConfigError, SceneError
from grasp_bench.observation import CameraIntrinsics, Observation
from grasp_bench.scene.spec import SceneSpec
from grasp_bench.sensors.mount import TripodMount
from grasp_bench.workspace import Workspace

# The workspace as committed result rows record it (results/*/episodes.jsonl, "scene_spec").
ROW_WORKSPACE = {"center_xy": [0.5, 0.0], "drop_half_extent_m": 0.07, "half_extent_m": 0.15}


def test_every_former_definition_is_the_one_type():
    import grasp_bench.pointcloud as pointcloud

    assert not hasattr(pointcloud, "WorkspaceBox")  # no second name for the one type
    assert SceneSpec("delicate", ("pen",), 0).workspace == Workspace()
    assert TripodMount().target == Workspace().center == (0.5, 0.0, 0.0)
    assert TripodMount.looking_at().eye == TripodMount().eye
    obs = Observation(np.zeros((2, 2), np.float32), np.zeros((2, 2, 3), np.uint8),
                      CameraIntrinsics(2, 2, 1.0, 1.0, 1.0, 1.0), np.eye(4))
    assert obs.workspace == Workspace()  # an Observation built by older code still has one


def test_serialised_rows_are_unchanged_and_round_trip():
    assert Workspace().to_dict() == ROW_WORKSPACE
    spec = SceneSpec("delicate", ("pen", "key"), 11, name="delicate-0")
    assert json.dumps(spec.to_dict()["workspace"], sort_keys=True) == json.dumps(ROW_WORKSPACE, sort_keys=True)
    assert SceneSpec.from_dict(spec.to_dict()) == spec
    moved = Workspace(center_xy=(0.4, 0.1), z_min_m=-0.01)
    assert Workspace.from_dict(moved.to_dict()) == moved and "z_min_m" in moved.to_dict()
    assert Workspace.from_array(moved.as_array()) == moved
    with pytest.raises(SceneError, match="unknown workspace keys"):
        SceneSpec.from_dict({**spec.to_dict(), "workspace": {"half_side": 0.1}})


def test_contains_and_checks():
    ws = Workspace()
    pts = np.array([[0.5, 0.0, 0.01], [0.64, 0.14, 0.1], [0.5, 0.0, 0.001], [0.66, 0.0, 0.01], [np.nan] * 3])
    assert ws.contains(pts).tolist() == [True, True, False, False, False]
    for bad in ({"half_extent_m": 0.0}, {"z_min_m": 0.2}, {"center_xy": (0.5,)}):
        with pytest.raises(ConfigError):
            Workspace(**bad)
    with pytest.raises(ConfigError):
        Workspace.from_array([0.5, 0.0])
