"""hand-eye-calibrate writes report.html into the capture folder: result, residual plots, every view."""

from __future__ import annotations

import re

import numpy as np
import pytest
import yaml

from calibration.cli import main
from calibration.io import load_capture
from tests.report_helpers import figure_specs, full_disk_on, text_of, values


def test_mock_run_writes_a_report_with_residuals_and_every_view(calibration_capture, capsys):
    config, capture = calibration_capture
    page = (capture / "report.html").read_text()
    result = yaml.safe_load((capture / "hand_eye.yaml").read_text())
    records = load_capture(capture).records
    text = text_of(page)
    assert f"views {len(records)} captured, {result['pose_count']} used" in text
    assert f"chosen method {result['method']} (lowest score" in text
    change = re.search(r"change from the configured mount (\d+\.\d+) mm, (\d+\.\d+) deg", text)
    assert abs(float(change.group(1)) - 8.0) < 1.0 and abs(float(change.group(2)) - 1.5) < 0.2
    chosen_row = re.search(r"<tr class='chosen'><td>(\w+)</td>", page)
    assert chosen_row.group(1) == result["method"]

    residuals, reprojection = figure_specs(page)
    pairs = result["pose_count"] * (result["pose_count"] - 1) // 2
    for method, numbers in result["methods"].items():
        rot, trans = [t for t in residuals["data"] if t["name"] == method]
        assert len(values(rot["y"])) == len(values(trans["y"])) == pairs
        # The RMS of the plotted per-pair residuals is the solver's RMS.
        assert np.sqrt(np.mean(values(trans["y"]) ** 2)) == pytest.approx(
            numbers["residuals"]["translation_mm_rms"], abs=1e-3)
        assert np.sqrt(np.mean(values(rot["y"]) ** 2)) == pytest.approx(
            numbers["residuals"]["rotation_deg_rms"], abs=1e-3)
    assert len(values(reprojection["data"][0]["x"])) == len(records)  # every view was fitted
    assert reprojection["layout"]["shapes"][0]["y0"] == 1.0  # the config's max_reprojection_px
    thumbs = re.findall(r"<figure><img src='data:image/webp;base64,[^']+' alt='view (\d+)'", page)
    assert [int(i) for i in thumbs] == [r.index for r in records]
    assert len(re.findall(r"view \d+ : used ; \d+ corners, \d+ markers, reprojection \d\.\d{3} px", text)) == \
        result["pose_count"]


def test_full_disk_while_writing_the_calibration_report(calibration_capture, monkeypatch, capsys):
    config, capture = calibration_capture
    before = (capture / "report.html").read_bytes()
    full_disk_on(monkeypatch, "report.html")
    assert main(["solve", "--from", str(capture), "--config", str(config), "--dry-run"]) == 1
    out, err = capsys.readouterr()
    assert "hand-eye-calibrate: the report could not be written: [Errno 28] No space left on device" in err
    assert "report: " not in out
    assert (capture / "report.html").read_bytes() == before  # the old report stays, whole
    assert not [p.name for p in capture.iterdir() if p.name.startswith(".report.html")]
