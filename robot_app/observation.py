"""Point clouds from the wrist camera's frames, and the flange pose that puts the camera at a pose."""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from estimator.geometry import invert

__all__ = ["camera_to_flange_target", "depth_to_points"]


def depth_to_points(depth_m: NDArray, K: NDArray) -> NDArray[np.float64]:
    """Valid pixels of a depth image (H, W) [m] -> points (N, 3) in the camera frame (row-major order)."""
    depth = np.asarray(depth_m, dtype=np.float64)
    v, u = np.nonzero(depth > 0)
    z = depth[v, u]
    x = (u - K[0, 2]) * z / K[0, 0]
    y = (v - K[1, 2]) * z / K[1, 1]
    return np.stack([x, y, z], axis=1)


def camera_to_flange_target(T_base_camera: NDArray, T_flange_camera: NDArray) -> NDArray[np.float64]:
    """The flange pose that puts the camera at ``T_base_camera``."""
    return np.asarray(T_base_camera) @ invert(T_flange_camera)
