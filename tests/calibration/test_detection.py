"""calibration.detection: ChArUco corners (5.1 and 4.x shapes), PnP pose, frame rejection reasons."""

from __future__ import annotations

import numpy as np
import pytest

from calibration.board import BoardSpec, board_image
from calibration.detection import BoardDetector, CharucoDetection, DetectionConfig, FrameStatus
from estimator.geometry import invert, make_transform, rot_x, rot_y, rotation_angle
from sim.board_render import render_plane_texture

SPEC = BoardSpec()
K = np.array([[615.0, 0.0, 320.0], [0.0, 615.0, 240.0], [0.0, 0.0, 1.0]])
SIZE = (640, 480)


def _board_pose(tilt_deg: float = 20.0, distance_m: float = 0.45) -> np.ndarray:
    R = rot_x(np.radians(tilt_deg)) @ rot_y(np.radians(-tilt_deg / 2))
    return make_transform(R, np.array([0.01, -0.02, distance_m]) - R @ SPEC.center_board)


def _render(T_camera_board: np.ndarray, noise: float = 2.0) -> np.ndarray:
    tex = board_image(SPEC, 120)  # no margin: the texture is exactly the board
    return render_plane_texture(tex, SPEC.size_m, T_camera_board, K, SIZE, blur_sigma_px=0.7, noise_std=noise,
                                rng=np.random.default_rng(0)).color


@pytest.mark.parametrize("tilt_deg", [0.0, 25.0, 40.0])
def test_pose_from_rendered_board(tilt_deg):
    T_true = _board_pose(tilt_deg)
    obs = BoardDetector(SPEC).observe(_render(T_true), K)
    assert obs.status is FrameStatus.OK
    assert obs.detection.corners_px.shape == (SPEC.num_corners, 2)
    assert obs.detection.ids.shape == (SPEC.num_corners,)
    assert obs.reprojection_px < 0.3
    E = invert(T_true) @ obs.T_camera_board
    assert np.linalg.norm(E[:3, 3]) < 5e-4
    assert np.degrees(rotation_angle(E[:3, :3], np.eye(3))) < 0.15


def test_corners_are_where_the_board_projects():
    T = _board_pose(10.0)
    det = BoardDetector(SPEC).detect(_render(T, noise=0.0))
    obj = SPEC.create().getChessboardCorners()[det.ids].astype(np.float64)
    cam = obj @ T[:3, :3].T + T[:3, 3]
    expected = cam[:, :2] / cam[:, 2:] * [K[0, 0], K[1, 1]] + K[:2, 2]
    assert np.max(np.linalg.norm(det.corners_px - expected, axis=1)) < 0.2


def test_opencv4_shapes_are_flattened():
    T = _board_pose(10.0)
    detector = BoardDetector(SPEC)
    corners, ids, mk_corners, mk_ids = detector._detector.detectBoard(_render(T)[..., 0])

    class FourX:
        def detectBoard(self, gray):
            return corners.reshape(-1, 1, 2), ids.reshape(-1, 1), mk_corners, mk_ids.reshape(-1, 1)

    detector._detector = FourX()
    det = detector.detect(_render(T))
    assert det.corners_px.shape == (len(ids), 2) and det.ids.shape == (len(ids),)
    assert detector.estimate_pose(det, K).status is FrameStatus.OK


def test_no_board():
    obs = BoardDetector(SPEC).observe(np.full((480, 640, 3), 128, np.uint8), K)
    assert obs.status is FrameStatus.NO_BOARD and obs.T_camera_board is None
    assert "no_board: 0 corners" in obs.describe()


def test_too_few_corners():
    obs = BoardDetector(SPEC, DetectionConfig(min_corners=25)).observe(_render(_board_pose()), K)
    assert obs.status is FrameStatus.TOO_FEW_CORNERS


def test_high_reprojection_error():
    # A camera matrix 10 % off cannot explain the perspective of a tilted board exactly.
    K_wrong = K.copy()
    K_wrong[0, 0] *= 1.1
    obs = BoardDetector(SPEC, DetectionConfig(max_reprojection_px=0.05)).observe(_render(_board_pose(35.0)), K_wrong)
    assert obs.status is FrameStatus.HIGH_REPROJECTION
    assert obs.reprojection_px > 0.05


def test_collinear_corners_are_rejected():
    T = _board_pose(10.0)
    full = BoardDetector(SPEC).detect(_render(T, noise=0.0))
    row = full.ids < SPEC.squares_x - 1  # the first row of inner corners only
    one_row = CharucoDetection(full.corners_px[row], full.ids[row], full.num_markers)
    obs = BoardDetector(SPEC, DetectionConfig(min_corners=4)).estimate_pose(one_row, K)
    assert obs.status is FrameStatus.COLLINEAR


def test_bad_image_is_refused():
    with pytest.raises(ValueError, match="uint8"):
        BoardDetector(SPEC).detect(np.zeros((10, 10), np.float32))
