"""ChArUco detection (OpenCV 5 API) and board pose by PnP, with per-frame acceptance checks.

``cv2.aruco.CharucoDetector.detectBoard`` returns corners (N, 2) and ids (N,) in OpenCV 5.1 and
(N, 1, 2) / (N, 1) in 4.x; both are normalised here.  The board pose is IPPE (planar PnP) refined by
Levenberg-Marquardt, both on the chessboard corners from ``board.matchImagePoints``.

Example:
    >>> detector = BoardDetector(BoardSpec())                      # doctest: +SKIP
    >>> obs = detector.observe(frame.color, frame.intrinsics.K)     # doctest: +SKIP
    >>> obs.status is FrameStatus.OK, obs.T_camera_board            # doctest: +SKIP
"""

from __future__ import annotations

import enum
from dataclasses import dataclass

import cv2
import numpy as np
from numpy.typing import ArrayLike, NDArray

from calibration.board import BoardSpec
from estimator.config import check
from estimator.geometry import make_transform

__all__ = ["BoardDetector", "BoardObservation", "CharucoDetection", "DetectionConfig", "FrameStatus"]


class FrameStatus(enum.Enum):
    """Why a frame was accepted or rejected for calibration."""

    OK = "ok"
    NO_BOARD = "no_board"
    TOO_FEW_CORNERS = "too_few_corners"
    COLLINEAR = "collinear_corners"
    HIGH_REPROJECTION = "high_reprojection_error"


@dataclass(frozen=True)
class DetectionConfig:
    """Frame acceptance thresholds.

    Attributes:
        min_corners: fewest ChArUco corners for a usable frame (>= 4, PnP needs them).
        max_reprojection_px: largest RMS reprojection error of the fitted board pose [px].
        min_spread_squares: smallest extent of the corners across their weakest direction on the board, in
            squares (2 std; two full rows of corners give 1.0); corners on one line give an ill-posed pose.
    """

    min_corners: int = 8
    max_reprojection_px: float = 1.0
    min_spread_squares: float = 0.5

    def __post_init__(self) -> None:
        check(self.min_corners >= 4, "min_corners", f"must be >= 4, got {self.min_corners}")
        check(self.max_reprojection_px > 0, "max_reprojection_px", f"must be > 0, got {self.max_reprojection_px}")
        check(self.min_spread_squares >= 0, "min_spread_squares", f"must be >= 0, got {self.min_spread_squares}")


@dataclass(frozen=True)
class CharucoDetection:
    """Detected chessboard corners: ``corners_px`` (N, 2) float64 [px] and their board ``ids`` (N,) int32."""

    corners_px: NDArray[np.float64]
    ids: NDArray[np.int32]
    num_markers: int

    def __len__(self) -> int:
        return len(self.ids)


@dataclass(frozen=True)
class BoardObservation:
    """One frame's outcome.

    Attributes:
        status: OK or the reason for rejection.
        detection: the corners found (possibly empty).
        T_camera_board: (4, 4) board pose in the camera frame, None unless a pose was fitted.
        reprojection_px: RMS reprojection error of that pose [px] (nan without a pose).
    """

    status: FrameStatus
    detection: CharucoDetection
    T_camera_board: NDArray[np.float64] | None
    reprojection_px: float

    @property
    def ok(self) -> bool:
        return self.status is FrameStatus.OK

    def describe(self) -> str:
        """One line for logs: status, corner count, reprojection error."""
        err = f", reprojection {self.reprojection_px:.3f} px" if np.isfinite(self.reprojection_px) else ""
        return f"{self.status.value}: {len(self.detection)} corners, {self.detection.num_markers} markers{err}"


def _to_gray(image: ArrayLike) -> NDArray[np.uint8]:
    img = np.asarray(image)
    if img.dtype != np.uint8 or img.ndim not in (2, 3) or (img.ndim == 3 and img.shape[2] not in (1, 3)):
        raise ValueError(f"ChArUco detection needs a (H, W) or (H, W, 3) uint8 image, got {img.dtype} {img.shape}")
    if img.ndim == 2:
        return img
    if img.shape[2] == 1:
        return img[:, :, 0]
    # RGB as in RGBDFrame.color; the weights differ from BGR's only slightly, but say what we mean.
    return cv2.cvtColor(img, cv2.COLOR_RGB2GRAY)


