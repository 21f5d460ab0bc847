"""A real signal in the middle of a real (mock, real-time) run ends it like an operator stop.

clutter-removal: SAFE_STOP with stop reason OPERATOR_STOP and the signal in the log, the arm stopped, summary.json
and report.html written, exit code 128 + signal.  hand-eye-calibrate run: the arm stopped, capture.yaml says where
the run stopped, the same exit codes.  No traceback either way.
"""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path

import pytest
import yaml

from robot_app.runlog import read_events
from tests.robot_app.app_helpers import REPO, demo_data

TIMEOUT_S = 600  # the whole process, start to exit (slow shared machines included)


def _wait_for(condition: Callable[[], bool], proc: subprocess.Popen, what: str) -> None:
    deadline = time.monotonic() + TIMEOUT_S
    while not condition():
        if proc.poll() is not None:
            out, err = proc.communicate()
            pytest.fail(f"the process ended (rc {proc.returncode}) before {what}:\n{out}\n{err}")
        if time.monotonic() > deadline:
            proc.kill()
            pytest.fail(f"timed out waiting for {what}")
        time.sleep(0.05)


def _states(events_path: Path) -> list[str]:
    if not events_path.is_file():
        return []
    return [e["state"] for e in read_events(events_path) if e["kind"] == "state"]


@pytest.mark.slow
@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT])
def test_clutter_removal_stops_safely_on_a_signal(tmp_path, sig):
    data = demo_data()
    data["estimator"] = {"type": "model_free"}  # the stop, not the estimator, is under test
    data["mock"].update(time_scale=1.0, depth_noise=None)  # motions take their real duration
    data["mock"]["scene"]["num_objects"] = 1
    config = tmp_path / "app.yaml"
    config.write_text(yaml.safe_dump(data))
    run_dir = tmp_path / "run"
    proc = subprocess.Popen([sys.executable, "-m", "robot_app.cli", "--config", str(config), "--run-dir",
                             str(run_dir)], cwd=tmp_path, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    _wait_for(lambda: "MOVE_REF" in _states(run_dir / "events.jsonl"), proc, "the move to the reference view")
    proc.send_signal(sig)
    out, err = proc.communicate(timeout=TIMEOUT_S)
    name = signal.Signals(sig).name
    assert proc.returncode == 128 + sig, (out, err)
    assert "Traceback" not in err and "KeyboardInterrupt" not in err, err
    assert f"SAFE_STOP (OPERATOR_STOP): {name}" in out
    events = read_events(run_dir / "events.jsonl")
    stop = next(e for e in events if e.get("state") == "SAFE_STOP")
    assert stop["signal"] == name and stop["failed_state"] not in ("INIT", "DONE", "SAFE_STOP")
    assert not [e for e in events if e["kind"] == "stop_failed"]  # robot.stop() went through
    summary = json.loads((run_dir / "summary.json").read_text())
    assert (summary["final_state"], summary["stop_reason"], summary["stop_signal"], summary["exit_code"]) == \
        ("SAFE_STOP", "OPERATOR_STOP", name, 128 + sig)
    assert (run_dir / "report.html").stat().st_size > 0


@pytest.mark.slow
def test_hand_eye_run_stops_safely_on_sighup(tmp_path):
    data = yaml.safe_load((REPO / "configs" / "calibration" / "cr5_d435.yaml").read_text())
    data["robot_config"] = str(REPO / "configs" / "robot" / "cr5.yaml")
    data["app_config"] = str(REPO / "configs" / "app" / "cr5_d435.yaml")
    data["mock"]["world"]["time_scale"] = 1.0
    config = tmp_path / "calib.yaml"
    config.write_text(yaml.safe_dump(data))
    capture = tmp_path / "capture"

    def poses_taken() -> int:
        try:
            return len(yaml.safe_load((capture / "capture.yaml").read_text())["records"])
        except (OSError, TypeError, KeyError):
            return 0

    proc = subprocess.Popen([sys.executable, "-m", "calibration.cli", "run", "--config", str(config), "--backend",
                             "mock", "--capture-dir", str(capture)], cwd=tmp_path, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)
    _wait_for(lambda: poses_taken() >= 2, proc, "two calibration views")
    proc.send_signal(signal.SIGHUP)
    out, err = proc.communicate(timeout=TIMEOUT_S)
    assert proc.returncode == 129, (out, err)
    assert "Traceback" not in err and f"operator stop (SIGHUP): the arm was stopped; the views taken so far are " \
        f"in {capture}" in err
    manifest = yaml.safe_load((capture / "capture.yaml").read_text())
    assert "operator stop (SIGHUP)" in manifest["interrupted"] and manifest["backend"] == "mock"
    assert not (capture / "hand_eye.yaml").exists()
