"""The three neural policies: GSNet, EconomicGrasp and FineGrasp on CPU, from their official checkpoints.

Per call, as the papers' test scripts run (research/grasp_models.md §1, §13):

1. workspace crop: the benchmark's table square in the world frame, down to ``table_margin_m`` below
   the table top so the table points around the objects stay in (GraspNet's crop, the objects' box
   grown by 2 cm, keeps them too; the networks were trained with them);
2. ``num_points`` points sampled with the policy's generator: 15k for GSNet (GSNet ``test.py``), 20k
   for EconomicGrasp and FineGrasp; without replacement, or all points plus repeats when fewer;
3. voxelisation at 5 mm (``backbone.voxelize``), constant features of 1 (or FineGrasp's [xyz, normal]);
4. forward, decode to GraspNet-1B rows (camera frame), optional ModelFreeCollisionDetector filtering
   (off by default, as in the shipped test commands), sort by score (the grasp head's, as the papers
   decode, or with ``ranking="graspness"`` the graspness head's value at the seed);
5. optionally (``centre``), each kept grasp moved to the middle of the object points between its jaws.

Deterministic for a seed: the sample is the only random choice, spconv runs single-threaded, and the
remaining torch work runs on ``num_threads`` threads (default 1: on two shared cores the per-op thread
hand-off cost more than it saved).
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np
import torch

from grasp_bench.errors import ConfigError, PolicyError
from grasp_bench.grasp import SCORE, GraspSet
from grasp_bench.observation import Observation
from grasp_bench.pointcloud import (
    GRASPNET_GRIPPER,
    GripperCollisionChecker,
    estimate_normals,
    transform_points,
    workspace_points,
)
from grasp_bench.policies.centring import centre_on_cloud
from grasp_bench.policies.straight_down import straight_down
from grasp_bench.policies.neural.backbone import torch_threads, voxelize
from grasp_bench.policies.neural.checkpoint import OFFICIAL_SOURCES, load_model

__all__ = [
    "EconomicGraspConfig",
    "EconomicGraspPolicy",
    "FineGraspConfig",
    "FineGraspPolicy",
    "GSNetConfig",
    "GSNetPolicy",
    "NeuralConfig",
]

log = logging.getLogger(__name__)

RANKINGS = ("score", "graspness")
"""The orders a neural policy can rank its decoded grasps by (``NeuralConfig.ranking``)."""


@dataclass(frozen=True)
class NeuralConfig:
    """Settings shared by the neural policies (defaults: the official test settings)."""

    num_points: int = 20000
    """Points sampled from the workspace crop per call (EconomicGrasp/FineGrasp 20k, GSNet 15k)."""
    voxel_size_m: float = 0.005
    """Backbone voxel, metres (all three were trained at 5 mm)."""
    table_margin_m: float = 0.02
    """How far below the table top the crop reaches, metres (keeps the table points, as GraspNet's crop)."""
    collision_thresh: float = -1.0
    """ModelFreeCollisionDetector threshold; negative = off (the shipped test commands); GSNet used 0.01."""
    collision_voxel_m: float = 0.01
    """Voxel of the cloud the collision test runs on, metres (GSNet test / FineGrasp infer: 0.01)."""
    approach_dist_m: float = 0.05
    """Approach-shift box length of the collision test, metres."""
    max_grasps: int = 0
    """Return at most this many grasps, best first (0 = all 1024 seeds)."""
    ranking: str = "score"
    """What a grasp's score is: ``score``, the grasp head's (the papers' decode), or ``graspness``, the
    graspness head's value at its seed (ours). Only the order changes; pose, width and depth stay the
    decoded ones. On held-out piles the graspness order put more label grasps among each view's 50 best
    (docs/neural_collapse.md)."""
    execution_masks: bool = False
    """Drop decoded grasps that the training labels' own masks reject
    (:func:`~grasp_bench.simgraspnet.scenes.grasp_collision` with the default ExecutionModel: the Franka
    Hand's fingers, palm and opening against the observed object points and the table, and the closing
    slope), as the ``labels`` policy does. Off by default: the papers run no such filter."""
    mask_fallback: bool = False
    """With ``execution_masks``: keep the grasps the masks reject, ranked below every grasp they pass
    (their scores lowered by the score range plus one), instead of dropping them, so that a pile whose
    every grasp the masks reject still gets its best-scored one tried rather than nothing."""
    centre: bool = False
    """Move each grasp along its closing axis to the middle of the object points between its jaws
    (:func:`~grasp_bench.policies.centring.centre_on_cloud`; ours, not the papers'). Off by default: it
    lowered the label-replay ceiling on the delicate suite (docs/neural_collapse.md)."""
    straight_down_deg: float = 0.0
    """Turn decoded approaches within this angle (degrees) of straight down onto it, before the masks
    (:func:`~grasp_bench.policies.straight_down.straight_down`; ours, not the papers'; 0: off). The view
    templates have no view straight down, and a few degrees of tilt cost a flat key its grasp."""
    num_threads: int = 1
    """torch threads for the dense heads (the sparse backbone always runs on 1)."""
    seed: int | None = None
    """Seed of the point sampling until :meth:`reset` is called."""

    def __post_init__(self) -> None:
        checks = {
            "num_points": self.num_points >= 1,
            "voxel_size_m": 0.001 <= self.voxel_size_m <= 0.05,
            "table_margin_m": 0 <= self.table_margin_m <= 0.1,
            "collision_voxel_m": self.collision_voxel_m > 0,
            "approach_dist_m": self.approach_dist_m >= 0,
            "max_grasps": self.max_grasps >= 0,
            "num_threads": self.num_threads >= 1,
            "mask_fallback": not self.mask_fallback or self.execution_masks,  # it ranks what the masks reject
            "ranking": self.ranking in RANKINGS,
            "straight_down_deg": 0 <= self.straight_down_deg < 90,
        }
        bad = [k for k, ok in checks.items() if not ok]
        if bad:
            hint = f" (ranking is one of {', '.join(RANKINGS)})" if "ranking" in bad else ""
            raise ConfigError(f"{type(self).__name__}: invalid "
                              f"{', '.join(f'{k}={getattr(self, k)!r}' for k in bad)}{hint}")


@dataclass(frozen=True)
class GSNetConfig(NeuralConfig):
    """GSNet settings: 15k points (GSNet ``test.py --num_point 15000``)."""

    num_points: int = 15000
    """Points sampled from the workspace crop per call."""


@dataclass(frozen=True)
class EconomicGraspConfig(NeuralConfig):
    """EconomicGrasp settings: 20k points (ECO ``utils/arguments.py``)."""


@dataclass(frozen=True)
class FineGraspConfig(NeuralConfig):
    """FineGrasp settings: 20k points (ROL config ``num_sample_points``)."""

    use_normal: bool = False
    """Normal prior: backbone features [xyz (m), normal] (6 channels); needs a checkpoint trained with it.
    Off in the released config."""
    normal_radius_m: float = 0.1
    """Normal estimation radius, metres (ROL ``infer.py::get_normal``: radius 0.1, max_nn 30)."""


def _shipped_checkpoints(family: str) -> list[str]:
    """The weights of ``family`` in the ``checkpoints/`` folder of the working directory or of the source
    checkout this module runs from (an editable install); an installed wheel carries none. Paths as a user
    in the working directory would type them."""
    cwd = Path.cwd().resolve()
    found = {path.resolve() for root in (cwd, Path(__file__).resolve().parents[2])
             for path in (root / "checkpoints").glob(f"{family}-*/*.safetensors")}
    return sorted(str(p.relative_to(cwd)) if p.is_relative_to(cwd) else str(p) for p in found)


class _NeuralPolicy:
    """A network from ``models.py`` behind the Policy protocol (see the module docstring)."""

    name = ""
    family = ""
    requires_privileged = False
    config_class = NeuralConfig

    def __init__(self, config: NeuralConfig | None = None, checkpoint: Path | None = None, *, model=None) -> None:
        """``checkpoint``: an official or grasp-bench file (``load_model``); or pass an already built
        ``model`` (tests, training code)."""
        self.config = config if config is not None else self.config_class()
        if not isinstance(self.config, self.config_class):
            raise ConfigError(f"{self.name} takes a {self.config_class.__name__}, got {type(self.config).__name__}")
        if model is None:
            if checkpoint is None:
                shipped = _shipped_checkpoints(self.family)
                hint = f" This checkout ships {', '.join(shipped)} (see its MODEL_CARD.md)." if shipped else ""
                raise PolicyError(
                    f"policy {self.name!r} needs its weights: pass --checkpoint PATH.{hint} Official weights: "
                    f"{OFFICIAL_SOURCES[self.family]}. Check a file with `grasp-bench checkpoint info PATH`."
                )
            model = load_model(checkpoint, family=self.family)
        elif getattr(model, "family", None) != self.family:
            raise ConfigError(f"{self.name} needs a {self.family} model, got {type(model).__name__}")
        use_normal = bool(getattr(self.config, "use_normal", False))
        if model.in_channels != (6 if use_normal else 3):
            raise ConfigError(
                f"{self.name}: use_normal={use_normal} needs a backbone with {6 if use_normal else 3} input channels, "
                f"but the checkpoint's has {model.in_channels}; set use_normal={'true' if model.in_channels == 6 else 'false'}"
            )
        self.model = model.eval()
        self.checkpoint = Path(checkpoint) if checkpoint is not None else None
        self.reset(self.config.seed)

    def reset(self, seed: int | None) -> None:
        self._rng = np.random.default_rng(seed)

    # ------------------------------------------------------------------------------------------
    def sample_points(self, observation: Observation) -> tuple[np.ndarray, np.ndarray]:
        """(sampled camera-frame points num_points x 3 float32, the whole crop N x 3 float64)."""
        T = np.asarray(observation.T_world_camera, dtype=np.float64)
        # The observation's workspace, reaching table_margin_m below the table: the table is context.
        box = replace(observation.workspace, z_min_m=-self.config.table_margin_m)
        world = workspace_points(observation, box)
        crop = transform_points(np.linalg.inv(T), world)
        n, k = len(crop), self.config.num_points
        if n == 0:
            return np.zeros((0, 3), np.float32), crop
        if n >= k:
            idx = self._rng.choice(n, k, replace=False)
        else:  # all points, then repeats (GSNet dataset/graspnet_dataset.py::get_data)
            idx = np.concatenate([np.arange(n), self._rng.choice(n, k - n, replace=True)])
        return crop[idx].astype(np.float32), crop

    def _voxel_features(self, points: np.ndarray, voxels) -> torch.Tensor:
        if not getattr(self.config, "use_normal", False):
            return torch.ones(len(voxels.indices), 3)
        normals = estimate_normals(points, self.config.normal_radius_m, 30)
        # ROL infer.py divides the Open3D normals by 255 (its dataset stores uint8 normal maps); unit normals
        # are what that division recovers from the maps, so they are used as they are here.
        feats = np.concatenate([points, normals], axis=1)[voxels.first_point]
        return torch.from_numpy(feats.astype(np.float32))

    def plan(self, observation: Observation) -> GraspSet:
        cfg = self.config
        points, crop = self.sample_points(observation)
        if len(points) == 0:
            return GraspSet.empty()
        voxels = voxelize(points, cfg.voxel_size_m)
        features = self._voxel_features(points, voxels)
        with torch_threads(cfg.num_threads), torch.inference_mode():
            pred = self.model(torch.from_numpy(points), features, voxels)
            if pred is None:
                log.debug("%s: no point passed the objectness and graspness masks", self.name)
                return GraspSet.empty()
            rows = self.model.decode(pred)
            if cfg.ranking == "graspness":
                rows[:, SCORE] = pred.seed_graspness.double().numpy()  # decode keeps the seeds' order
            grasps = GraspSet(rows)
        if cfg.straight_down_deg > 0 and len(grasps):
            T = np.asarray(observation.T_world_camera, dtype=np.float64)
            grasps = straight_down(grasps.transformed(T), cfg.straight_down_deg).transformed(np.linalg.inv(T))
        if cfg.collision_thresh >= 0:
            checker = GripperCollisionChecker(crop, voxel_size=cfg.collision_voxel_m, geometry=GRASPNET_GRIPPER)
            grasps = grasps[~checker.detect(grasps, cfg.approach_dist_m, cfg.collision_thresh)]
        if cfg.execution_masks and len(grasps):
            rejected = self._execution_collision(grasps, crop, observation)
            if cfg.mask_fallback:
                arr = grasps.array.copy()  # the executor ranks by score: demote, keeping each side's order
                arr[rejected, SCORE] -= np.ptp(arr[:, SCORE]) + 1.0
                grasps = GraspSet(arr)
            else:
                grasps = grasps[~rejected]
        grasps = grasps.sorted()
        grasps = grasps[: cfg.max_grasps] if cfg.max_grasps else grasps
        if cfg.centre:
            T = np.asarray(observation.T_world_camera, dtype=np.float64)
            above = transform_points(T, crop)[:, 2] > observation.workspace.z_min_m  # the objects, not the table
            grasps = centre_on_cloud(grasps, crop[above])
        return grasps


    @staticmethod
    def _execution_collision(grasps: GraspSet, crop: np.ndarray, observation: Observation) -> np.ndarray:
        """N bool: the camera-frame ``grasps`` the label masks reject, each at its own depth's bin."""
        from grasp_bench.simgraspnet.scenes import grasp_collision_at_depth

        T = np.asarray(observation.T_world_camera, dtype=np.float64)
        points = transform_points(T, crop)
        points = points[points[:, 2] > observation.workspace.z_min_m]  # the table is tested exactly
        return grasp_collision_at_depth(grasps.transformed(T), points)


class GSNetPolicy(_NeuralPolicy):
    """GSNet (Wang et al., ICCV 2021, "Graspness discovery"), graspnet/graspness_unofficial weights."""

    name = "gsnet"
    family = "gsnet"
    config_class = GSNetConfig


class EconomicGraspPolicy(_NeuralPolicy):
    """EconomicGrasp (Wu et al., ECCV 2024), iSEE-Laboratory/EconomicGrasp release weights."""

    name = "economicgrasp"
    family = "economicgrasp"
    config_class = EconomicGraspConfig


class FineGraspPolicy(_NeuralPolicy):
    """FineGrasp (HorizonRobotics robo_orchard_lab), Hugging Face HorizonRobotics/FineGrasp weights."""

    name = "finegrasp"
    family = "finegrasp"
    config_class = FineGraspConfig
