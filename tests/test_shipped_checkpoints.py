"""The weights in checkpoints/ load through the same code as official weights, and match their model cards."""

from __future__ import annotations

import hashlib
import re
from pathlib import Path

import pytest

pytest.importorskip("spconv")

from grasp_bench.policies.neural.checkpoint import checkpoint_info  # noqa: E402

CHECKPOINTS = Path(__file__).resolve().parents[1] / "checkpoints"
FILES = sorted(CHECKPOINTS.glob("*/*.safetensors"))


def test_there_are_shipped_checkpoints():
    assert {p.parent.name.split("-")[0] for p in FILES} == {"gsnet", "economicgrasp", "finegrasp"}


@pytest.mark.parametrize("path", FILES, ids=lambda p: p.parent.name)
def test_shipped_checkpoint_loads_and_matches_its_card(path):
    report = checkpoint_info(path)
    assert report.loads, report
    assert report.family == path.parent.name.split("-")[0]
    card = (path.parent / "MODEL_CARD.md").read_text()
    digest = hashlib.sha256(path.read_bytes()).hexdigest()
    assert digest in card, f"{path.name}: sha256 {digest} is not the one in its MODEL_CARD.md"
    size = f"{path.stat().st_size:,}"
    assert re.search(re.escape(size) + r" B", card), f"{path.name}: size {size} B not in MODEL_CARD.md"
