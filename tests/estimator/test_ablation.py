"""benchmarks/ablation.py --quick on the mini preset: rows train with their switches, eval scores them."""

import json
import subprocess
import sys
from pathlib import Path

import yaml

from tests.estimator.mini_data import mini_root

REPO = Path(__file__).resolve().parents[2]
SCRIPT = REPO / "benchmarks" / "ablation.py"


def _run(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, str(SCRIPT), *args, "--quick", "--data", str(mini_root()),
                           "--splits", str(REPO / "configs" / "data" / "mini.yaml")],
                          capture_output=True, text=True, cwd=REPO, timeout=600)


def test_quick_rows_train_with_their_switches_and_eval_writes_the_report(tmp_path):
    out = tmp_path / "runs"
    for row in ("1", "7"):
        done = _run("train", "--row", row, "--out", str(out))
        assert done.returncode == 0, done.stderr
    baseline = yaml.safe_load((out / "row1-seed0" / "config.yaml").read_text())
    full = yaml.safe_load((out / "row7-seed0" / "config.yaml").read_text())
    switches = (baseline["model"]["fusion"], baseline["loss"]["spacon"], baseline["loss"]["dirdis"])
    assert switches == ("none", False, False)
    assert full["model"]["fusion"] == "post" and full["model"]["cross_view"]["altatt"] is True
    assert json.loads((out / "row7-seed0" / "summary.json").read_text())["step"] == 3
    again = _run("train", "--row", "1", "--out", str(out))
    assert again.returncode == 0 and "already trained" in again.stdout

    report = tmp_path / "ablation.md"
    done = _run("eval", "--out", str(out), "--split", "test_novel", "--results", str(report))
    assert done.returncode == 0, done.stderr
    text = report.read_text()
    assert "| 1 | single-view baseline | 0 |" in text and "| 7 | + AltAtt (the full model) | 0 |" in text
    assert "| 3 | + SpaCon (single-view inference) | not trained |" in text
    assert (tmp_path / "ablation_fig4.png").stat().st_size > 0 and (tmp_path / "ablation_elevation.png").exists()
    assert json.loads((out / "row7-seed0" / "eval.json").read_text())["frames"]  # cached per model


def test_eval_without_a_trained_baseline_is_one_line_and_exit_2(tmp_path):
    done = _run("eval", "--out", str(tmp_path / "empty"), "--split", "test_novel")
    assert done.returncode == 2
    assert done.stderr.strip().count("\n") == 0 and "no finished row 1" in done.stderr
