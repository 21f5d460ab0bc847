"""The report pages in a real browser (headless Chromium): no JavaScript error, and the 3D view renders.

Chromium is the Debian package ``chromium``, which ``make setup`` installs; the test is skipped only
where it is not installed (a machine where setup could not install it).
"""

from __future__ import annotations

import json
import shutil

import cv2
import numpy as np
import pytest

from calibration.report import REPORT_FILE
from estimator.training_report import write_training_report
from robot_app.report import AUX_COLOUR, CHOSEN_COLOUR, REF_COLOUR, write_index
from tests.browser import Browser, find_chromium
from tests.estimator.test_training_report import write_metrics

pytestmark = pytest.mark.skipif(
    find_chromium() is None,
    reason="chromium is not installed (make setup installs the Debian package chromium; it could not here)")

FIRST_PLOT_RECT = ("JSON.stringify((r => [r.left, r.top, r.width, r.height])"
                   "(document.querySelector('div.plot').getBoundingClientRect()))")
CANVASES = "document.querySelectorAll('div.plot canvas').length"


@pytest.fixture(scope="module")
def browser():
    with Browser(width=1280, height=1700) as b:
        yield b


def pixels_near(image_bgr: np.ndarray, hex_rgb: str, tolerance: float = 40.0) -> int:
    rgb = np.array([int(hex_rgb[i:i + 2], 16) for i in (1, 3, 5)], dtype=np.float64)
    return int(np.sum(np.linalg.norm(image_bgr[..., ::-1].astype(np.float64) - rgb, axis=2) < tolerance))


def test_run_report_renders_its_3d_view_without_errors(browser, report_run):
    result = browser.open((report_run / "report.html").as_uri(),
                          evaluate={"rect": FIRST_PLOT_RECT, "canvases": CANVASES})
    assert result.errors == []
    assert result.plot_states and result.plot_states[0] == "rendered", result.plot_states
    assert result.evaluate["canvases"] > 0  # WebGL drew into canvases
    shot = cv2.imdecode(np.frombuffer(result.screenshot_png, np.uint8), cv2.IMREAD_COLOR)
    x, y, w, h = (int(round(v)) for v in json.loads(result.evaluate["rect"]))
    assert y + h <= shot.shape[0], "the first 3D view is not in the screenshot"
    view = shot[y + 2: y + h - 2, x + 2: x + w - 2]
    not_white = np.mean(np.any(view < 235, axis=2))
    assert not_white > 0.02, f"3D view is blank ({100 * not_white:.2f} % non-white pixels)"
    # Both clouds and the chosen grasp are on screen, each in its own colour.
    assert pixels_near(view, REF_COLOUR) > 200 and pixels_near(view, AUX_COLOUR) > 200
    assert pixels_near(view, CHOSEN_COLOUR) > 30


def test_index_training_and_calibration_pages_have_no_errors(browser, report_run, calibration_capture, tmp_path):
    root = tmp_path / "runs"
    shutil.copytree(report_run, root / "20260101-120000")
    write_index(root)
    train = tmp_path / "train"
    train.mkdir()
    write_metrics(train, steps=600)
    write_training_report(train)
    pages = {"index": root / "index.html", "training": train / "report.html",
             "calibration": calibration_capture[1] / REPORT_FILE}
    for name, page in pages.items():
        result = browser.open(page.as_uri())
        assert result.errors == [], name
        assert all(state == "rendered" for state in result.plot_states), (name, result.plot_states)
        assert name == "index" or result.plot_states, name  # the plots in view were checked
