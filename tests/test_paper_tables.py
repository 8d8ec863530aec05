"""The FineGrasp paper's real-robot tables as we store them, and `show --paper` printing ours beside them."""

from pathlib import Path

import pytest

from grasp_bench.cli import main
from grasp_bench.errors import ConfigError
from grasp_bench.protocol.paper_tables import PAPER_TABLES, paper_layout_table

RESULTS = Path(__file__).resolve().parents[1] / "results"


def _rates(suite: str) -> dict[str, tuple]:
    table = PAPER_TABLES[suite]
    out = {}
    for col in table.columns:
        done = table.completion(col)
        out[col.method] = (col.success().cell(), None if done is None else done.cell())
    return out


def test_stored_cells_add_up_to_the_rates_the_paper_prints():
    """Each table's printed totals (finegrasp_paper.tex) follow from the cells typed in paper_tables.py."""
    assert _rates("delicate") == {"GSNet": ("22/32", "1/5"), "EconomicGrasp": ("25/32", "2/5"),
                                  "FineGrasp": ("30/33", "5/5")}
    assert _rates("object-grounding") == {"EconomicGrasp": ("11/15", None), "FineGrasp": ("13/15", None)}
    assert _rates("part-grounding") == {"GSNet": ("14/25", None), "FineGrasp": ("21/25", None)}


def test_show_paper_puts_our_cells_beside_the_papers(capsys):
    assert main(["show", "--paper", str(RESULTS / "delicate" / "antipodal")]) == 0
    printed = capsys.readouterr().out
    head = "| row | antipodal | paper: GSNet (real FR3) | paper: EconomicGrasp (real FR3) | paper: FineGrasp (real FR3) |"
    assert head in printed
    assert "| 1 (delicate-0) | 17/25 | 5/6 | 6/6 | 6/6 |" in printed
    assert "| **success rate** | 84.6% (121/143) | 68.8% (22/32) | 78.1% (25/32) | 90.9% (30/33) |" in printed
    assert "| **completion rate** | 76.0% (19/25) | 20.0% (1/5) | 40.0% (2/5) | 100.0% (5/5) |" in printed
    assert "| **declutter rate** | 80.7% (121/150) | n/r | n/r | n/r |" in printed


def test_show_paper_on_a_grounding_suite_uses_its_prompts(capsys):
    assert main(["show", "--paper", str(RESULTS / "part_grounding" / "oracle")]) == 0
    printed = capsys.readouterr().out
    assert "| Handle of the cup (part-grounding-1) |" in printed
    assert "| **success rate** |" in printed and "84.0% (21/25)" in printed


def test_show_paper_refuses_mixed_suites_and_suites_the_paper_lacks(capsys):
    mixed = [str(RESULTS / "delicate" / "antipodal"), str(RESULTS / "part_grounding" / "oracle")]
    code = main(["show", "--paper", *mixed])
    assert code != 0
    assert "different suites (delicate, part-grounding)" in capsys.readouterr().err
    with pytest.raises(ConfigError, match="reports real-robot tables for the suites delicate, object-grounding"):
        paper_layout_table("delicate-sapien", [])
