"""Every shipped checkpoint (checkpoints/*.pt) is small, weights-only, loads, and has its model card."""

from __future__ import annotations

from pathlib import Path

import pytest
import torch

from estimator.model.checkpoint import load_checkpoint

REPO = Path(__file__).resolve().parents[2]
SHIPPED = sorted((REPO / "checkpoints").glob("*.pt"))
MAX_BYTES = 25 * 2**20


def test_the_shipped_checkpoints_are_there():
    assert {p.stem for p in SHIPPED} >= {"cpu_small_single", "cpu_small_prefusion", "cpu_small_crossview",
                                         "cpu_small_topdown"}


@pytest.mark.parametrize("path", SHIPPED, ids=lambda p: p.name)
def test_a_shipped_checkpoint_is_small_weights_only_and_has_a_model_card(path):
    assert path.stat().st_size <= MAX_BYTES
    payload = torch.load(path, map_location="cpu", weights_only=True)
    assert set(payload) == {"format", "config", "state_dict", "metadata"}  # no optimizer state
    card = path.with_suffix(".md")
    assert card.is_file() and card.read_text().startswith(f"# Model card: `{path.name}`")
    checkpoint = load_checkpoint(path)
    assert checkpoint.metadata["steps"] > 0 and checkpoint.metadata["command"].startswith("grasp-train ")
