"""The rules of one clear-the-table episode, as plain data: tallies, the stop rules and the end reason.

The env is the only caller (``ClutterClearEnv.evaluate``); the runner reads the results from ``info``
and never re-derives them. No simulator import, so the rules are testable without physics.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass, field, replace

from grasp_bench.scene.object_set import SIZE_CLASSES

MAX_CONSECUTIVE_FAILURES = 2
"""The FineGrasp real-robot protocol: a scene ends when two grasps fail in a row."""


class EndReason(str, enum.Enum):
    """Why an episode stopped."""

    CLEARED = "cleared"
    """No object is left on the table (``terminated``)."""
    TWO_CONSECUTIVE_FAILURES = "two_consecutive_failures"
    """``MAX_CONSECUTIVE_FAILURES`` attempts in a row failed (``truncated``)."""
    ATTEMPT_CAP = "attempt_cap"
    """The attempt cap was reached (``truncated``)."""
    TRIAL_DONE = "trial_done"
    """A grounded trial's one grasp for its prompt was made (``terminated``; ``envs.grounded``)."""


def _no_classes() -> dict[str, int]:
    return {cls: 0 for cls in SIZE_CLASSES}


@dataclass(frozen=True)
class EpisodeCounts:
    """Running tallies of an episode (all JSON-able)."""

    attempts: int = 0
    successes: int = 0
    consecutive_failures: int = 0
    objects_initial: int = 0
    objects_remaining: int = 0
    size_classes_present: dict[str, int] = field(default_factory=_no_classes)
    """Objects of each size class on the table after the drop."""
    size_classes_removed: dict[str, int] = field(default_factory=_no_classes)
    """Objects of each size class removed by a successful grasp."""

    @classmethod
    def start(cls, size_classes: list[str]) -> "EpisodeCounts":
        """The tallies of a freshly dropped scene whose objects have these size classes."""
        present = _no_classes()
        for size_class in size_classes:
            present[size_class] += 1
        n = len(size_classes)
        return cls(objects_initial=n, objects_remaining=n, size_classes_present=present)

    def after_attempt(self, success: bool, size_class: str | None, objects_remaining: int) -> "EpisodeCounts":
        """The tallies after one more attempt; ``size_class`` is that of the object the attempt
        concerned (None when it touched none)."""
        removed = dict(self.size_classes_removed)
        if success and size_class is not None:
            removed[size_class] += 1
        return replace(
            self,
            attempts=self.attempts + 1,
            successes=self.successes + int(success),
            consecutive_failures=0 if success else self.consecutive_failures + 1,
            objects_remaining=objects_remaining,
            size_classes_removed=removed,
        )

    def to_dict(self) -> dict:
        return {**self.__dict__, "size_classes_present": dict(self.size_classes_present),
                "size_classes_removed": dict(self.size_classes_removed)}


@dataclass(frozen=True)
class EpisodeStatus:
    """Whether the episode goes on, and if not, why (the Gymnasium flags and the reason)."""

    terminated: bool
    truncated: bool
    end_reason: EndReason | None


def episode_status(counts: EpisodeCounts, max_attempts: int) -> EpisodeStatus:
    """Apply the stop rules, in precedence order: a clear table, two failures in a row, the cap."""
    if counts.objects_remaining == 0:
        return EpisodeStatus(True, False, EndReason.CLEARED)
    if counts.consecutive_failures >= MAX_CONSECUTIVE_FAILURES:
        return EpisodeStatus(False, True, EndReason.TWO_CONSECUTIVE_FAILURES)
    if counts.attempts >= max_attempts:
        return EpisodeStatus(False, True, EndReason.ATTEMPT_CAP)
    return EpisodeStatus(False, False, None)


def default_attempt_cap(objects_initial: int) -> int:
    """Attempts allowed per episode when none is configured: two per object, plus two."""
    return 2 * objects_initial + 2
