"""Refine each capture on the table plane, whose height in the base frame is known.

Two errors move every observed point, and so every grasp, by millimetres:

* the hand-eye calibration leaves a few tenths of a degree, and the camera sits 0.3-0.6 m from
  the objects: a 0.5 deg tilt moves grasps about 5 mm sideways;
* a stereo depth camera's depth scale is off by about a percent (the D435's per-frame scale;
  Intel's "tare" calibration corrects it against a flat target at a known distance): 6 mm at 0.6 m.

The table is a large plane at a known height (``cell.table_origin_base_m``), seen in every
capture.  Its fitted normal measures the camera's tilt about the two axes in the table plane; its
distance from the camera, against the distance the kinematics give, measures the depth scale.
The camera's turn about the table normal and its shift along the table are not observable this
way and stay as they are; a shift along the normal is read as depth scale (at the table they are
the same, at the top of a 10 cm object they differ by a tenth of the error).

:func:`refine_on_table` fits the plane (``estimator.pointcloud.fit_table_plane``) to the points
the kinematic pose puts near the table and returns the pose turned about the camera centre by the
smallest rotation that levels the plane, and the depth scale to divide the depth image by.  A
correction larger than the configured limits is not applied (the calibration or the cell's table
height is wrong, or the plane is not the table): the caller logs it.  A table that appears nearer
than the limits allow is not found at all (no plane, nothing applied).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from estimator.geometry import transform_points
from estimator.pointcloud import fit_table_plane

__all__ = ["TableRefinement", "refine_on_table"]


@dataclass(frozen=True)
class TableRefinement:
    """The outcome of :func:`refine_on_table`.

    Attributes:
        T_base_camera: (4, 4) the refined pose when ``applied``, else the kinematic one.
        depth_scale: observed / true depth: divide the depth image by it (1 unless ``applied``).
        applied: the correction was within the limits and is in the two fields above.
        tilt_deg: angle between the fitted and the expected table normal [deg] (nan: no plane).
        scale_error: observed / expected distance of the table plane from the camera, minus 1
            (nan: no plane).
        inliers: table points the plane was fitted to (0: no plane found).
    """

    T_base_camera: NDArray[np.float64]
    depth_scale: float
    applied: bool
    tilt_deg: float
    scale_error: float
    inliers: int


def _rotation_between(a: NDArray[np.float64], b: NDArray[np.float64]) -> NDArray[np.float64]:
    """The smallest rotation taking unit vector ``a`` to unit vector ``b`` (Rodrigues); a and b
    are never opposite here (both point from the table toward the camera)."""
    v, c = np.cross(a, b), float(a @ b)
    vx = np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])
    return np.eye(3) + vx + vx @ vx / (1.0 + c)


def refine_on_table(points_cam: NDArray, T_base_camera: NDArray, table_z_base_m: float, *,
                    max_tilt_deg: float, max_scale_error: float, distance_m: float = 0.004,
                    iterations: int = 100, seed: int = 0, max_points: int = 20000) -> TableRefinement:
    """Level ``T_base_camera`` on the observed table and measure the depth scale (module docstring).

    Args:
        points_cam: (N, 3) the capture's cloud in its camera frame [m].
        T_base_camera: (4, 4) the camera pose from kinematics and the hand-eye calibration; the
            camera must be above the table.
        table_z_base_m: the table surface's height in the base frame (its normal is base +z) [m].
        max_tilt_deg, max_scale_error: the largest correction applied.
        distance_m: plane inlier distance [m].
        iterations, seed: RANSAC hypotheses and their seed.
        max_points: the cloud is strided down to at most this many points first.
    """
    T = np.asarray(T_base_camera, dtype=np.float64)
    points_cam = np.asarray(points_cam, dtype=np.float64).reshape(-1, 3)
    points_cam = points_cam[::max(1, -(-len(points_cam) // max_points))]  # a plane needs no more
    height_m = float(T[2, 3] - table_z_base_m)
    # Nothing lies below the table, but box tops above it are planes too: keep the points the
    # kinematic pose puts at most the largest applied scale error above the table.
    near = transform_points(T, points_cam)[:, 2] < table_z_base_m + max_scale_error * height_m + distance_m
    plane = fit_table_plane(points_cam[near], distance_m, iterations, seed) if near.sum() >= 3 else None
    if plane is None:
        return TableRefinement(T, 1.0, False, float("nan"), float("nan"), 0)
    inliers, up_cam, offset = plane
    up_expected = T[:3, :3].T @ np.array([0.0, 0.0, 1.0])  # base +z in the camera frame
    tilt_deg = float(np.degrees(np.arccos(np.clip(up_cam @ up_expected, -1.0, 1.0))))
    # The camera centre is ``offset`` above the fitted plane (its height is up . 0 + offset).
    scale = offset / height_m
    applied = tilt_deg <= max_tilt_deg and abs(scale - 1.0) <= max_scale_error
    if not applied:
        return TableRefinement(T, 1.0, False, tilt_deg, scale - 1.0, int(inliers.sum()))
    fix = np.eye(4)
    fix[:3, :3] = _rotation_between(up_cam, up_expected)
    return TableRefinement(T @ fix, float(scale), True, tilt_deg, scale - 1.0, int(inliers.sum()))
