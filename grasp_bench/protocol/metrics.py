"""Metrics recomputed from the raw rows of episodes.jsonl (never from anything else).

Definitions (FineGrasp real-robot protocol; VGN/GIGA for the declutter rate):
- success_rate: successful grasps / attempts, over all scenes and seeds;
- completion_rate: episodes whose table was fully cleared / episodes;
- declutter_rate: objects removed by successful grasps / objects present after the drop;
- per size class (small < 4 cm, medium 4-7 cm, large 7-10 cm graspable width): objects of that
  class removed by successful grasps / objects of that class present (``small_object_success`` is
  the small-class value).
"""

from __future__ import annotations

from collections import defaultdict
from dataclasses import dataclass

from grasp_bench.scene.object_set import SIZE_CLASSES


@dataclass(frozen=True)
class Rate:
    """A count ratio; ``value`` is None when the denominator is 0."""

    numerator: int
    denominator: int

    @property
    def value(self) -> float | None:
        return self.numerator / self.denominator if self.denominator else None

    def to_dict(self) -> dict:
        return {"numerator": self.numerator, "denominator": self.denominator, "value": self.value}

    def cell(self) -> str:
        return f"{self.numerator}/{self.denominator}"

    def percent(self) -> str:
        return "n/a" if self.value is None else f"{100 * self.value:.1f}%"


def split_rows(rows: list[dict]) -> tuple[list[dict], list[dict]]:
    """(attempt rows, episode rows) of a run."""
    return [r for r in rows if r.get("kind") == "attempt"], [r for r in rows if r.get("kind") == "episode"]


def compute_metrics(rows: list[dict]) -> dict:
    """All headline metrics and the per-scene cells, from the raw rows of one run."""
    attempts, episodes = split_rows(rows)
    successes = sum(1 for a in attempts if a["outcome"] == "success")
    cleared = sum(1 for e in episodes if e["cleared"])
    present = sum(e["objects_initial"] for e in episodes)
    removed = sum(e["objects_removed_by_success"] for e in episodes)
    per_class_present: dict[str, int] = defaultdict(int)
    per_class_removed: dict[str, int] = defaultdict(int)
    for e in episodes:
        for cls, n in e["size_classes_present"].items():
            per_class_present[cls] += n
        for cls, n in e["size_classes_removed"].items():
            per_class_removed[cls] += n
    per_scene: dict[str, dict] = {}
    for e in episodes:
        cell = per_scene.setdefault(e["scene_name"], {"successes": 0, "attempts": 0, "episodes": 0, "cleared": 0})
        cell["successes"] += e["successes"]
        cell["attempts"] += e["attempts"]
        cell["episodes"] += 1
        cell["cleared"] += int(e["cleared"])
    outcomes: dict[str, int] = defaultdict(int)
    for a in attempts:
        outcomes[a["outcome"]] += 1
    size = {cls: Rate(per_class_removed[cls], per_class_present[cls]) for cls in SIZE_CLASSES}
    return {
        "success_rate": Rate(successes, len(attempts)).to_dict(),
        "completion_rate": Rate(cleared, len(episodes)).to_dict(),
        "declutter_rate": Rate(removed, present).to_dict(),
        "small_object_success": size["small"].to_dict(),
        "size_class_success": {cls: r.to_dict() for cls, r in size.items()},
        "outcomes": dict(sorted(outcomes.items())),
        "per_scene": dict(sorted(per_scene.items())),
        "episodes": len(episodes),
        "attempts": len(attempts),
    }
