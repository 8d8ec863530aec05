"""The FineGrasp paper's real-robot results, and our results printed beside them in the paper's layout.

Source: the FineGrasp paper (``shared/research/finegrasp_paper.tex``), its real-FR3 tables: delicate objects
(``tab:DelicateObjects``, 5 scenes x 6 objects, one clearing trial per scene), object grounding
(``tab:ObjectgroundingGrasp``, 3 trials per scene) and part grounding (``tab:PartGroundingGrasp``, 5 trials
per object). Each cell is ``successes/attempts`` as printed there; the paper's success and completion rates
follow from the cells (a delicate scene is complete when all 6 objects were removed), which
``tests/test_paper_tables.py`` checks. The paper's prose swaps the GSNet and EconomicGrasp figures of the
delicate table; the table is taken as the source.

Our scenes are matched to the paper's by index only. Our part- and object-grounding suites use the paper's
prompts in the paper's order; our delicate scenes are our own piles of 6 of our 18 objects, not the paper's
(its scenes are photographs, not specified object lists). So per-scene rows are side by side for layout, not
for a per-scene comparison; the rates are what compare.
"""

from __future__ import annotations

from dataclasses import dataclass

from grasp_bench.errors import ConfigError
from grasp_bench.protocol.metrics import TABLE_METRICS, Rate

__all__ = ["PAPER_TABLES", "PaperColumn", "PaperTable", "paper_layout_table"]


@dataclass(frozen=True)
class PaperColumn:
    """One method's column of a paper table: per-row (successes, attempts), in the paper's row order."""

    method: str
    cells: tuple[tuple[int, int], ...]

    def success(self) -> Rate:
        """Successes over attempts (or trials) summed over the rows."""
        return Rate(sum(s for s, _ in self.cells), sum(a for _, a in self.cells))


@dataclass(frozen=True)
class PaperTable:
    """One real-robot table of the paper: its rows (prompts where it has them) and method columns."""

    label: str  # the paper's LaTeX label
    rows: tuple[str, ...]
    columns: tuple[PaperColumn, ...]
    objects_per_scene: int | None = None  # delicate table: a scene is complete when all were removed

    def completion(self, column: PaperColumn) -> Rate | None:
        """Scenes cleared over scenes, where the table has clearing trials (the delicate table)."""
        if self.objects_per_scene is None:
            return None
        return Rate(sum(s == self.objects_per_scene for s, _ in column.cells), len(column.cells))


PAPER_TABLES: dict[str, PaperTable] = {
    "delicate": PaperTable(
        label="tab:DelicateObjects", rows=("1", "2", "3", "4", "5"), objects_per_scene=6,
        columns=(PaperColumn("GSNet", ((5, 6), (5, 6), (6, 8), (2, 6), (4, 6))),
                 PaperColumn("EconomicGrasp", ((6, 6), (5, 6), (4, 6), (4, 6), (6, 8))),
                 PaperColumn("FineGrasp", ((6, 6), (6, 7), (6, 6), (6, 6), (6, 8))))),
    "object-grounding": PaperTable(
        label="tab:ObjectgroundingGrasp",
        rows=("Orange duck", "Green box", "globe", "Lip balm", "Metal workpiece"),
        columns=(PaperColumn("EconomicGrasp", ((3, 3), (3, 3), (2, 3), (0, 3), (3, 3))),
                 PaperColumn("FineGrasp", ((3, 3), (3, 3), (2, 3), (2, 3), (3, 3))))),
    "part-grounding": PaperTable(
        label="tab:PartGroundingGrasp",
        rows=("Cap of the hand cream", "Handle of the cup", "Arm of the crane", "Head of the tiger",
              "Left handle of the pliers"),
        columns=(PaperColumn("GSNet", ((0, 5), (5, 5), (4, 5), (4, 5), (1, 5))),
                 PaperColumn("FineGrasp", ((4, 5), (3, 5), (5, 5), (5, 5), (4, 5))))),
}


def _scene_index(name: str) -> int | None:
    tail = name.rpartition("-")[2]
    return int(tail) if tail.isdigit() else None


def paper_layout_table(suite: str, columns: list[tuple[str, dict]]) -> str:
    """Markdown: our columns (label, ``compute_metrics`` dict) and the paper's real-FR3 columns of ``suite``'s
    table, one row per scene (our scene i beside the paper's row i + 1), then the rates. Rates the paper does
    not report read ``n/r``."""
    table = PAPER_TABLES.get(suite)
    if table is None:
        raise ConfigError(f"--paper: the FineGrasp paper reports real-robot tables for the suites "
                          f"{', '.join(PAPER_TABLES)}; these results ran suite {suite!r}. Drop --paper, or "
                          f"show results of one of those suites")
    grounding = [m.get("grounding") for _, m in columns]
    if suite != "delicate" and any(g is None for g in grounding):
        raise ConfigError(f"--paper: suite {suite!r} is a grounding suite but a column has no grounding metrics; "
                          f"rerun it with `grasp-bench evaluate --suite {suite}`")
    labels = [label for label, _ in columns] + [f"paper: {c.method} (real FR3)" for c in table.columns]
    lines = [f"In the layout of the FineGrasp paper's real-robot table `{table.label}`; the paper's columns are "
             f"its printed cells. Rows are matched by index only (see `grasp_bench/protocol/paper_tables.py`).", "",
             "| row | " + " | ".join(labels) + " |", "|---|" + "---|" * len(labels)]
    ours_per_row = [{_scene_index(name): (name, cell) for name, cell in (g or m)["per_scene"].items()}
                    for (_, m), g in zip(columns, grounding)]
    for i, row in enumerate(table.rows):
        cells, names = [], set()
        for by_index, g in zip(ours_per_row, grounding):
            if i not in by_index:
                cells.append("-")
                continue
            name, c = by_index[i]
            names.add(name)
            cells.append(f"{c['successes']}/{c['trials' if g is not None else 'attempts']}")
        cells += [f"{s}/{a}" for s, a in (col.cells[i] for col in table.columns)]
        ours = f" ({', '.join(sorted(names))})" if names else ""
        lines.append(f"| {row}{ours} | " + " | ".join(cells) + " |")
    if suite == "delicate":
        for metric in TABLE_METRICS:
            paper = {"success_rate": lambda col: col.success().text(),
                     "completion_rate": lambda col: table.completion(col).text()}.get(metric.name)
            ours = [metric.rate(m).text() for _, m in columns]
            theirs = [paper(col) if paper else "n/r" for col in table.columns]
            lines.append(f"| **{metric.label}** | " + " | ".join(ours + theirs) + " |")
    else:
        ours = [Rate.from_dict(g["success_rate"]).text() for g in grounding]
        lines.append("| **success rate** | " + " | ".join(ours + [c.success().text() for c in table.columns]) + " |")
        failures = [str(g["grounding_failures"]) for g in grounding] + ["n/r"] * len(table.columns)
        lines.append("| grounding failures (excluded) | " + " | ".join(failures) + " |")
    return "\n".join(lines) + "\n"
