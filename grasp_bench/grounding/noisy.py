"""The noisy grounder: the oracle's mask with seeded errors of the kinds a real VLM makes.

Per trial, in this order, from one generator seeded by ``reset``:
1. with probability ``miss_rate`` nothing is found (``GroundingResult(None)``), as when a VLM does not
   see a small object;
2. else with probability ``wrong_object_rate`` the mask is the whole of another visible object, chosen
   uniformly (a wrong referent);
3. the mask's boundary moves by k pixels, k drawn uniformly from ``-boundary_px .. boundary_px`` (k < 0
   erodes, k > 0 dilates, with a 3 x 3 cross per pixel): the ragged or bloated edges of a predicted mask.
An erosion that removes every pixel is a miss. The defaults are illustrative, not measured on Sa2VA.
"""

from __future__ import annotations

import numpy as np

from grasp_bench.errors import ConfigError
from grasp_bench.grounding.base import GroundingResult
from grasp_bench.grounding.oracle import OracleGrounder
from grasp_bench.grounding.prompt import GroundingPrompt, resolve_target
from grasp_bench.observation import Observation

__all__ = ["NoisyGrounder"]


class NoisyGrounder:
    """The oracle's mask, with a seeded miss rate, wrong-object rate and boundary erosion / dilation."""

    name = "noisy"
    requires_privileged = True

    def __init__(self, miss_rate: float = 0.1, wrong_object_rate: float = 0.05, boundary_px: int = 2):
        """Rates are probabilities per trial in [0, 1]; ``boundary_px`` >= 0 is the largest boundary shift."""
        for label, rate in (("miss_rate", miss_rate), ("wrong_object_rate", wrong_object_rate)):
            if not 0.0 <= float(rate) <= 1.0:
                raise ConfigError(f"noisy grounder: {label} must be a probability in [0, 1], got {rate!r}")
        if int(boundary_px) != boundary_px or boundary_px < 0:
            raise ConfigError(f"noisy grounder: boundary_px must be an int >= 0, got {boundary_px!r}")
        self.miss_rate, self.wrong_object_rate, self.boundary_px = float(miss_rate), float(wrong_object_rate), int(boundary_px)
        self._oracle = OracleGrounder()
        self._rng = np.random.default_rng(0)

    def reset(self, seed: int | None) -> None:
        """Reseed the error draws."""
        self._rng = np.random.default_rng(seed)

    def ground(self, prompt: GroundingPrompt, observation: Observation) -> GroundingResult:
        """The oracle's answer with this trial's simulated errors (module docstring); ``detail`` names them."""
        from scipy.ndimage import binary_dilation, binary_erosion

        miss, wrong = self._rng.random(), self._rng.random()
        shift = int(self._rng.integers(-self.boundary_px, self.boundary_px + 1))
        truth = self._oracle.ground(prompt, observation)
        if truth.mask is None:
            return truth
        if miss < self.miss_rate:
            return GroundingResult(None, "simulated miss")
        mask, detail = truth.mask, ""
        if wrong < self.wrong_object_rate:
            segmentation = np.asarray(observation.privileged["segmentation"])
            target = resolve_target(prompt, observation.privileged).object_index
            others = sorted(int(s) for s in np.unique(segmentation) if s >= 1 and s != target + 1)
            if others:
                pick = others[int(self._rng.integers(len(others)))]
                mask, detail = segmentation == pick, f"simulated wrong object (segment {pick})"
        if shift:
            grow = binary_dilation if shift > 0 else binary_erosion
            mask = grow(mask, iterations=abs(shift))
            detail = f"{detail}; " if detail else ""
            detail += f"boundary {'dilated' if shift > 0 else 'eroded'} {abs(shift)} px"
        if not mask.any():
            return GroundingResult(None, f"simulated miss ({detail})")
        return GroundingResult(mask, detail)
