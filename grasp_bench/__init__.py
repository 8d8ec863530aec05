"""grasp-bench: a closed-loop simulated benchmark of grasp models on tables of small, delicate objects.

Importing the package registers the Gymnasium environments ``ClutterClear-Delicate-v0`` and
``ClutterClear-Pile-v0``; heavy modules (the simulator, the camera, torch) load only when used.
"""

from grasp_bench.envs import ENV_IDS, register_envs
from grasp_bench.envs.gym_policy import GymPolicy
from grasp_bench.grasp import GraspSet
from grasp_bench.observation import CameraIntrinsics, Observation
from grasp_bench.outcome import AttemptResult, Outcome

__version__ = "0.1.0"
__all__ = ["ENV_IDS", "AttemptResult", "CameraIntrinsics", "GraspSet", "GymPolicy", "Observation", "Outcome",
           "__version__"]

register_envs()
