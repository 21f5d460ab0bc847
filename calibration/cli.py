"""``hand-eye-calibrate``: eye-in-hand calibration of the wrist camera (``T_flange_camera``) with a ChArUco board.

Examples::

    hand-eye-calibrate board --out board.png --squares 7x5 --square-mm 30 --marker-mm 22 --dict DICT_5X5_100
    hand-eye-calibrate run --config configs/calibration/cr5_d435.yaml --backend mock
    hand-eye-calibrate run --config configs/calibration/cr5_d435.yaml --backend real
    hand-eye-calibrate solve --from runs/calibration/20260101-120000

``run`` moves through the pose set, saves every image and robot pose to a capture folder, solves with all
five OpenCV methods, prints their residuals and writes the best to the config's ``output_file``
(atomically, the previous file kept as ``<file>.bak``); a mock run writes into its capture folder
unless ``--out`` says otherwise.  ``solve`` re-solves a capture folder offline; its result goes to the
config's ``output_file`` only for a capture taken on the real robot (``capture.yaml`` records the backend),
otherwise into the capture folder, unless ``--out`` says otherwise.  A mock run or solve prints the error
against the mock's true mount.  The result file is checked to be writable before the arm moves.
SIGINT (Ctrl-C), SIGTERM and SIGHUP stop the arm and the run (exit code 128 + the signal number: 130,
143, 129); the views taken so far stay in the capture folder and ``capture.yaml`` says where it stopped.
Both also write ``report.html`` (residual plots, every view with its detections) into the capture folder.
Exit codes: 0 written (or ``--dry-run``), 1 calibration failed, a device fault or the report could not be
written, 2 bad config or command line.
"""

from __future__ import annotations

import argparse
import contextlib
import datetime
import logging
import sys
from collections.abc import Iterator
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Literal

from calibration.board import BoardSpec, write_board
from calibration.detection import DetectionConfig
from calibration.io import load_capture, write_hand_eye
from calibration.mock import MockCalibrationConfig, mock_app_config
from calibration.poses import PoseSetConfig
from calibration.procedure import CalibrationError, CalibrationOutcome, run_calibration, solve_capture
from calibration.report import write_calibration_report
from calibration.solve import DegeneratePoseSetError
from estimator.config import ConfigError, check, load_config, resolve_path
from estimator.io import check_writable
from robot_app.signals import OperatorStop, hold, stop_on_signals

__all__ = ["CalibrationConfig", "DEFAULT_CONFIG", "load_calibration_config", "main"]

DEFAULT_CONFIG = Path("configs/calibration/cr5_d435.yaml")
EXIT_FAILED = 1
EXIT_USAGE = 2

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class CalibrationConfig:
    """``configs/calibration/*.yaml``.  Paths are relative to that file, except ``capture_root`` (working dir).

    Attributes:
        robot_config: the robot model YAML; its ``camera_mount`` (or current hand-eye file) aims the poses.
        board: the printed board (measure the squares on the print).
        start_q_rad: a joint configuration whose camera faces the board; None = the arm's current joints.
        poses: the pose set; detection: frame acceptance thresholds.
        output_file: where a real run's result goes (the robot config's ``hand_eye_file`` must name it).
        capture_root: capture folders ``<capture_root>/<UTC timestamp>`` go here.
        settle_s: wait after each motion before the capture on the real robot [s] (the mock does not shake).
        discard_frames: frames dropped after the settle on the real robot (the camera may still hold frames
            taken while moving).
        frame_timeout_s: camera read timeout [s].
        backend: ``mock`` (the ``mock`` section) or ``real`` (the devices of ``app_config``).
        app_config: an app YAML (``configs/app/*.yaml``): the real robot and camera and the safety
            limits; required for ``real``, optional for ``mock`` (defaults otherwise).  The table frame
            and controller period are the cell's, named by ``robot_config``.
        mock: the mock world, its true camera mount and where the board lies.
    """

    robot_config: Path
    board: BoardSpec
    start_q_rad: tuple[float, float, float, float, float, float] | None = None
    poses: PoseSetConfig = field(default_factory=PoseSetConfig)
    detection: DetectionConfig = field(default_factory=DetectionConfig)
    output_file: Path = Path("hand_eye.yaml")
    capture_root: Path = Path("runs/calibration")
    settle_s: float = 0.5
    discard_frames: int = 2
    frame_timeout_s: float = 5.0
    backend: Literal["mock", "real"] = "mock"
    app_config: Path | None = None
    mock: MockCalibrationConfig = field(default_factory=MockCalibrationConfig)

    def __post_init__(self) -> None:
        check(0.0 <= self.settle_s <= 10.0, "settle_s", f"must be in [0, 10] s, got {self.settle_s}")
        check(0 <= self.discard_frames <= 30, "discard_frames", f"must be in [0, 30], got {self.discard_frames}")
        check(0.1 <= self.frame_timeout_s <= 60.0, "frame_timeout_s",
              f"must be in [0.1, 60] s, got {self.frame_timeout_s}")
        check(self.backend != "real" or self.app_config is not None, "app_config", "required when backend is real")


