"""The calibration procedure: move through the pose set, capture, detect, solve; and the offline re-solve.

``run_calibration`` drives any ``Robot`` + ``Camera`` pair (mock or real); every motion passes the
planner's limit check and the caller's safety check before it is sent, and every frame is saved to the
capture folder as it is taken.  ``solve_capture`` re-detects the saved images and solves again, through
the same ``solve_frames`` the live run uses.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

from calibration.board import BoardSpec
from calibration.detection import BoardDetector, BoardObservation, DetectionConfig
from calibration.io import CaptureWriter, load_capture, read_color
from calibration.poses import PoseSetConfig, PoseSetPlan, SafetyCheck, generate_camera_poses, plan_pose_sequence
from calibration.solve import DegeneratePoseSetError, HandEyeResult, check_pose_diversity, solve_hand_eye
from estimator.geometry import invert, rotation_angle, transform_points
from robot_app.backends.base import Camera, CameraIntrinsics, RGBDFrame, Robot
from robot_app.kinematics import RobotModel
from robot_app.planning import check_limits, plan_joint_move

__all__ = [
    "BoardNotVisibleError",
    "CalibrationError",
    "CalibrationOutcome",
    "FrameRecord",
    "MissingIntrinsicsError",
    "MotionRefusedError",
    "camera_intrinsics",
    "mount_error",
    "run_calibration",
    "solve_capture",
    "solve_frames",
]

log = logging.getLogger(__name__)


class CalibrationError(RuntimeError):
    """The calibration cannot proceed; the message says why and what to do."""


class BoardNotVisibleError(CalibrationError):
    """The start pose does not show a usable board."""


class MissingIntrinsicsError(CalibrationError):
    """The camera backend reports no (valid) intrinsics."""


class MotionRefusedError(CalibrationError):
    """A move the procedure needs (to the start pose) fails the limit or safety check."""


@dataclass(frozen=True)
class FrameRecord:
    """One captured pose: its flange pose from FK of the measured joints, and the board observation."""

    index: int
    T_base_flange: NDArray[np.float64]
    observation: BoardObservation


def mount_error(T_estimated: ArrayLike, T_true: ArrayLike) -> tuple[float, float]:
    """(translation [mm], rotation [deg]) between an estimated and the true ``T_flange_camera`` (4, 4)."""
    E = invert(np.asarray(T_true, dtype=np.float64)) @ np.asarray(T_estimated, dtype=np.float64)
    return 1000.0 * float(np.linalg.norm(E[:3, 3])), float(np.degrees(rotation_angle(E[:3, :3], np.eye(3))))


@dataclass(frozen=True)
class CalibrationOutcome:
    """The solved calibration, per-frame outcomes, the pose-set plan (None offline) and the capture folder.

    ``backend`` is where the images came from (None: an older capture that did not record it) and
    ``T_flange_camera_true`` the mock's true mount (4, 4), None on the real robot.
    """

    result: HandEyeResult
    frames: tuple[FrameRecord, ...]
    plan: PoseSetPlan | None
    capture_dir: Path
    backend: Literal["mock", "real"] | None = None
    T_flange_camera_true: NDArray[np.float64] | None = None

    def summary(self) -> str:
        """Multi-line text report: frames used/rejected, every method's residuals, the chosen method."""
        used = sum(f.observation.ok for f in self.frames)
        lines = [f"capture: {self.capture_dir}", f"frames: {len(self.frames)} captured, {used} used"]
        lines += [f"  frame {f.index:3d}: {f.observation.describe()}" for f in self.frames if not f.observation.ok]
        if self.plan is not None:
            lines += [f"  pose {r.index:3d} skipped: {r.reason.value} ({r.detail})" for r in self.plan.rejected]
        best = self.result.best
        t = 1000.0 * best.T_flange_camera[:3, 3]
        lines += ["", self.result.table(), "",
                  f"chosen: {best.method} (lowest score), T_flange_camera translation [mm] "
                  f"({t[0]:.2f}, {t[1]:.2f}, {t[2]:.2f})"]
        if self.T_flange_camera_true is not None:
            mm, deg = mount_error(best.T_flange_camera, self.T_flange_camera_true)
            lines.append(f"error against the mock's true mount: {mm:.2f} mm, {deg:.3f} deg")
        return "\n".join(lines)


