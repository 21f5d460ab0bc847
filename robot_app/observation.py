"""Observation poses: where the wrist camera looks from, and point clouds from its frames.

The reference view looks straight down from ``ref_height_m`` above the workspace centre (the
paper's 0.6 m); auxiliary candidates are camera positions relative to the workspace centre, each
looking at it; the first reachable one is used.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from estimator.geometry import invert, make_transform, transform_points

__all__ = ["WorkspaceBox", "camera_to_flange_target", "depth_to_points", "look_at", "workspace_points"]


def look_at(eye_base: NDArray, target_base: NDArray, up_hint_base: NDArray = (1.0, 0.0, 0.0)) -> NDArray[np.float64]:
    """T_base_camera (4, 4) of an OpenCV camera (z forward, x right, y down) at ``eye`` looking at ``target``.

    ``up_hint_base`` sets which base direction appears "up" in the image (camera -y); it must not be
    parallel to the viewing direction.
    """
    eye = np.asarray(eye_base, dtype=np.float64)
    z = np.asarray(target_base, dtype=np.float64) - eye
    norm = np.linalg.norm(z)
    if norm < 1e-9:
        raise ValueError("look_at: eye and target coincide")
    z /= norm
    up = np.asarray(up_hint_base, dtype=np.float64)
    x = np.cross(-up, z)
    if np.linalg.norm(x) < 1e-6:
        raise ValueError(f"look_at: up hint {up.tolist()} is parallel to the viewing direction")
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    return make_transform(np.stack([x, y, z], axis=1), eye)


def depth_to_points(depth_m: NDArray, K: NDArray) -> NDArray[np.float64]:
    """Valid pixels of a depth image (H, W) [m] -> points (N, 3) in the camera frame (row-major order)."""
    depth = np.asarray(depth_m, dtype=np.float64)
    v, u = np.nonzero(depth > 0)
    z = depth[v, u]
    x = (u - K[0, 2]) * z / K[0, 0]
    y = (v - K[1, 2]) * z / K[1, 1]
    return np.stack([x, y, z], axis=1)


@dataclass(frozen=True)
class WorkspaceBox:
    """An axis-aligned box in the base frame: ``lo`` and ``hi`` corners (3,) [m]."""

    lo: NDArray[np.float64]
    hi: NDArray[np.float64]

    def contains(self, points_base: NDArray) -> NDArray[np.bool_]:
        p = np.asarray(points_base)
        return np.all((p >= self.lo) & (p <= self.hi), axis=1)


def workspace_points(depth_m: NDArray, K: NDArray, T_base_camera: NDArray, box: WorkspaceBox) -> NDArray[np.float64]:
    """Points (N, 3) of a depth frame inside ``box``, in the *camera* frame."""
    p_cam = depth_to_points(depth_m, K)
    keep = box.contains(transform_points(T_base_camera, p_cam))
    return p_cam[keep]


def camera_to_flange_target(T_base_camera: NDArray, T_flange_camera: NDArray) -> NDArray[np.float64]:
    """The flange pose that puts the camera at ``T_base_camera``."""
    return np.asarray(T_base_camera) @ invert(T_flange_camera)
