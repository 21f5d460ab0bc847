"""clutter-removal on bad input: one line naming the flag, file or key, exit 2, no traceback, nothing moved."""

from __future__ import annotations

from pathlib import Path

import pytest
import torch
import yaml

from estimator.model.checkpoint import save_checkpoint
from estimator.model.config import load_estimator_config
from estimator.model.network import CrossViewGraspNet
from robot_app.cli import main
from tests.robot_app.app_helpers import DEMO, REPO, demo_data


def _learned(tmp_path: Path, checkpoint: Path) -> Path:
    data = demo_data()
    data["estimator"] = {"type": "learned", "checkpoint": str(checkpoint)}
    path = tmp_path / "learned.yaml"
    path.write_text(yaml.safe_dump(data))
    return path


@pytest.mark.parametrize(("argv", "message"), [
    (["--max-attempts", "abc"], "argument --max-attempts: expected an integer, got 'abc'"),
    (["--max-attempts", "0"], "argument --max-attempts: must be >= 1, got 0"),
    (["--seed", "-1"], "argument --seed: must be >= 0, got -1"),
])
def test_bad_flags_name_the_flag(argv, message, capsys):
    with pytest.raises(SystemExit) as exit_:
        main(["--config", str(DEMO), *argv])
    assert exit_.value.code == 2 and message in capsys.readouterr().err


def test_a_binary_config_file_is_named(tmp_path, capsys):
    path = tmp_path / "app.yaml"
    path.write_bytes(bytes(range(256)))
    assert main(["--config", str(path)]) == 2
    err = capsys.readouterr().err
    assert err.startswith(f"clutter-removal: config error: {path}: not a YAML text file") and err.count("\n") == 1


@pytest.fixture(scope="module")
def good_checkpoint(tmp_path_factory) -> Path:
    cfg = load_estimator_config(REPO / "configs" / "estimator" / "tiny.yaml")
    return save_checkpoint(tmp_path_factory.mktemp("ckpt") / "tiny.pt", CrossViewGraspNet(cfg.model), cfg)


@pytest.mark.parametrize("damage", ["empty", "truncated", "random", "nan"])
def test_a_damaged_checkpoint_is_a_config_error_naming_it(tmp_path, capsys, good_checkpoint, damage):
    path = tmp_path / "model.pt"
    data = good_checkpoint.read_bytes()
    if damage == "nan":
        payload = torch.load(good_checkpoint, weights_only=True)
        next(v for v in payload["state_dict"].values() if v.is_floating_point()).view(-1)[0] = float("nan")
        torch.save(payload, path)
    else:
        path.write_bytes({"empty": b"", "truncated": data[: len(data) // 3], "random": bytes(range(256)) * 64}[damage])
    run_dir = tmp_path / "run"
    assert main(["--config", str(_learned(tmp_path, path)), "--run-dir", str(run_dir)]) == 2
    err = capsys.readouterr().err
    assert err.startswith(f"clutter-removal: config error: {path}") and err.count("\n") == 1, err
    assert "NaN or inf" in err if damage == "nan" else "cannot read as a torch checkpoint" in err
    assert not (run_dir / "frames").exists() or not any((run_dir / "frames").iterdir())  # nothing captured


def test_a_damaged_ranker_is_a_config_error_naming_it(tmp_path, capsys):
    path = tmp_path / "ranker.pt"
    path.write_bytes(bytes(range(256)) * 64)
    data = demo_data()
    data["estimator"] = {"type": "model_free"}
    data["selection"] = {"ranker": str(path)}
    config = tmp_path / "ranked.yaml"
    config.write_text(yaml.safe_dump(data))
    assert main(["--config", str(config), "--run-dir", str(tmp_path / "run")]) == 2
    err = capsys.readouterr().err
    assert err.startswith(f"clutter-removal: config error: {path}: cannot read as a torch checkpoint"), err
    assert err.count("\n") == 1