def camera_intrinsics(camera: Camera) -> CameraIntrinsics:
    """The camera's intrinsics, or MissingIntrinsicsError with the backend's own complaint."""
    try:
        intrinsics = camera.intrinsics
    except Exception as exc:  # noqa: BLE001 - any backend failure here means the same thing to the user
        raise MissingIntrinsicsError(
            f"camera {type(camera).__name__} reports no intrinsics ({exc}); connect it and check its colour stream"
        ) from exc
    if not isinstance(intrinsics, CameraIntrinsics):
        raise MissingIntrinsicsError(f"camera {type(camera).__name__} reports no intrinsics (got {intrinsics!r})")
    return intrinsics


def solve_frames(frames: Sequence[FrameRecord], board: BoardSpec) -> HandEyeResult:
    """Solve AX = XB from the frames whose observation is OK.

    Raises:
        DegeneratePoseSetError: fewer than 3 usable frames or rotations about parallel axes only; the message
            lists why frames were rejected.
    """
    usable = [f for f in frames if f.observation.ok]
    if len(usable) < len(frames):
        counts: dict[str, int] = {}
        for f in frames:
            if not f.observation.ok:
                counts[f.observation.status.value] = counts.get(f.observation.status.value, 0) + 1
        rejected = ", ".join(f"{n} {why}" for why, n in counts.items())
    else:
        rejected = "none"
    F = np.stack([f.T_base_flange for f in usable]) if usable else np.zeros((0, 4, 4))
    try:
        check_pose_diversity(F)
    except DegeneratePoseSetError as exc:
        raise DegeneratePoseSetError(f"{exc} ({len(usable)} of {len(frames)} frames usable; rejected: {rejected})") \
            from None
    C = np.stack([f.observation.T_camera_board for f in usable])
    return solve_hand_eye(F, C, point_board=board.center_board)


