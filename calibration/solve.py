"""Eye-in-hand AX = XB with all five OpenCV methods, residuals, board consistency, and a degeneracy check.

Notation for pose ``i``: ``F_i = T_base_flange`` (robot FK, OpenCV's gripper2base), ``C_i = T_camera_board``
(PnP, OpenCV's target2cam), unknown ``X = T_flange_camera`` (OpenCV's cam2gripper).  The board is fixed in
the base, so ``F_i X C_i = T_base_board`` for every i, and for each pair (i, j):

    A_ij X = X B_ij,  A_ij = F_i^-1 F_j (flange motion),  B_ij = C_i C_j^-1 (camera motion).

The residual of a pair is ``E = (A X)^-1 (X B)``: its rotation angle [deg] and translation norm [mm].
Methods are ranked by ``score_mm = rms translation residual + lever * rms rotation residual`` (rotation in
rad, ``lever`` the median camera-board distance in mm): the residual expressed as a displacement at the board.

Example:
    >>> result = solve_hand_eye(T_base_flange, T_camera_board)      # doctest: +SKIP
    >>> result.best.method, result.best.T_flange_camera              # doctest: +SKIP
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.spatial.transform import Rotation

from estimator.geometry import invert, make_transform, rotation_angle

__all__ = [
    "METHODS",
    "BoardConsistency",
    "DegeneratePoseSetError",
    "HandEyeResult",
    "HandEyeSolution",
    "Residuals",
    "ax_xb_residuals",
    "board_consistency",
    "check_pose_diversity",
    "pair_residuals",
    "solve_hand_eye",
]

METHODS: dict[str, int] = {
    "tsai": cv2.CALIB_HAND_EYE_TSAI,
    "park": cv2.CALIB_HAND_EYE_PARK,
    "horaud": cv2.CALIB_HAND_EYE_HORAUD,
    "andreff": cv2.CALIB_HAND_EYE_ANDREFF,
    "daniilidis": cv2.CALIB_HAND_EYE_DANIILIDIS,
}


class DegeneratePoseSetError(ValueError):
    """The poses cannot determine T_flange_camera: too few, or all rotations about parallel axes."""


@dataclass(frozen=True)
class Residuals:
    """AX - XB residuals over all pose pairs: rotation [deg] and translation [mm], RMS and max."""

    rotation_deg_rms: float
    rotation_deg_max: float
    translation_mm_rms: float
    translation_mm_max: float
    pairs: int


@dataclass(frozen=True)
class BoardConsistency:
    """Spread of ``T_base_board = F_i X C_i`` across poses: board centre position [mm] and rotation [deg],
    each as RMS and max deviation from the mean pose."""

    position_mm_rms: float
    position_mm_max: float
    rotation_deg_rms: float
    rotation_deg_max: float


@dataclass(frozen=True)
class HandEyeSolution:
    """One method's answer: ``T_flange_camera`` (4, 4), its residuals, board consistency, mean ``T_base_board``."""

    method: str
    T_flange_camera: NDArray[np.float64]
    residuals: Residuals
    consistency: BoardConsistency
    T_base_board: NDArray[np.float64]
    score_mm: float


@dataclass(frozen=True)
class HandEyeResult:
    """All methods' solutions, best (lowest ``score_mm``) first; ``failed`` maps a method to OpenCV's error."""

    solutions: tuple[HandEyeSolution, ...]
    failed: dict[str, str]
    pose_count: int

    @property
    def best(self) -> HandEyeSolution:
        return self.solutions[0]

    def table(self) -> str:
        """A fixed-width text table of every method's residuals and board consistency."""
        head = (f"{'method':<11}{'score mm':>9}{'AX-XB rot deg':>15}{'(max)':>7}{'AX-XB t mm':>12}{'(max)':>7}"
                f"{'board pos mm':>14}{'(max)':>7}{'board rot deg':>15}{'(max)':>7}")
        rows = [head]
        for s in self.solutions:
            r, c = s.residuals, s.consistency
            rows.append(
                f"{s.method:<11}{s.score_mm:>9.3f}{r.rotation_deg_rms:>15.4f}{r.rotation_deg_max:>7.3f}"
                f"{r.translation_mm_rms:>12.3f}{r.translation_mm_max:>7.2f}{c.position_mm_rms:>14.3f}"
                f"{c.position_mm_max:>7.2f}{c.rotation_deg_rms:>15.4f}{c.rotation_deg_max:>7.3f}"
            )
        rows += [f"{name:<11}failed: {why}" for name, why in self.failed.items()]
        return "\n".join(rows)


