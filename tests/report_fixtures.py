"""Session fixtures of the report tests (a run and a calibration take a while on 2 cores): one mock
clutter-removal run and one mock calibration, each made once and shared by the tests that read them.
Imports are inside the fixtures: every test session loads this plugin (tests/conftest.py)."""

from __future__ import annotations

from pathlib import Path

import pytest

TOO_WIDE_M = 0.2  # wider than the AG-95 opens: SELECT rejects it


@pytest.fixture(scope="session")
def report_run(tmp_path_factory) -> Path:
    """A finished mock run folder: one cube, depth noise on; cycle 0 rejects a too-wide grasp (the
    estimator's best) and picks the cube with the next one, cycle 1 finds the table clear."""
    from estimator.geometry import viewpoint_to_rotation
    from estimator.grasp import GraspSet
    from robot_app.session import open_session
    from tests.robot_app.app_helpers import TopObjectEstimator, app_config, cube_scene

    tmp = tmp_path_factory.mktemp("report_run")
    cfg = app_config(tmp, scene_file=cube_scene(tmp / "scene.json"), noise=True)
    wide = GraspSet.create(score=[0.9], width=TOO_WIDE_M, rotation=viewpoint_to_rotation([[0.0, 0.0, 1.0]], [0.0]),
                           translation=[[0.0, 0.0, 0.55]], depth=0.02)
    with open_session(cfg, run_dir=tmp / "run", estimator=TopObjectEstimator(extra=wide)) as session:
        summary = session.run()
    assert (summary.stop_reason, summary.successes) == ("WORKSPACE_EMPTY", 1), summary
    assert session.report_path == tmp / "run" / "report.html", session.report_error
    return tmp / "run"


@pytest.fixture(scope="session")
def calibration_capture(tmp_path_factory) -> tuple[Path, Path]:
    """(calibration YAML, capture folder) of a mock ``hand-eye-calibrate run`` of 8 poses (the shipped
    mock: the camera mounted 8 mm / 1.5 deg off the configured mount)."""
    from calibration.cli import main as calibrate
    from tests.calibration.test_cli import _config as calibration_config

    tmp = tmp_path_factory.mktemp("calibration_report")
    config = calibration_config(tmp, poses={"num_poses": 8, "seed": 1})
    capture = tmp / "cap"
    assert calibrate(["run", "--config", str(config), "--backend", "mock", "--capture-dir", str(capture)]) == 0
    return config, capture