def load_calibration_config(path: str | Path) -> CalibrationConfig:
    """Load a calibration YAML and resolve its file paths against its folder."""
    path = Path(path)
    cfg = load_config(path, CalibrationConfig)
    base = path.resolve().parent

    def resolve(p: Path | None) -> Path | None:
        return resolve_path(p, base)

    robot_config = resolve(cfg.robot_config)
    if not robot_config.is_file():
        raise ConfigError(f"file not found: {robot_config}", source=str(path), key="robot_config")
    return replace(cfg, robot_config=robot_config, output_file=resolve(cfg.output_file),
                   app_config=resolve(cfg.app_config))


def _squares(text: str) -> tuple[int, int]:
    try:
        x, y = (int(v) for v in text.lower().split("x"))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected COLSxROWS such as 7x5, got {text!r}") from None
    return x, y


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="hand-eye-calibrate", description=__doc__.split("\n\n")[0],
                                formatter_class=argparse.RawDescriptionHelpFormatter,
                                epilog="Workflow: README section 'Hand-eye calibration'.")
    p.add_argument("--log-level", default="WARNING", choices=["DEBUG", "INFO", "WARNING", "ERROR"])
    sub = p.add_subparsers(dest="command", required=True)

    b = sub.add_parser("board", help="write a printable ChArUco board (PNG) and its parameters (YAML beside it)")
    b.add_argument("--out", type=Path, required=True, help="output PNG; the spec goes to the same name with .yaml")
    b.add_argument("--squares", type=_squares, default=(7, 5), help="squares along x and y (default 7x5)")
    b.add_argument("--square-mm", type=float, default=30.0, help="square side [mm] (default 30)")
    b.add_argument("--marker-mm", type=float, default=22.0, help="marker side [mm] (default 22)")
    b.add_argument("--dict", default="DICT_5X5_100", help="ArUco dictionary (default DICT_5X5_100)")
    b.add_argument("--legacy", action="store_true", help="pre-OpenCV-4.6 layout (old or calib.io boards)")
    b.add_argument("--dpi", type=float, default=300.0, help="printer resolution (default 300)")
    b.add_argument("--margin-mm", type=float, default=10.0, help="white margin around the board [mm] (default 10)")

    r = sub.add_parser("run", help="move, capture, solve and write the calibration")
    r.add_argument("--config", type=Path, default=DEFAULT_CONFIG, help=f"calibration YAML (default {DEFAULT_CONFIG})")
    r.add_argument("--backend", choices=["mock", "real"], default=None, help="override the config's backend")
    r.add_argument("--capture-dir", type=Path, default=None, help="capture folder (default <capture_root>/<UTC time>)")
    r.add_argument("--out", type=Path, default=None,
                   help="result file (default: the config's output_file; mock: <capture folder>/hand_eye.yaml)")
    r.add_argument("--dry-run", action="store_true", help="solve and report, write no calibration file")
    r.add_argument("--yes", action="store_true", help="real robot: do not ask before moving")

    s = sub.add_parser("solve", help="re-solve a capture folder offline")
    s.add_argument("--from", dest="capture_dir", type=Path, required=True, help="capture folder of an earlier run")
    s.add_argument("--config", type=Path, default=DEFAULT_CONFIG,
                   help=f"calibration YAML for detection thresholds and output_file (default {DEFAULT_CONFIG})")
    s.add_argument("--out", type=Path, default=None, help="override the config's output_file")
    s.add_argument("--dry-run", action="store_true", help="report only, write no calibration file")
    return p


