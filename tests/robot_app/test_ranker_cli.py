"""grasp-ranker: candidates labelled in the analytic mock, a ranker trained on them, the app ordering by it."""

from __future__ import annotations

import numpy as np
import pytest
import yaml

from estimator.ranker import GraspRanker, RankerConfig, load_ranker
from robot_app.cli import main as clutter_main
from robot_app.ranker_cli import main
from robot_app.runlog import read_events
from tests.robot_app.app_helpers import demo_data


def _sampler_config(tmp_path, **selection) -> str:
    data = demo_data()
    data["estimator"] = {"type": "model_free"}
    data["mock"]["scene"]["num_objects"] = 2
    data["selection"] = selection or data["selection"]
    data["run_root"] = str(tmp_path / "runs")
    path = tmp_path / "app.yaml"
    path.write_text(yaml.safe_dump(data))
    return str(path)


def test_collect_train_and_run_with_the_ranker(tmp_path, capsys):
    config, data = _sampler_config(tmp_path), tmp_path / "data"
    assert main(["collect", "--config", config, "--seeds", "5-6", "--objects", "seen", "--out", str(data)]) == 0
    files = sorted(p.name for p in data.iterdir())
    assert files == ["seed_5.npz", "seed_6.npz"]
    with np.load(data / "seed_5.npz") as f:
        n = len(f["held"])
        assert n > 0 and f["held"].dtype == bool
        assert f["grid"].shape == (n, 4, *RankerConfig().shape) and f["scalars"].shape == (n, 3)
        assert np.all(np.diff(f["cycle"]) >= 0)
    capsys.readouterr()
    assert main(["collect", "--config", config, "--seeds", "5-6", "--out", str(data)]) == 0
    assert "2 of 2 seeds already in" in capsys.readouterr().out  # nothing is collected twice

    out = tmp_path / "ranker.pt"
    assert main(["train", "--data", str(data), "--out", str(out), "--epochs", "2", "--val-fraction", "0.5"]) == 0
    text = capsys.readouterr().out
    assert "epoch   2" in text and "val top-1" in text
    ranker = load_ranker(out)
    assert ranker.metadata["seeds"] == [5, 6, 2] and len(ranker.metadata["val_seeds"]) == 1
    assert ranker.metadata["command"] == f"grasp-ranker train --data {data} --out {out} --epochs 2 --val-fraction 0.5"
    assert [row["epoch"] for row in ranker.metadata["history"]] == [1, 2]
    # Fine-tuning from it: its own validation first, the checkpoint says where it started.
    tuned = tmp_path / "tuned.pt"
    assert main(["train", "--data", str(data), "--out", str(tuned), "--epochs", "1", "--val-fraction", "0.5",
                 "--init", str(out)]) == 0
    assert "epoch   0  (--init as it is)  val loss" in capsys.readouterr().out
    assert load_ranker(tuned).metadata["init"] == str(out)
    assert main(["train", "--data", str(data), "--out", str(tuned), "--init", str(tmp_path / "none.pt")]) == 2
    assert "none.pt" in capsys.readouterr().err
    # Several folders train as one; a seed in two of them is refused.
    more = tmp_path / "more"
    assert main(["collect", "--config", config, "--seeds", "7", "--objects", "seen", "--out", str(more)]) == 0
    assert main(["train", "--data", str(data), str(more), "--out", str(out), "--epochs", "1"]) == 0
    assert load_ranker(out).metadata["seeds"] == [5, 7, 3]
    (more / "seed_5.npz").write_bytes((data / "seed_5.npz").read_bytes())
    capsys.readouterr()
    assert main(["train", "--data", str(data), str(more), "--out", str(out)]) == 2
    assert f"seed 5 is in both {data} and {more}" in capsys.readouterr().err

    # Scored on collected cycles, beside itself: the same numbers, no difference.
    assert main(["eval", "--ranker", str(out), str(out), "--data", str(more), "--threads", "1"]) == 0
    text = capsys.readouterr().out
    rows = [line for line in text.splitlines() if line.startswith(f"| {out} |")]
    assert len(rows) == 2
    cells = [row.split(" | ") for row in rows]
    assert cells[0][2] == "" and cells[1][2] == "+0.0 +- 0.0"  # the paired difference
    assert cells[0][:2] + cells[0][3:] == cells[1][:2] + cells[1][3:]
    assert text.count("calibration of") == 2 and "cycles of 2 seeds" in text and "nan" not in text
    assert main(["eval", "--ranker", str(out), "--data", str(more), "--symmetric"]) == 0
    assert "averaged over the four symmetric copies" in capsys.readouterr().out

    ranked = _sampler_config(tmp_path, ranker=str(out))
    assert clutter_main(["--config", ranked, "--seed", "5", "--run-dir", str(tmp_path / "run")]) in (0, 1)
    events = [e for e in read_events(tmp_path / "run" / "events.jsonl") if e["kind"] == "candidates"]
    assert events and all(e["ranked_by"] == "ranker" for e in events)