class BoardDetector:
    """Finds the board in images and fits its pose; holds one OpenCV detector (costly to build)."""

    def __init__(self, spec: BoardSpec, config: DetectionConfig | None = None) -> None:
        self.spec = spec
        self.config = config or DetectionConfig()
        self.board = spec.create()
        self._detector = cv2.aruco.CharucoDetector(self.board)

    def detect(self, image: ArrayLike) -> CharucoDetection:
        """ChArUco corners in a (H, W) grey or (H, W, 3) RGB uint8 image; empty when the board is not seen."""
        corners, ids, _marker_corners, marker_ids = self._detector.detectBoard(_to_gray(image))
        num_markers = 0 if marker_ids is None else int(np.asarray(marker_ids).size)
        if corners is None or ids is None or np.asarray(ids).size == 0:
            return CharucoDetection(np.zeros((0, 2)), np.zeros(0, np.int32), num_markers)
        # 5.1 gives (N, 2) / (N,), 4.x gave (N, 1, 2) / (N, 1): flatten either.
        corners = np.asarray(corners, dtype=np.float64).reshape(-1, 2)
        ids = np.asarray(ids, dtype=np.int32).reshape(-1)
        if len(corners) != len(ids):
            raise RuntimeError(f"OpenCV returned {len(corners)} ChArUco corners but {len(ids)} ids")
        return CharucoDetection(corners, ids, num_markers)

    def estimate_pose(
        self, detection: CharucoDetection, K: ArrayLike, dist_coeffs: ArrayLike | None = None
    ) -> BoardObservation:
        """Fit ``T_camera_board`` to ``detection`` in the camera ``K`` (3, 3), and apply the acceptance checks."""
        cfg = self.config
        if len(detection) == 0:
            return BoardObservation(FrameStatus.NO_BOARD, detection, None, float("nan"))
        if len(detection) < cfg.min_corners:
            return BoardObservation(FrameStatus.TOO_FEW_CORNERS, detection, None, float("nan"))
        obj, img = self.board.matchImagePoints(detection.corners_px.astype(np.float32).reshape(-1, 1, 2),
                                               detection.ids.reshape(-1, 1))
        obj = np.asarray(obj, dtype=np.float64).reshape(-1, 3)
        img = np.asarray(img, dtype=np.float64).reshape(-1, 2)
        centred = obj[:, :2] - obj[:, :2].mean(axis=0)
        # Extent across the weakest in-plane direction: 2 * std along the smallest principal axis.
        spread = 2.0 * np.sqrt(max(np.linalg.eigvalsh(centred.T @ centred / len(obj))[0], 0.0))
        if spread < cfg.min_spread_squares * self.spec.square_length_m * (1.0 - 1e-6):
            return BoardObservation(FrameStatus.COLLINEAR, detection, None, float("nan"))
        K = np.asarray(K, dtype=np.float64)
        if K.shape != (3, 3):
            raise ValueError(f"estimate_pose: K must be (3, 3), got {K.shape}")
        dist = np.zeros(5) if dist_coeffs is None else np.asarray(dist_coeffs, dtype=np.float64)
        ok, rvec, tvec = cv2.solvePnP(obj, img, K, dist, flags=cv2.SOLVEPNP_IPPE)
        if not ok:
            return BoardObservation(FrameStatus.HIGH_REPROJECTION, detection, None, float("inf"))
        rvec, tvec = cv2.solvePnPRefineLM(obj, img, K, dist, rvec, tvec)
        projected = cv2.projectPoints(obj, rvec, tvec, K, dist)[0].reshape(-1, 2)
        rms = float(np.sqrt(np.mean(np.sum((projected - img) ** 2, axis=1))))
        T = make_transform(cv2.Rodrigues(rvec)[0], tvec.reshape(3))
        status = FrameStatus.OK if rms <= cfg.max_reprojection_px else FrameStatus.HIGH_REPROJECTION
        return BoardObservation(status, detection, T, rms)

    def observe(self, image: ArrayLike, K: ArrayLike, dist_coeffs: ArrayLike | None = None) -> BoardObservation:
        """``detect`` then ``estimate_pose``."""
        return self.estimate_pose(self.detect(image), K, dist_coeffs)