def _stack(T: ArrayLike, name: str) -> NDArray[np.float64]:
    T = np.asarray(T, dtype=np.float64)
    if T.ndim != 3 or T.shape[1:] != (4, 4):
        raise ValueError(f"{name} must be (N, 4, 4) transforms, got shape {T.shape}")
    if not np.all(np.isfinite(T)):
        raise ValueError(f"{name} contains non-finite values")
    return T


def _pairs(n: int) -> tuple[NDArray[np.intp], NDArray[np.intp]]:
    return np.triu_indices(n, k=1)


def check_pose_diversity(
    T_base_flange: ArrayLike, min_rotation_deg: float = 5.0, min_axis_angle_deg: float = 10.0
) -> None:
    """Refuse pose sets that cannot determine ``X``.

    AX = XB needs at least 3 poses and two relative motions whose rotation axes are not parallel (OpenCV's
    requirement).  Motions rotating less than ``min_rotation_deg`` carry no usable axis.

    Raises:
        DegeneratePoseSetError: with the reason (too few poses, too little rotation, or parallel axes only).
    """
    F = _stack(T_base_flange, "T_base_flange")
    if len(F) < 3:
        raise DegeneratePoseSetError(f"hand-eye calibration needs at least 3 usable poses, got {len(F)}")
    i, j = _pairs(len(F))
    rel = np.swapaxes(F[i, :3, :3], 1, 2) @ F[j, :3, :3]
    rotvec = Rotation.from_matrix(rel).as_rotvec()
    angle = np.linalg.norm(rotvec, axis=1)
    moving = angle > np.deg2rad(min_rotation_deg)
    if not np.any(moving):
        raise DegeneratePoseSetError(
            f"the {len(F)} poses differ in rotation by at most {np.rad2deg(angle.max()):.2f} deg "
            f"(< {min_rotation_deg} deg): rotate the camera about at least two axes"
        )
    # The axis of A_ij in flange coordinates is R_X times that of B_ij, so X's rotation about it stays free
    # unless the axes (in flange coordinates, as lines: compare |cos|) span two directions.
    axes = rotvec[moving] / angle[moving, None]
    cos = np.abs(axes @ axes.T)
    widest = np.rad2deg(np.arccos(np.clip(cos.min(), 0.0, 1.0)))
    if widest < min_axis_angle_deg:
        raise DegeneratePoseSetError(
            f"all {len(axes)} motions rotate about parallel axes (widest angle between axes {widest:.2f} deg "
            f"< {min_axis_angle_deg} deg): rotate the camera about at least two different axes"
        )


def pair_residuals(
    T_base_flange: ArrayLike, T_camera_board: ArrayLike, T_flange_camera: ArrayLike
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.intp], NDArray[np.intp]]:
    """Per pair i < j (module docstring): rotation residual [deg] (P,), translation residual [mm] (P,),
    and the pose indices i (P,) and j (P,)."""
    F = _stack(T_base_flange, "T_base_flange")
    C = _stack(T_camera_board, "T_camera_board")
    X = np.asarray(T_flange_camera, dtype=np.float64)
    i, j = _pairs(len(F))
    A = invert(F[i]) @ F[j]
    B = C[i] @ invert(C[j])
    E = invert(A @ X) @ (X @ B)
    rot = np.rad2deg(rotation_angle(E[:, :3, :3], np.eye(3)))
    trans = 1000.0 * np.linalg.norm(E[:, :3, 3], axis=1)
    return rot, trans, i, j


def ax_xb_residuals(T_base_flange: ArrayLike, T_camera_board: ArrayLike, T_flange_camera: ArrayLike) -> Residuals:
    """Residuals of ``A_ij X = X B_ij`` over all pairs i < j (module docstring), as RMS and max."""
    rot, trans, _, _ = pair_residuals(T_base_flange, T_camera_board, T_flange_camera)
    return Residuals(
        rotation_deg_rms=float(np.sqrt(np.mean(rot**2))),
        rotation_deg_max=float(rot.max()),
        translation_mm_rms=float(np.sqrt(np.mean(trans**2))),
        translation_mm_max=float(trans.max()),
        pairs=len(rot),
    )