def test_bad_ranker_commands_name_the_problem(tmp_path, capsys):
    assert main(["train", "--data", str(tmp_path), "--out", str(tmp_path / "r.pt")]) == 2
    assert "no seed_<N>.npz files in" in capsys.readouterr().err
    np.savez(tmp_path / "seed_1.npz", held=np.zeros(3, bool))
    assert main(["train", "--data", str(tmp_path), "--out", str(tmp_path / "r.pt")]) == 2
    assert "seed_1.npz: missing array(s) grid, scalars, cycle" in capsys.readouterr().err
    assert main(["train", "--data", str(tmp_path), "--out", str(tmp_path / "r.pt"), "--val-fraction", "1"]) == 2
    assert "--val-fraction must be in [0, 1)" in capsys.readouterr().err
    assert main(["train", "--data", str(tmp_path), "--out", str(tmp_path / "r.pt"), "--lr", "nan"]) == 2
    assert "--lr must be a positive number, got nan" in capsys.readouterr().err
    # counts are checked by argparse, as in the other commands: usage, one line, exit 2
    for command, flag, value, message in (("train", "--batch", "1", "argument --batch: must be >= 2, got 1"),
                                          ("train", "--epochs", "0", "argument --epochs: must be >= 1, got 0"),
                                          ("train", "--threads", "-1", "argument --threads: must be >= 1, got -1"),
                                          ("eval", "--threads", "0", "argument --threads: must be >= 1, got 0")):
        with pytest.raises(SystemExit) as exc:
            main([command, "--data", str(tmp_path), "--out" if command == "train" else "--ranker",
                  str(tmp_path / "r.pt"), flag, value])
        assert exc.value.code == 2
        assert message in capsys.readouterr().err
    # grids of another shape than the ranker's
    bad = tmp_path / "bad"
    bad.mkdir()
    np.savez(bad / "seed_1.npz", grid=np.zeros((3, 4, 2, 2, 2), np.float16), scalars=np.zeros((3, 3), np.float32),
             held=np.zeros(3, bool), cycle=np.zeros(3, np.int64))
    ranker = GraspRanker.create().save(tmp_path / "r.pt")
    shapes = f"hold grids of shape (4, 2, 2, 2), {{}} expects (4, {', '.join(map(str, RankerConfig().shape))})"
    assert main(["eval", "--ranker", str(ranker), "--data", str(bad)]) == 2
    assert shapes.format(ranker) in capsys.readouterr().err
    assert main(["train", "--data", str(bad), "--out", str(tmp_path / "r2.pt")]) == 2
    assert shapes.format("the ranker") in capsys.readouterr().err
    assert main(["eval", "--ranker", str(tmp_path / "none.pt"), "--data", str(tmp_path)]) == 2
    assert "none.pt" in capsys.readouterr().err
    assert main(["collect", "--config", _sampler_config(tmp_path), "--seeds", "9-3", "--out", str(tmp_path)]) == 2
    assert "seeds '9-3' name no seed" in capsys.readouterr().err