def run_calibration(
    robot: Robot,
    camera: Camera,
    model: RobotModel,
    *,
    board: BoardSpec,
    start_q: Sequence[float],
    poses: PoseSetConfig,
    detection: DetectionConfig,
    capture_dir: Path,
    settle_s: float = 0.3,
    discard_frames: int = 0,
    frame_timeout_s: float = 5.0,
    safety_check: SafetyCheck | None = None,
    confirm: Callable[[str], bool] | None = None,
    backend: Literal["mock", "real"],
    T_flange_camera_true: ArrayLike | None = None,
) -> CalibrationOutcome:
    """Calibrate ``T_flange_camera`` with connected devices; the caller writes the result.

    Steps: move to ``start_q`` (a pose facing the board), find the board, draw and plan the pose set around
    its centre (refusing a degenerate set before moving), visit each pose (settle, read joints, capture, save,
    detect), return to ``start_q``, solve.  After each settle, ``discard_frames`` frames are read and dropped so
    that the capture is not one the camera queued while the arm was moving.  ``confirm(message)`` is asked
    before the first motion and before the pose set is run (False aborts with CalibrationError); None means go
    ahead.  ``backend`` and (mock only) ``T_flange_camera_true`` go into ``capture.yaml``; any exception while
    visiting the poses (an operator stop, a device fault) is recorded there as ``interrupted`` and re-raised.

    Raises:
        MissingIntrinsicsError, BoardNotVisibleError, MotionRefusedError, DegeneratePoseSetError,
        CalibrationError (aborted); device faults propagate as the backend's exceptions.
    """
    intrinsics = camera_intrinsics(camera)
    detector = BoardDetector(board, detection)
    period_s = model.controller_period_s
    start_q = np.asarray(start_q, dtype=np.float64)

    def move(q_goal: NDArray[np.float64], what: str) -> None:
        traj = plan_joint_move(robot.joint_positions(), q_goal, model, period_s)
        report = check_limits(traj, model)
        violations = ([] if report.within() else [str(report)]) + (safety_check(traj) if safety_check else [])
        if violations:
            raise MotionRefusedError(f"the move to {what} is refused: {'; '.join(violations)}")
        robot.execute(traj)

    def capture() -> RGBDFrame:
        time.sleep(settle_s)
        for _ in range(discard_frames):
            camera.read(timeout_s=frame_timeout_s)
        return camera.read(timeout_s=frame_timeout_s)

    def ask(message: str) -> None:
        if confirm is not None and not confirm(message):
            raise CalibrationError(f"aborted by the operator at: {message}")

    ask(f"move to the start pose {np.round(start_q, 3).tolist()} rad")
    move(start_q, "the start pose")
    first = detector.observe(capture().color, intrinsics.K)
    if not first.ok:
        raise BoardNotVisibleError(
            f"board not visible from the start pose ({first.describe()}); place the board "
            f"({board.squares_x}x{board.squares_y} squares, {board.dictionary}) fully in view, 0.3-0.6 m away, and "
            "check the board settings match the print"
        )
    q_now = robot.joint_positions()
    T_base_camera = model.fk(q_now, "camera")
    centre_base = transform_points(T_base_camera @ first.T_camera_board, board.center_board[None])[0]
    candidates = generate_camera_poses(T_base_camera, centre_base, poses)
    plan = plan_pose_sequence(model, q_now, candidates, poses, period_s=period_s, safety_check=safety_check)
    for r in plan.rejected:
        log.info("pose %d skipped: %s (%s)", r.index, r.reason.value, r.detail)
    planned_flange = [model.fk(p.q, "flange") for p in plan.poses]
    try:
        check_pose_diversity(np.stack(planned_flange) if planned_flange else np.zeros((0, 4, 4)))
    except DegeneratePoseSetError as exc:
        raise DegeneratePoseSetError(
            f"pose set refused before moving: {exc}; {len(plan.poses)} of {len(candidates)} poses pass IK, limits and "
            "safety (raise poses.tilt_deg, or move the start pose / board so that more poses are reachable)"
        ) from None
    ask(f"visit {len(plan.poses)} calibration poses around the board")

    writer = CaptureWriter(capture_dir, board, intrinsics, model.T_flange_camera, backend=backend,
                           T_flange_camera_true=T_flange_camera_true)
    frames = []
    try:
        for planned in plan.poses:
            robot.execute(planned.trajectory)
            frame = capture()
            q = robot.joint_positions()
            T_base_flange = model.fk(q, "flange")
            record = writer.add(frame, q, T_base_flange)
            obs = detector.observe(frame.color, intrinsics.K)
            log.info("pose %d -> frame %d: %s", planned.index, record.index, obs.describe())
            frames.append(FrameRecord(record.index, T_base_flange, obs))
        if plan.return_trajectory is not None:
            robot.execute(plan.return_trajectory)
        else:
            log.warning("the move back to the start pose fails the checks; the arm stays at the last pose")
    except BaseException as exc:
        writer.mark_interrupted(f"{exc} ({type(exc).__name__}) after {len(frames)} of {len(plan.poses)} poses")
        raise
    true = None if T_flange_camera_true is None else np.asarray(T_flange_camera_true, dtype=np.float64)
    return CalibrationOutcome(solve_frames(frames, board), tuple(frames), plan, Path(capture_dir), backend, true)


def solve_capture(folder: str | Path, detection: DetectionConfig | None = None) -> CalibrationOutcome:
    """Re-detect every image of a capture folder and solve (flange poses as recorded at capture time)."""
    folder = Path(folder)
    manifest = load_capture(folder)
    detector = BoardDetector(manifest.board, detection)
    K = manifest.intrinsics.K
    frames = tuple(
        FrameRecord(r.index, r.T_base_flange_array, detector.observe(read_color(folder, r), K))
        for r in manifest.records
    )
    true = manifest.T_flange_camera_true
    return CalibrationOutcome(solve_frames(frames, manifest.board), frames, None, folder, manifest.backend,
                              None if true is None else np.asarray(true, dtype=np.float64))
