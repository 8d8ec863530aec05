"""Markdown tables in the layout of the FineGrasp real-robot tables: one row per scene, one column
per policy, cells ``successes/attempts``; then the aggregate rates."""

from __future__ import annotations

from grasp_bench.protocol.metrics import SIZE_CLASSES, Rate


def _rate(d: dict) -> Rate:
    return Rate(d["numerator"], d["denominator"])


def results_table(columns: list[tuple[str, dict]]) -> str:
    """A Markdown table from (column label, metrics dict of ``compute_metrics``) pairs."""
    labels = [label for label, _ in columns]
    scenes = sorted({s for _, m in columns for s in m["per_scene"]})
    lines = ["| scene | " + " | ".join(labels) + " |", "|---|" + "---|" * len(labels)]
    for scene in scenes:
        cells = []
        for _, m in columns:
            c = m["per_scene"].get(scene)
            cells.append("-" if c is None else f"{c['successes']}/{c['attempts']}")
        lines.append(f"| {scene} | " + " | ".join(cells) + " |")

    def row(title: str, pick) -> str:
        return f"| **{title}** | " + " | ".join(pick(m) for _, m in columns) + " |"

    lines.append(row("success rate", lambda m: f"{_rate(m['success_rate']).percent()} ({_rate(m['success_rate']).cell()})"))
    lines.append(row("completion rate", lambda m: f"{_rate(m['completion_rate']).percent()} ({_rate(m['completion_rate']).cell()})"))
    lines.append(row("declutter rate", lambda m: f"{_rate(m['declutter_rate']).percent()} ({_rate(m['declutter_rate']).cell()})"))
    for cls in SIZE_CLASSES:
        lines.append(row(f"{cls} objects removed", lambda m, c=cls: (
            f"{_rate(m['size_class_success'][c]).percent()} ({_rate(m['size_class_success'][c]).cell()})")))
    return "\n".join(lines) + "\n"


def outcome_table(columns: list[tuple[str, dict]]) -> str:
    """Counts of every attempt outcome per policy: why grasps fail."""
    names = sorted({o for _, m in columns for o in m["outcomes"]})
    lines = ["| outcome | " + " | ".join(label for label, _ in columns) + " |", "|---|" + "---|" * len(columns)]
    for name in names:
        lines.append(f"| {name} | " + " | ".join(str(m["outcomes"].get(name, 0)) for _, m in columns) + " |")
    return "\n".join(lines) + "\n"
