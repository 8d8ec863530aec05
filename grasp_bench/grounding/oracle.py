"""The oracle grounder: the simulator's own segmentation and part labels, a perfect grounding model.

It reads the privileged frame data the grounded envs give every grounder that asks for it
(``requires_privileged``): per-pixel object ids, per-pixel convex-piece ids and each piece's part label.
With it, a grounded run measures the grasp policy alone, as the paper's tables do once grounding
failures are excluded.
"""

from __future__ import annotations

from grasp_bench.grounding.base import GroundingResult
from grasp_bench.grounding.prompt import GroundingPrompt, resolve_target
from grasp_bench.observation import Observation

__all__ = ["OracleGrounder"]


class OracleGrounder:
    """Ground truth masks: the named object's pixels, or those of its named part (``prompt.resolve_target``)."""

    name = "oracle"
    requires_privileged = True

    def reset(self, seed: int | None) -> None:
        """Nothing random to reseed."""

    def ground(self, prompt: GroundingPrompt, observation: Observation) -> GroundingResult:
        """The target's mask in the frame; not found when the object or part is not visible."""
        target = resolve_target(prompt, observation.privileged)
        if not target.mask.any():
            return GroundingResult(None, target.detail)
        return GroundingResult(target.mask.copy())
