"""What a grounder is: a ``typing.Protocol``, so a plug-in (a VLM wrapper) needs no base class of ours.

A grounder turns a prompt and one camera frame into a boolean mask of the named object or part, or says
it found nothing. ``check_mask`` is the benchmark's test of what came back: anything that is not an
H x W boolean (or 0/1) array of the frame's size, or is empty, is a grounding failure, recorded and not
raised, so a broken grounder costs its trials, never the run.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol, runtime_checkable

import numpy as np

from grasp_bench.grounding.prompt import GroundingPrompt
from grasp_bench.observation import Observation

__all__ = ["Grounder", "GroundingResult", "check_mask"]


@dataclass(frozen=True, eq=False)
class GroundingResult:
    """A grounder's answer."""

    mask: np.ndarray | None
    """H x W bool in the frame's pixels, True on the named object or part; None: not found."""
    detail: str = ""
    """A short note for the row (why nothing was found, which error was simulated)."""


@runtime_checkable
class Grounder(Protocol):
    """A prompt-to-mask model the grounded envs can drive."""

    name: str
    """Short identifier for result rows (the entry-point name for registered grounders)."""
    requires_privileged: bool
    """True when :meth:`ground` reads ``observation.privileged`` (the oracle and its noisy variant)."""

    def reset(self, seed: int | None) -> None:
        """Start a trial: reseed every random choice (``None``: fresh entropy)."""
        ...

    def ground(self, prompt: GroundingPrompt, observation: Observation) -> GroundingResult:
        """The mask of ``prompt`` in ``observation`` (image pixels), or ``GroundingResult(None)``."""
        ...


def check_mask(result: object, shape: tuple[int, int]) -> tuple[np.ndarray | None, str]:
    """(the mask as H x W bool, "") when ``result`` is a usable GroundingResult for an image of ``shape``,
    else (None, why not): not found, not a GroundingResult, wrong shape or type, or no pixel set."""
    if not isinstance(result, GroundingResult):
        return None, f"the grounder returned {type(result).__name__}, not a GroundingResult"
    if result.mask is None:
        return None, f"not found{': ' + result.detail if result.detail else ''}"
    mask = result.mask
    if not isinstance(mask, np.ndarray) or mask.shape != tuple(shape):
        got = mask.shape if isinstance(mask, np.ndarray) else type(mask).__name__
        return None, f"the mask must be an H x W array of the frame's size {tuple(shape)}, got {got}"
    if mask.dtype != bool:
        if not np.issubdtype(mask.dtype, np.number) or not np.all(np.isin(mask, (0, 1))):
            return None, f"the mask must be boolean (or 0/1), got dtype {mask.dtype}"
        mask = mask.astype(bool)
    if not mask.any():
        return None, "the mask is empty"
    return mask, ""
