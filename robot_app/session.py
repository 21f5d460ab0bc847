"""Wire one clutter-removal run together: model, devices (behind the safety layer), estimator, log.

``with open_session(cfg) as s: summary = s.run()`` connects the devices, runs the state machine and,
whatever happens, disconnects every device it opened and writes ``report.html``.
"""

from __future__ import annotations

import contextlib
import logging
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from robot_app.app_config import AppConfig
from robot_app.backends.factory import Devices, make_devices
from robot_app.clutter import CandidateScorer, CandidateView, ClutterRemoval, GraspPredictor, RunSummary
from robot_app.estimators import make_estimator
from robot_app.kinematics import RobotModel
from robot_app.report import write_report
from robot_app.runlog import RunLog
from robot_app.safety import GuardedRobot, SafetyLayer

__all__ = ["Session", "open_session"]

log = logging.getLogger(__name__)


@dataclass
class Session:
    """A connected set-up ready to run; use as a context manager.

    After ``close()``: ``report_path`` is the written ``report.html``, or None with ``report_error``
    saying why it could not be written (no partial file is left).
    """

    cfg: AppConfig
    model: RobotModel
    devices: Devices
    runlog: RunLog
    app: ClutterRemoval
    _stack: contextlib.ExitStack
    report: bool = True
    report_path: Path | None = None
    report_error: str | None = None

    def __enter__(self) -> Session:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def run(self) -> RunSummary:
        return self.app.run()

    def close(self) -> None:
        try:
            self._stack.close()
        finally:
            self.runlog.close()
            if self.report:
                self._write_report()

    def _write_report(self) -> None:
        try:
            self.report_path = write_report(self.runlog.run_dir)
        except Exception as exc:  # noqa: BLE001 - a broken report must not hide the run's own outcome
            if not isinstance(exc, OSError):
                log.exception("could not write report.html for %s", self.runlog.run_dir)
            self.report_error = f"{type(exc).__name__}: {exc}"


def open_session(cfg: AppConfig, *, run_dir: Path | None = None, seed: int | None = None,
                 on_cycle: Callable[[dict], None] | None = None, estimator: GraspPredictor | None = None,
                 devices: Devices | None = None, report: bool = True, ranker: CandidateScorer | None = None,
                 on_candidates: Callable[[CandidateView], None] | None = None) -> Session:
    """Build and connect everything for ``cfg``; on any failure, release what was opened.

    ``estimator``, ``ranker`` and ``devices`` replace the ones the config names (scripted
    estimators, other device combinations in tests); ``report=False`` skips ``report.html``
    (benchmarks that read only the event log); ``on_candidates`` sees every cycle's ranked
    candidates.
    """
    model = RobotModel.from_config(cfg.robot_config)
    estimator = estimator or make_estimator(cfg.estimator, model.gripper)
    if ranker is None and cfg.selection.ranker is not None:
        from estimator.ranker import load_ranker  # torch only when a ranker is named

        ranker = load_ranker(cfg.selection.ranker)
    runlog = RunLog(run_dir or RunLog.new_run_dir(cfg.run_root))
    stack = contextlib.ExitStack()
    try:
        devices = devices or make_devices(cfg, model, seed=seed)
        for device in (devices.robot, devices.camera, devices.gripper):
            stack.enter_context(device)
        safety = SafetyLayer(model, cfg.safety)
        robot = GuardedRobot(devices.robot, safety)
        app = ClutterRemoval(cfg, model, robot, devices.camera, devices.gripper, estimator, runlog,
                             count_objects=devices.count_objects, on_cycle=on_cycle, ranker=ranker,
                             on_candidates=on_candidates)
    except BaseException as exc:
        runlog.event("connect_failed", error=f"{type(exc).__name__}: {exc}")
        stack.close()
        runlog.close()
        raise
    return Session(cfg, model, devices, runlog, app, stack, report)
