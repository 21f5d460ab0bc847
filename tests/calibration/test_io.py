"""calibration.io: atomic result file with backup (also under an injected crash), capture folders."""

from __future__ import annotations

import os
from pathlib import Path

import cv2
import numpy as np
import pytest
import yaml
from scipy.spatial.transform import Rotation

import estimator.io as eio
from calibration.board import BoardSpec
from calibration.io import CaptureWriter, atomic_write_text, load_capture, read_color, write_hand_eye
from calibration.solve import solve_hand_eye
from estimator.config import ConfigError
from estimator.geometry import invert, make_transform
from robot_app.backends.base import CameraIntrinsics, RGBDFrame
from robot_app.kinematics import read_T_flange_camera

X_TRUE = make_transform(Rotation.from_rotvec([0.02, -0.01, 0.3]).as_matrix(), [0.01, -0.07, 0.03])


def _result():
    rng = np.random.default_rng(0)
    F = np.stack([make_transform(Rotation.from_rotvec(rng.normal(0, 0.3, 3)).as_matrix() @ np.diag([1, -1, -1]),
                                 [0.45, 0.0, 0.45]) for _ in range(6)])
    T_base_board = make_transform(np.diag([1.0, -1.0, -1.0]), [0.4, -0.1, 0.0])
    return solve_hand_eye(F, invert(X_TRUE) @ invert(F) @ T_base_board)


def test_hand_eye_file_is_what_the_app_reads(tmp_path):
    path = tmp_path / "hand_eye.yaml"
    assert write_hand_eye(path, _result(), capture_dir=tmp_path / "cap") is None  # nothing to back up yet
    T = read_T_flange_camera(path)
    np.testing.assert_allclose(T, X_TRUE, atol=1e-8)
    doc = yaml.safe_load(path.read_text())
    x, y, z, w = doc["quaternion_xyzw"]
    # Rotation matrix of a unit quaternion (x, y, z, w), written out by hand.
    R = np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
    ])
    np.testing.assert_allclose(R, X_TRUE[:3, :3], atol=1e-8)
    np.testing.assert_allclose(doc["translation_m"], X_TRUE[:3, 3], atol=1e-9)
    assert doc["pose_count"] == 6 and doc["method"] in doc["methods"]
    assert set(doc["residuals"]) == {"rotation_deg_rms", "rotation_deg_max", "translation_mm_rms",
                                     "translation_mm_max", "pairs"}
    assert "position_mm_rms" in doc["board_consistency"] and doc["date"]
    assert doc["capture_dir"] == str(tmp_path / "cap")


def test_previous_file_is_kept_as_backup(tmp_path):
    path = tmp_path / "hand_eye.yaml"
    path.write_text("T_flange_camera: old\n")
    backup = write_hand_eye(path, _result())
    assert backup == tmp_path / "hand_eye.yaml.bak"
    assert backup.read_text() == "T_flange_camera: old\n"
    np.testing.assert_allclose(read_T_flange_camera(path), X_TRUE, atol=1e-8)


def test_crash_between_write_and_rename_leaves_the_old_file(tmp_path, monkeypatch):
    path = tmp_path / "hand_eye.yaml"
    old = "T_flange_camera: [[1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]]\n"
    path.write_text(old)
    real_replace = os.replace

    def crash_on_target(src, dst):
        if os.fspath(dst) == os.fspath(path):
            # The new content is complete and synced in the temporary file at this point.
            assert "T_flange_camera" in Path(src).read_text()
            raise OSError("simulated power loss before the rename")
        real_replace(src, dst)

    monkeypatch.setattr(eio.os, "replace", crash_on_target)
    with pytest.raises(OSError, match="simulated power loss"):
        write_hand_eye(path, _result())
    assert path.read_text() == old
    np.testing.assert_allclose(read_T_flange_camera(path), np.eye(4))
    assert sorted(p.name for p in tmp_path.iterdir()) == ["hand_eye.yaml", "hand_eye.yaml.bak"]  # no temp left


def test_atomic_write_without_backup(tmp_path):
    path = tmp_path / "sub" / "f.txt"
    assert atomic_write_text(path, "a", keep_backup=False) is None
    assert atomic_write_text(path, "b", keep_backup=False) is None
    assert path.read_text() == "b" and not (tmp_path / "sub" / "f.txt.bak").exists()


def _frame(value: int) -> RGBDFrame:
    intr = CameraIntrinsics(8, 6, 10.0, 10.0, 4.0, 3.0)
    color = np.zeros((6, 8, 3), np.uint8)
    color[..., 0] = value  # red channel: checks the RGB <-> BGR round trip
    depth = np.full((6, 8), 0.4567, np.float32)
    return RGBDFrame(color, depth, intr, 0.0)


def test_capture_folder_round_trip(tmp_path):
    intr = CameraIntrinsics(8, 6, 10.0, 10.0, 4.0, 3.0)
    writer = CaptureWriter(tmp_path / "cap", BoardSpec(), intr, np.eye(4))
    assert load_capture(tmp_path / "cap").records == []  # the manifest exists from the start
    q = (0.1, 0.2, 0.3, 0.4, 0.5, 0.6)
    for k in range(2):
        writer.add(_frame(100 + k), q, make_transform(None, [0.1 * k, 0.0, 0.5]))
    manifest = load_capture(tmp_path / "cap")
    assert manifest.board == BoardSpec() and manifest.intrinsics == intr
    assert [r.index for r in manifest.records] == [0, 1]
    assert manifest.records[1].q_rad == q
    np.testing.assert_allclose(manifest.records[1].T_base_flange_array, make_transform(None, [0.1, 0.0, 0.5]))
    color = read_color(tmp_path / "cap", manifest.records[1])
    assert color[0, 0].tolist() == [101, 0, 0]
    depth = cv2.imread(str(tmp_path / "cap" / manifest.records[0].depth), cv2.IMREAD_UNCHANGED)
    assert depth.dtype == np.uint16 and int(depth[0, 0]) == 457
    with pytest.raises(FileExistsError):
        CaptureWriter(tmp_path / "cap", BoardSpec(), intr, np.eye(4))


def test_load_capture_errors_name_the_problem(tmp_path):
    with pytest.raises(ConfigError, match="not a capture folder"):
        load_capture(tmp_path)
    (tmp_path / "capture.yaml").write_text("board: {}\nintrinsics: {width: 0, height: 6, fx: 1, fy: 1, cx: 0, cy: 0}\n"
                                          "T_flange_camera_configured: [[1]]\n")
    with pytest.raises(ConfigError, match="intrinsics"):
        load_capture(tmp_path)
