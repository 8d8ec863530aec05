"""Grounding prompts and their ground-truth targets: which object, and which of its parts, a prompt names.

A prompt carries both the words a person (or a vision-language model) reads and the structured target
the benchmark judges against. "Left" and "right" are not parts of an object: they depend on how it lies,
so a sided prompt ("the left handle of the pliers") is resolved in the image, as the person giving it
would mean it: of the object's parts called ``part`` or ``part_*``, the one whose visible pixels have the
smaller mean image column is the left one (camera x points right, OpenCV).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from grasp_bench.errors import ConfigError

__all__ = ["GroundingPrompt", "GroundingTarget", "SIDES", "resolve_target"]

SIDES = ("left", "right")


@dataclass(frozen=True)
class GroundingPrompt:
    """One instruction: its words and what it names."""

    text: str
    """What the grounder reads, e.g. "the handle of the cup"."""
    object: str
    """Object-set name of the named object ("cup")."""
    part: str | None = None
    """Part name as the object set labels it ("handle"), or None for the whole object."""
    side: str | None = None
    """"left" / "right" in the image, or None: picks one of several parts named ``part_*``."""

    def __post_init__(self) -> None:
        if not self.text.strip() or not self.object:
            raise ConfigError(f"a grounding prompt needs text and an object name, got {self!r}")
        if self.side is not None and (self.side not in SIDES or self.part is None):
            raise ConfigError(f"prompt side must be one of {SIDES} and needs a part, got {self!r}")

    def to_dict(self) -> dict:
        """JSON-able (rows and summaries record it)."""
        return {"text": self.text, "object": self.object, "part": self.part, "side": self.side}


@dataclass(frozen=True, eq=False)
class GroundingTarget:
    """The ground truth of a prompt in one frame."""

    object_index: int | None
    """Scene index of the named object; None when it is not on the table."""
    parts: tuple[str, ...]
    """Concrete part labels that count (empty for an object prompt), e.g. ("handle_b",) for the left handle."""
    mask: np.ndarray
    """H x W bool: the pixels of the object (object prompt) or of those parts (part prompt)."""
    detail: str = ""
    """Why the target is empty, when it is."""

    def to_dict(self) -> dict:
        """JSON-able facts (no pixels): rows record what the prompt resolved to."""
        return {"object_index": self.object_index, "parts": list(self.parts), "pixels": int(self.mask.sum()),
                "detail": self.detail}


def resolve_target(prompt: GroundingPrompt, privileged: dict) -> GroundingTarget:
    """The ground truth of ``prompt`` from the env's privileged frame data: ``segmentation`` (H x W, 0
    table, i + 1 object i, -1 none), ``object_names`` (index -> name), ``piece_segmentation`` (H x W,
    the convex piece of the object hit, -1 none) and ``object_parts`` (index -> part name per piece)."""
    segmentation = np.asarray(privileged["segmentation"])
    empty = np.zeros(segmentation.shape, bool)
    indices = sorted(i for i, name in privileged["object_names"].items() if name == prompt.object)
    if not indices:
        return GroundingTarget(None, (), empty, f"no {prompt.object} on the table")
    # Several copies of the named object: the most visible one (the suites place one of each).
    index = max(indices, key=lambda i: int(np.count_nonzero(segmentation == i + 1)))
    object_mask = segmentation == index + 1
    if prompt.part is None:
        return GroundingTarget(index, (), object_mask, "" if object_mask.any() else "the object is not visible")
    labels = tuple(privileged["object_parts"][index])
    candidates = sorted({p for p in labels if p == prompt.part or p.startswith(prompt.part + "_")})
    if not candidates:
        raise ConfigError(f"prompt {prompt.text!r}: {prompt.object} has no part {prompt.part!r} (its parts: "
                          f"{', '.join(sorted(set(labels))) or 'none'}); fix the suite's prompt or the object set")
    pieces = np.asarray(privileged["piece_segmentation"])

    def part_mask(part: str) -> np.ndarray:
        ids = [k for k, label in enumerate(labels) if label == part]
        return object_mask & np.isin(pieces, ids)

    masks = {p: part_mask(p) for p in candidates}
    if prompt.side is not None:
        visible = [p for p in candidates if masks[p].any()]
        if not visible:
            return GroundingTarget(index, (), empty, f"no {prompt.part} of the {prompt.object} is visible")
        column = {p: float(np.nonzero(masks[p])[1].mean()) for p in visible}
        chosen = min(visible, key=column.get) if prompt.side == "left" else max(visible, key=column.get)
        return GroundingTarget(index, (chosen,), masks[chosen])
    mask = np.logical_or.reduce([masks[p] for p in candidates])
    return GroundingTarget(index, tuple(candidates), mask, "" if mask.any() else "the part is not visible")