def _board(args: argparse.Namespace) -> int:
    spec = BoardSpec(squares_x=args.squares[0], squares_y=args.squares[1], square_length_m=args.square_mm / 1000.0,
                     marker_length_m=args.marker_mm / 1000.0, dictionary=args.dict, legacy_pattern=args.legacy)
    try:
        printed = write_board(spec, args.out, dpi=args.dpi, margin_m=args.margin_mm / 1000.0)
    except ValueError as exc:
        raise ConfigError(str(exc), source="command line") from None
    w, h = printed.printed_size_mm
    print(f"wrote {printed.image_path} ({printed.image_size_px[0]} x {printed.image_size_px[1]} px, print at actual "
          f"size: {w:.1f} x {h:.1f} mm) and {printed.spec_path}")
    print(f"after printing, measure a square: it must be {args.square_mm:.2f} mm; put the measured value into the "
          "calibration config's board.square_length_m")
    return 0


def _ask(message: str) -> bool:
    return input(f"{message}: the robot will move. Workspace clear, e-stop at hand? [y/N] ").strip().lower() == "y"


def _run(args: argparse.Namespace) -> int:
    from robot_app.kinematics import RobotConfig, RobotModel

    cfg = load_calibration_config(args.config)
    if args.backend is not None:
        cfg = replace(cfg, backend=args.backend)
    real = cfg.backend == "real"
    stamp = datetime.datetime.now(datetime.timezone.utc).strftime("%Y%m%d-%H%M%S")
    # Absolute: the mock's files are written there and read back by a world that resolves against the config.
    capture_dir = (args.capture_dir or cfg.capture_root / stamp).resolve()
    # A mock result describes a simulated mount: it must not replace the lab calibration unless asked to.
    output = (args.out or (cfg.output_file if real else capture_dir / "hand_eye.yaml")).resolve()
    if not args.dry_run:  # before the arm moves, not after the last view
        _check_output(output, "--out" if args.out else "output_file" if real else "--capture-dir")
    model = RobotModel.from_config(cfg.robot_config)
    if real:
        _warn_if_app_reads_elsewhere(cfg.robot_config, load_config(cfg.robot_config, RobotConfig).hand_eye_file,
                                     output)
    try:
        with _devices(cfg, model, capture_dir, args.config.resolve().parent) as (robot, camera, safety_check, true):
            start_q = cfg.start_q_rad if cfg.start_q_rad is not None else robot.joint_positions()
            outcome = run_calibration(
                robot, camera, model, board=cfg.board, start_q=start_q, poses=cfg.poses, detection=cfg.detection,
                capture_dir=capture_dir, settle_s=cfg.settle_s if real else 0.0,
                discard_frames=cfg.discard_frames if real else 0, frame_timeout_s=cfg.frame_timeout_s,
                safety_check=safety_check, confirm=_ask if real and not args.yes else None,
                backend=cfg.backend, T_flange_camera_true=true,
            )
    except OperatorStop as stop:
        print(f"hand-eye-calibrate: {stop}: the arm was stopped; the views taken so far are in {capture_dir}",
              file=sys.stderr)
        return stop.exit_code
    return _report(outcome, None if args.dry_run else output, cfg.detection)


def _solve(args: argparse.Namespace) -> int:
    cfg = load_calibration_config(args.config)
    output = None
    if not args.dry_run:
        output = _solve_output(args, cfg)
        _check_output(output, "--out" if args.out else "output_file")
    outcome = solve_capture(args.capture_dir, cfg.detection)
    return _report(outcome, output, cfg.detection)


def _report(outcome: CalibrationOutcome, output: Path | None, detection: DetectionConfig) -> int:
    print(outcome.summary())
    if output is None:
        print("dry run: no calibration file written")
    else:
        backup = write_hand_eye(output, outcome.result, capture_dir=outcome.capture_dir)
        print(f"wrote {output}" + (f" (previous calibration kept as {backup})" if backup else ""))
    try:
        page = write_calibration_report(outcome, detection=detection)
    except OSError as exc:
        print(f"hand-eye-calibrate: the report could not be written: {exc}", file=sys.stderr)
        return EXIT_FAILED
    print(f"report: {page}")
    return 0