def board_consistency(
    T_base_flange: ArrayLike, T_camera_board: ArrayLike, T_flange_camera: ArrayLike, point_board: ArrayLike
) -> tuple[BoardConsistency, NDArray[np.float64]]:
    """Spread of the board pose in the base frame across poses, and the mean ``T_base_board`` (4, 4).

    ``point_board`` (3,) is where positions are compared (the board centre: the origin sits in a corner).
    """
    F = _stack(T_base_flange, "T_base_flange")
    C = _stack(T_camera_board, "T_camera_board")
    P = F @ np.asarray(T_flange_camera, dtype=np.float64) @ C
    mean_rot = Rotation.from_matrix(P[:, :3, :3]).mean().as_matrix()
    point = np.asarray(point_board, dtype=np.float64)
    centres = P[:, :3, :3] @ point + P[:, :3, 3]
    mean_centre = centres.mean(axis=0)
    pos = 1000.0 * np.linalg.norm(centres - mean_centre, axis=1)
    rot = np.rad2deg(rotation_angle(P[:, :3, :3], mean_rot))
    T_mean = make_transform(mean_rot, mean_centre - mean_rot @ point)
    stats = BoardConsistency(
        position_mm_rms=float(np.sqrt(np.mean(pos**2))),
        position_mm_max=float(pos.max()),
        rotation_deg_rms=float(np.sqrt(np.mean(rot**2))),
        rotation_deg_max=float(rot.max()),
    )
    return stats, T_mean


def _orthonormal(R: NDArray[np.float64]) -> NDArray[np.float64]:
    U, _, Vt = np.linalg.svd(R)
    D = np.diag([1.0, 1.0, np.sign(np.linalg.det(U @ Vt))])
    return U @ D @ Vt


def solve_hand_eye(
    T_base_flange: ArrayLike,
    T_camera_board: ArrayLike,
    point_board: ArrayLike = (0.0, 0.0, 0.0),
    methods: tuple[str, ...] = tuple(METHODS),
) -> HandEyeResult:
    """Solve ``X = T_flange_camera`` from N pose pairs with each OpenCV method, best first.

    Args:
        T_base_flange: (N, 4, 4) flange poses from forward kinematics of the measured joints.
        T_camera_board: (N, 4, 4) board poses from PnP, same order.
        point_board: (3,) board point for the consistency statistics (the board centre).
        methods: names from ``METHODS``.

    Raises:
        DegeneratePoseSetError: fewer than 3 poses or rotations about parallel axes only.
        ValueError: mismatched inputs or an unknown method.
        RuntimeError: every method failed.
    """
    F = _stack(T_base_flange, "T_base_flange")
    C = _stack(T_camera_board, "T_camera_board")
    if len(F) != len(C):
        raise ValueError(f"{len(F)} flange poses but {len(C)} board poses")
    unknown = sorted(set(methods) - set(METHODS))
    if unknown or not methods:
        raise ValueError(f"unknown hand-eye method(s) {unknown or methods!r}; known: {', '.join(METHODS)}")
    check_pose_diversity(F)
    point = np.asarray(point_board, dtype=np.float64)
    lever_mm = 1000.0 * float(np.median(np.linalg.norm(C[:, :3, :3] @ point + C[:, :3, 3], axis=1)))
    solutions, failed = [], {}
    for name in methods:
        try:
            R, t = cv2.calibrateHandEye(
                list(F[:, :3, :3]), list(F[:, :3, 3]), list(C[:, :3, :3]), list(C[:, :3, 3]), method=METHODS[name]
            )
        except cv2.error as exc:
            failed[name] = str(exc).strip().splitlines()[-1]
            continue
        if R is None or not (np.all(np.isfinite(R)) and np.all(np.isfinite(t))):
            failed[name] = "non-finite solution"
            continue
        X = make_transform(_orthonormal(np.asarray(R)), np.asarray(t).reshape(3))
        res = ax_xb_residuals(F, C, X)
        cons, T_base_board = board_consistency(F, C, X, point_board)
        score = res.translation_mm_rms + lever_mm * np.deg2rad(res.rotation_deg_rms)
        solutions.append(HandEyeSolution(name, X, res, cons, T_base_board, float(score)))
    if not solutions:
        raise RuntimeError(f"every hand-eye method failed: {failed}")
    solutions.sort(key=lambda s: s.score_mm)
    return HandEyeResult(tuple(solutions), failed, len(F))

