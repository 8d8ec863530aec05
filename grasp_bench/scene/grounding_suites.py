"""The semantic-grasping suites' prompts: one per scene, the FineGrasp paper's (Tables IV and V).

The scenes themselves are ``Suite`` values in ``scene.suites`` (``OBJECT_GROUNDING``, ``PART_GROUNDING``);
this module adds what a grounded episode asks for in each. ``object-grounding``: 5 scenes of 8 to 12
objects of the ``semantic`` set, the named target first in drop order, each seed a new random layout (the
paper's three trials per scene are seeds 0-2). ``part-grounding``: each of the 5 part objects alone,
dropped from a random orientation per seed (the paper's five attempts are seeds 0-4).
"""

from __future__ import annotations

from grasp_bench.errors import SceneError
from grasp_bench.grounding.prompt import GroundingPrompt

__all__ = ["GROUNDED_SUITES", "PROMPTS", "grounding_kind", "prompt_for"]

PROMPTS: dict[str, tuple[GroundingPrompt, ...]] = {
    "object-grounding": (
        GroundingPrompt("the orange duck", "orange_duck"),
        GroundingPrompt("the green box", "green_box"),
        GroundingPrompt("the globe", "globe"),
        GroundingPrompt("the lip balm", "lip_balm"),
        GroundingPrompt("the metal workpiece", "metal_workpiece"),
    ),
    "part-grounding": (
        GroundingPrompt("the cap of the hand cream", "hand_cream_tube", "cap"),
        GroundingPrompt("the handle of the cup", "cup", "handle"),
        GroundingPrompt("the arm of the crane", "toy_crane", "arm"),
        GroundingPrompt("the head of the tiger", "tiger_figurine", "head"),
        GroundingPrompt("the left handle of the pliers", "pliers", "handle", "left"),
    ),
}
"""Per grounded suite, the prompt of each scene (scene order)."""

GROUNDED_SUITES = tuple(PROMPTS)
"""Suites whose episodes are one grounded grasp (``envs.grounded``)."""


def grounding_kind(suite: str) -> str:
    """"object" or "part": whether ``suite``'s prompts name objects or parts."""
    if suite not in PROMPTS:
        raise SceneError(f"suite {suite!r} is not a grounding suite; grounding suites: {', '.join(GROUNDED_SUITES)}")
    return "part" if suite == "part-grounding" else "object"


def prompt_for(suite: str, scene: int) -> GroundingPrompt:
    """The prompt of scene ``scene`` of grounded suite ``suite``."""
    grounding_kind(suite)
    prompts = PROMPTS[suite]
    if not 0 <= scene < len(prompts):
        raise SceneError(f"suite {suite!r} has scenes 0..{len(prompts) - 1}; got {scene!r}")
    return prompts[scene]
