"""The metric table, and the metrics recomputed from the raw rows of episodes.jsonl (never from anything else).

Every rate is a ratio of counts summed over finished episodes (FineGrasp real-robot protocol; VGN/GIGA
for the declutter rate). :data:`METRICS` names each one with its numerator and denominator, read from one
episode row; the summary, ``grasp-bench show`` and ``grasp-bench compare`` all count through it:
- success_rate: successful grasps / attempts, over all scenes and seeds;
- completion_rate: episodes whose table was fully cleared / episodes;
- declutter_rate: objects removed by successful grasps / objects present after the drop;
- small_object_success: small objects removed by successful grasps / small objects present;
- per size class (:data:`SIZE_CLASS_METRICS`; small < 4 cm, medium 4-7 cm, large 7-10 cm graspable
  width): objects of that class removed by successful grasps / objects of that class present.
Rows of an episode that never finished (a run that crashed mid-episode) count in no rate: ``--resume``
replays that episode from its start, so the finished run counts it once.
"""

from __future__ import annotations

from collections import defaultdict
from collections.abc import Callable
from dataclasses import dataclass

from grasp_bench.scene.object_set import SIZE_CLASSES

__all__ = ["METRICS", "SIZE_CLASS_METRICS", "TABLE_METRICS", "Metric", "Rate", "compute_metrics", "split_rows"]


@dataclass(frozen=True)
class Rate:
    """A count ratio; ``value`` is None when the denominator is 0."""

    numerator: int
    denominator: int

    @property
    def value(self) -> float | None:
        return self.numerator / self.denominator if self.denominator else None

    @classmethod
    def from_dict(cls, d: dict) -> Rate:
        return cls(d["numerator"], d["denominator"])

    def to_dict(self) -> dict:
        return {"numerator": self.numerator, "denominator": self.denominator, "value": self.value}

    def cell(self) -> str:
        return f"{self.numerator}/{self.denominator}"

    def percent(self) -> str:
        return "n/a" if self.value is None else f"{100 * self.value:.1f}%"

    def text(self) -> str:
        """``"84.6% (121/143)"``, or ``"n/a (0/0)"``: how every table writes a rate."""
        return f"{self.percent()} ({self.cell()})"


@dataclass(frozen=True)
class Metric:
    """One rate of the benchmark: what it counts and where a run's metrics dict keeps it."""

    name: str
    """Identifier (``--fail-if-worse NAME``), the last part of ``key``."""
    key: tuple[str, ...]
    """Path of the rate in the dict of :func:`compute_metrics` (and summary.json's ``metrics``)."""
    label: str
    """Row title in the Markdown tables."""
    numerator: str
    """What the numerator counts, in words."""
    denominator: str
    """What the denominator counts, in words."""
    count: Callable[[dict], tuple[int, int]]
    """(numerator, denominator) contributed by one finished-episode row of episodes.jsonl."""

    def rate(self, metrics: dict) -> Rate:
        """This metric's Rate from a metrics dict of :func:`compute_metrics`."""
        value = metrics
        for part in self.key:
            value = value[part]
        return Rate.from_dict(value)


def _size_class_count(cls: str) -> Callable[[dict], tuple[int, int]]:
    return lambda e: (int(e["size_classes_removed"].get(cls, 0)), int(e["size_classes_present"].get(cls, 0)))


SIZE_CLASS_METRICS = tuple(
    Metric(cls, ("size_class_success", cls), f"{cls} objects removed", f"{cls} objects removed by successful grasps",
           f"{cls} objects present after the drop", _size_class_count(cls))
    for cls in SIZE_CLASSES
)
"""One rate per size class, in SIZE_CLASSES order (summary.json: ``metrics.size_class_success.CLASS``)."""

METRICS = (
    Metric("success_rate", ("success_rate",), "success rate", "successful grasps", "attempts",
           lambda e: (int(e["successes"]), int(e["attempts"]))),
    Metric("completion_rate", ("completion_rate",), "completion rate", "episodes whose table was cleared",
           "episodes", lambda e: (int(bool(e["cleared"])), 1)),
    Metric("declutter_rate", ("declutter_rate",), "declutter rate", "objects removed by successful grasps",
           "objects present after the drop",
           lambda e: (int(e["objects_removed_by_success"]), int(e["objects_initial"]))),
    Metric("small_object_success", ("small_object_success",), "small-object success",
           "small objects removed by successful grasps", "small objects present after the drop",
           _size_class_count("small")),
)
"""The headline rates, in report order: summary.json's top-level rates and what ``compare`` compares."""

TABLE_METRICS = (*METRICS[:3], *SIZE_CLASS_METRICS)
"""Rows of the results table under the per-scene cells (small_object_success is its ``small`` row)."""


def split_rows(rows: list[dict]) -> tuple[list[dict], list[dict]]:
    """(attempt rows, episode rows) of a run."""
    return [r for r in rows if r.get("kind") == "attempt"], [r for r in rows if r.get("kind") == "episode"]


def _total(m: Metric, episodes: list[dict]) -> Rate:
    num = den = 0
    for e in episodes:
        n, d = m.count(e)
        num, den = num + n, den + d
    return Rate(num, den)


def compute_metrics(rows: list[dict]) -> dict:
    """Every rate of the metric table, the per-scene cells and the outcome counts, from the raw rows of one run."""
    attempts, episodes = split_rows(rows)
    out: dict = {}
    for m in (*METRICS, *SIZE_CLASS_METRICS):
        *parents, leaf = m.key
        node = out
        for part in parents:
            node = node.setdefault(part, {})
        node[leaf] = _total(m, episodes).to_dict()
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
    if any("prompt" in e for e in episodes):  # a grounding suite: its own table (grounding.tables)
        from grasp_bench.grounding.tables import grounding_metrics

        out["grounding"] = grounding_metrics(episodes)
    return {
        **out,
        "outcomes": dict(sorted(outcomes.items())),
        "per_scene": dict(sorted(per_scene.items())),
        "episodes": len(episodes),
        "attempts": len(attempts),
    }
