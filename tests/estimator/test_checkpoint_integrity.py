"""Checkpoints that must not load: empty, truncated, random bytes, NaN or inf weights (a clear CheckpointError)."""

from __future__ import annotations

from pathlib import Path

import pytest
import torch

from estimator.model.checkpoint import CheckpointError, load_checkpoint, save_checkpoint
from estimator.model.config import load_estimator_config
from estimator.model.network import CrossViewGraspNet

TINY = Path(__file__).resolve().parents[2] / "configs/estimator/tiny.yaml"


@pytest.fixture(scope="module")
def saved(tmp_path_factory) -> Path:
    cfg = load_estimator_config(TINY)
    torch.manual_seed(0)
    return save_checkpoint(tmp_path_factory.mktemp("ckpt") / "good.pt", CrossViewGraspNet(cfg.model), cfg)


@pytest.mark.parametrize("damage", ["empty", "truncated", "random"])
def test_damaged_files_raise_checkpoint_error_naming_the_file(saved, tmp_path, damage):
    data = saved.read_bytes()
    content = {"empty": b"", "truncated": data[: len(data) // 2],
               "random": torch.randint(0, 256, (4096,), generator=torch.Generator().manual_seed(1),
                                       dtype=torch.uint8).numpy().tobytes()}[damage]
    path = tmp_path / f"{damage}.pt"
    path.write_bytes(content)
    with pytest.raises(CheckpointError, match=str(path)):
        load_checkpoint(path)


@pytest.mark.parametrize("bad", [float("nan"), float("inf")])
def test_non_finite_weights_are_refused_at_load(saved, tmp_path, bad):
    payload = torch.load(saved, weights_only=True)
    key = next(k for k, v in payload["state_dict"].items() if v.is_floating_point() and v.numel() > 1)
    payload["state_dict"][key].view(-1)[1] = bad
    path = tmp_path / "diverged.pt"
    torch.save(payload, path)
    with pytest.raises(CheckpointError, match=rf"{path}: 1 weight tensor\(s\) hold NaN or inf: {key}"):
        load_checkpoint(path)


def test_non_finite_weights_are_not_saved(tmp_path):
    cfg = load_estimator_config(TINY)
    model = CrossViewGraspNet(cfg.model)
    with torch.no_grad():
        next(p for p in model.parameters() if p.numel() > 1).view(-1)[0] = float("nan")
    with pytest.raises(CheckpointError, match="NaN or inf"):
        save_checkpoint(tmp_path / "m.pt", model, cfg)
    assert not any(tmp_path.iterdir())
