"""calibration.solve: all five methods on synthetic pose pairs, residual definitions, degenerate sets."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from calibration.solve import (
    METHODS,
    DegeneratePoseSetError,
    ax_xb_residuals,
    board_consistency,
    check_pose_diversity,
    solve_hand_eye,
)
from estimator.geometry import invert, make_transform, rot_z, rotation_angle

X_TRUE = make_transform(Rotation.from_rotvec([0.05, -0.03, 1.5]).as_matrix(), [0.03, -0.07, 0.04])
T_BASE_BOARD = make_transform(Rotation.from_rotvec([np.pi, 0.0, 0.0]).as_matrix(), [0.45, -0.1, 0.0])
CENTRE = np.array([0.105, 0.075, 0.0])


def _flange_poses(n: int, rng: np.random.Generator) -> np.ndarray:
    """Flanges ~0.45 m above the board, looking down, tilted up to ~20 deg about random axes."""
    poses = []
    for _ in range(n):
        R = Rotation.from_euler("xyz", [np.pi + rng.normal(0, 0.2), rng.normal(0, 0.2), rng.normal(0, 0.4)])
        poses.append(make_transform(R.as_matrix(), [0.45 + rng.normal(0, 0.04), rng.normal(0, 0.04), 0.45]))
    return np.stack(poses)


def _board_in_camera(F: np.ndarray, X: np.ndarray = X_TRUE) -> np.ndarray:
    return invert(X) @ invert(F) @ T_BASE_BOARD


def _perturb(C: np.ndarray, rng: np.random.Generator, t_m: float, r_deg: float) -> np.ndarray:
    out = C.copy()
    for c in out:
        c[:3, :3] = Rotation.from_rotvec(rng.normal(0, np.radians(r_deg), 3)).as_matrix() @ c[:3, :3]
        c[:3, 3] += rng.normal(0, t_m, 3)
    return out


def test_all_methods_recover_exact_data():
    F = _flange_poses(10, np.random.default_rng(0))
    result = solve_hand_eye(F, _board_in_camera(F), point_board=CENTRE)
    assert {s.method for s in result.solutions} == set(METHODS)
    assert result.pose_count == 10 and not result.failed
    for s in result.solutions:
        E = invert(X_TRUE) @ s.T_flange_camera
        assert np.linalg.norm(E[:3, 3]) < 1e-6, s.method
        assert rotation_angle(E[:3, :3], np.eye(3)) < 1e-7, s.method
        assert s.residuals.translation_mm_max < 1e-3 and s.residuals.rotation_deg_max < 1e-5
        assert s.residuals.pairs == 45
        assert s.consistency.position_mm_max < 1e-3
        np.testing.assert_allclose(s.T_base_board, T_BASE_BOARD, atol=1e-7)


def test_noisy_data_best_first_and_accurate():
    rng = np.random.default_rng(1)
    F = _flange_poses(15, rng)
    result = solve_hand_eye(F, _perturb(_board_in_camera(F), rng, 3e-4, 0.05), point_board=CENTRE)
    scores = [s.score_mm for s in result.solutions]
    assert scores == sorted(scores)
    E = invert(X_TRUE) @ result.best.T_flange_camera
    assert np.linalg.norm(E[:3, 3]) < 2e-3
    assert np.degrees(rotation_angle(E[:3, :3], np.eye(3))) < 0.2
    assert 0.0 < result.best.residuals.translation_mm_rms < 5.0
    assert "daniilidis" in result.table() and "board pos mm" in result.table()


def test_residuals_of_a_known_error():
    """X off by 2 mm: the statistics match E = (A X)^-1 X B evaluated by hand for every pair."""
    F = _flange_poses(3, np.random.default_rng(2))
    C = _board_in_camera(F)
    d = np.array([0.002, 0.0, 0.0])
    X_bad = X_TRUE @ make_transform(None, d)
    res = ax_xb_residuals(F, C, X_bad)
    # By hand for pairs (0,1), (0,2), (1,2): E = (A X)^-1 X B with A = F_i^-1 F_j, B = C_i C_j^-1.
    trans, rots = [], []
    for i, j in [(0, 1), (0, 2), (1, 2)]:
        A = np.linalg.inv(F[i]) @ F[j]
        B = C[i] @ np.linalg.inv(C[j])
        E = np.linalg.inv(A @ X_bad) @ X_bad @ B
        trans.append(1000 * np.linalg.norm(E[:3, 3]))
        rots.append(np.degrees(np.arccos(np.clip((np.trace(E[:3, :3]) - 1) / 2, -1, 1))))
    assert res.pairs == 3
    assert res.translation_mm_max == pytest.approx(max(trans), rel=1e-9)
    assert res.translation_mm_rms == pytest.approx(np.sqrt(np.mean(np.square(trans))), rel=1e-9)
    assert res.rotation_deg_max == pytest.approx(max(rots), abs=1e-9)
    assert res.translation_mm_max > 0.1  # a 2 mm mount error shows up


def test_board_consistency_spread():
    F = _flange_poses(6, np.random.default_rng(3))
    C = _board_in_camera(F)
    X_bad = X_TRUE @ make_transform(Rotation.from_rotvec([0.0, 0.01, 0.0]).as_matrix(), [0.0, 0.0, 0.0])
    good, _ = board_consistency(F, C, X_TRUE, CENTRE)
    bad, _ = board_consistency(F, C, X_bad, CENTRE)
    assert good.position_mm_max < 1e-6 and good.rotation_deg_max < 1e-4  # arccos resolution near 0
    # A 0.57 deg mount error seen from ~0.45 m moves the board centre by up to ~4.5 mm between poses.
    assert 0.5 < bad.position_mm_max < 10.0


def test_too_few_poses_refused():
    F = _flange_poses(2, np.random.default_rng(4))
    with pytest.raises(DegeneratePoseSetError, match="at least 3 usable poses, got 2"):
        solve_hand_eye(F, _board_in_camera(F))


def test_parallel_rotation_axes_refused():
    # Rotations about the flange z only (e.g. turning joint 6): the mount's rotation about z stays unknown.
    base = _flange_poses(1, np.random.default_rng(5))[0]
    F = np.stack([base @ make_transform(rot_z(a), [0.01 * k, 0.0, 0.0]) for k, a in enumerate(np.linspace(0, 1.2, 6))])
    with pytest.raises(DegeneratePoseSetError, match="parallel axes"):
        check_pose_diversity(F)
    with pytest.raises(DegeneratePoseSetError, match="parallel axes"):
        solve_hand_eye(F, _board_in_camera(F))


def test_translation_only_refused():
    base = _flange_poses(1, np.random.default_rng(6))[0]
    F = np.stack([base @ make_transform(None, [0.02 * k, 0.0, 0.0]) for k in range(5)])
    with pytest.raises(DegeneratePoseSetError, match="rotate the camera about at least two axes"):
        check_pose_diversity(F)


def test_bad_inputs():
    F = _flange_poses(4, np.random.default_rng(7))
    with pytest.raises(ValueError, match="4 flange poses but 3 board poses"):
        solve_hand_eye(F, _board_in_camera(F)[:3])
    with pytest.raises(ValueError, match="unknown hand-eye method"):
        solve_hand_eye(F, _board_in_camera(F), methods=("shah",))
    with pytest.raises(ValueError, match=r"\(N, 4, 4\)"):
        solve_hand_eye(F[:, :3], _board_in_camera(F))