def _solve_output(args: argparse.Namespace, cfg: CalibrationConfig) -> Path:
    """``--out``; else the config's output_file for a real-robot capture, else the capture folder."""
    if args.out is not None:
        return args.out.resolve()
    backend = load_capture(args.capture_dir).backend
    if backend == "real":
        return cfg.output_file
    folder = args.capture_dir.resolve()
    print(f"{args.capture_dir} was captured by the {backend or 'unrecorded (older capture)'} backend: the result goes "
          f"into {folder}, not the lab calibration {cfg.output_file}; pass --out to write elsewhere")
    return folder / "hand_eye.yaml"


def _check_output(path: Path, what: str) -> None:
    """ConfigError naming the flag or key unless the result file can be written."""
    try:
        check_writable(path)
    except OSError as exc:
        raise ConfigError(f"the result {path} cannot be written: {exc.strerror}", source=what) from None


def _warn_if_app_reads_elsewhere(robot_config: Path, hand_eye_file: Path | None, output: Path) -> None:
    reads = None if hand_eye_file is None else (robot_config.parent / hand_eye_file).resolve()
    if reads != output:
        print(f"warning: the robot config {robot_config} reads the calibration from {reads}, but this run writes "
              f"{output}; set its hand_eye_file so that the app uses the new calibration", file=sys.stderr)


@contextlib.contextmanager
def _devices(cfg: CalibrationConfig, model, capture_dir: Path, config_dir: Path) -> Iterator[tuple]:
    """Connected (robot behind the safety layer, camera, safety check, the mock's true mount or None).

    The mock's board texture is written into the capture folder; relative paths in ``mock.world`` are
    relative to ``config_dir`` (the calibration YAML's folder).  The gripper is not needed, so it is
    neither connected nor moved.  An operator stop (signal) stops the arm before the devices disconnect.
    """
    from robot_app.app_config import load_app_config
    from robot_app.backends.factory import make_devices
    from robot_app.safety import GuardedRobot, SafetyLayer

    base = load_app_config(cfg.app_config) if cfg.app_config is not None else None
    if base is not None and base.robot_config.resolve() != cfg.robot_config.resolve():
        raise ConfigError(f"the app config uses robot config {base.robot_config}, the calibration "
                          f"{cfg.robot_config}: they must be the same file", source=str(cfg.app_config))
    if cfg.backend == "mock":
        app = mock_app_config(cfg.robot_config, cfg.board, cfg.mock, capture_dir, base=base,
                              base_dir=config_dir).app_config
    else:
        app = replace(base, backend="real")
    devices = make_devices(app, model)
    safety = SafetyLayer(model, app.safety)
    robot = GuardedRobot(devices.robot, safety)
    true = devices.mock_world.T_flange_camera_true if cfg.backend == "mock" else None
    with robot, devices.camera:
        try:
            yield robot, devices.camera, safety.violations, true
        except OperatorStop:
            hold()
            try:
                robot.stop()
            except Exception:  # noqa: BLE001 - report the stop, whatever the robot says
                log.exception("stopping the arm after the operator stop failed")
            raise


def main(argv: list[str] | None = None) -> int:
    args = _parser().parse_args(argv)
    logging.basicConfig(level=args.log_level, format="%(levelname)s %(name)s: %(message)s")
    from robot_app.backends.base import BackendError
    from robot_app.safety import SafetyViolation

    handlers = {"board": _board, "run": _run, "solve": _solve}
    try:
        with stop_on_signals():
            return handlers[args.command](args)
    except OperatorStop as stop:  # outside the robot's motion (``_run`` reports those itself)
        print(f"hand-eye-calibrate: {stop}", file=sys.stderr)
        return stop.exit_code
    except ConfigError as exc:
        print(f"hand-eye-calibrate: config error: {exc}", file=sys.stderr)
        return EXIT_USAGE
    except (CalibrationError, DegeneratePoseSetError) as exc:
        print(f"hand-eye-calibrate: calibration failed: {exc}", file=sys.stderr)
        return EXIT_FAILED
    except (BackendError, SafetyViolation) as exc:
        # The devices are already disconnected (context managers); the arm stopped where the fault left it.
        print(f"hand-eye-calibrate: device fault, calibration stopped: {type(exc).__name__}: {exc}", file=sys.stderr)
        return EXIT_FAILED
    except OSError as exc:  # a file that could not be read or written after the checks (disk full, ...)
        print(f"hand-eye-calibrate: {exc}", file=sys.stderr)
        return EXIT_FAILED


if __name__ == "__main__":
    sys.exit(main())
