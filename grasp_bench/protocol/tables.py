"""Markdown tables in the layout of the FineGrasp real-robot tables: one row per scene, one column
per policy, cells ``successes/attempts``; then the aggregate rates."""

from __future__ import annotations

from grasp_bench.protocol.metrics import TABLE_METRICS


def results_table(columns: list[tuple[str, dict]]) -> str:
    """A Markdown table from (column label, metrics dict of ``compute_metrics``) pairs; runs of a
    grounding suite get that suite's layout (``grounding.tables``)."""
    if columns and all("grounding" in m for _, m in columns):
        from grasp_bench.grounding.tables import grounding_table

        return grounding_table(columns)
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

    for metric in TABLE_METRICS:
        lines.append(row(metric.label, lambda m, metric=metric: metric.rate(m).text()))
    return "\n".join(lines) + "\n"


def outcome_table(columns: list[tuple[str, dict]]) -> str:
    """Counts of every attempt outcome per policy: why grasps fail."""
    names = sorted({o for _, m in columns for o in m["outcomes"]})
    lines = ["| outcome | " + " | ".join(label for label, _ in columns) + " |", "|---|" + "---|" * len(columns)]
    for name in names:
        lines.append(f"| {name} | " + " | ".join(str(m["outcomes"].get(name, 0)) for _, m in columns) + " |")
    return "\n".join(lines) + "\n"
