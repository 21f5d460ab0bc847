"""Every shipped checkpoint (checkpoints/*.pt: estimators and the grasp ranker) is small, weights-only, loads,
and has its model card."""

from __future__ import annotations

from pathlib import Path

import pytest
import torch

from estimator.model.checkpoint import CHECKPOINT_FORMAT, load_checkpoint
from estimator.ranker import RANKER_FORMAT, load_ranker

REPO = Path(__file__).resolve().parents[2]
SHIPPED = sorted((REPO / "checkpoints").glob("*.pt"))
MAX_BYTES = 25 * 2**20


def test_the_shipped_checkpoints_are_there():
    assert {p.stem for p in SHIPPED} >= {"cpu_small_single", "cpu_small_prefusion", "cpu_small_crossview",
                                         "cpu_small_topdown", "grasp_ranker"}


@pytest.mark.parametrize("path", SHIPPED, ids=lambda p: p.name)
def test_a_shipped_checkpoint_is_small_weights_only_and_has_a_model_card(path):
    assert path.stat().st_size <= MAX_BYTES
    payload = torch.load(path, map_location="cpu", weights_only=True)
    assert set(payload) == {"format", "config", "state_dict", "metadata"}  # no optimizer state
    card = path.with_suffix(".md")
    assert card.is_file() and card.read_text().startswith(f"# Model card: `{path.name}`")
    if payload["format"] == RANKER_FORMAT:
        ranker = load_ranker(path)
        assert ranker.metadata["candidates"] > 0 and ranker.metadata["command"].startswith("grasp-ranker train ")
    else:
        assert payload["format"] == CHECKPOINT_FORMAT
        checkpoint = load_checkpoint(path)
        assert checkpoint.metadata["steps"] > 0 and checkpoint.metadata["command"].startswith("grasp-train ")
