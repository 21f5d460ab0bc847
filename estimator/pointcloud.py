"""Point-cloud helpers shared by the estimators and the robot app (numpy only, no torch).

Clouds are (N, 3) float arrays [m] in the frame their producer states.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from estimator.geometry import transform_points
from estimator.model.config import WorkspaceBox

__all__ = ["cloud_from_depth", "in_box", "sample_points", "voxel_downsample", "voxel_first_indices"]


def in_box(points: NDArray, box: WorkspaceBox, T_box_points: ArrayLike | None = None) -> NDArray[np.bool_]:
    """(N,) bool: points (N, 3), moved into the box frame by ``T_box_points`` (identity when
    None), lie inside ``box`` (bounds inclusive)."""
    p = points if T_box_points is None else transform_points(T_box_points, points)
    return np.all((p >= np.asarray(box.min_m)) & (p <= np.asarray(box.max_m)), axis=1)


def cloud_from_depth(
    depth_m: ArrayLike,
    K: ArrayLike,
    workspace: WorkspaceBox | None = None,
    T_box_camera: ArrayLike | None = None,
) -> NDArray[np.float64]:
    """Back-project a depth image into a camera-frame cloud.

    Args:
        depth_m: (H, W) float depth [m]; 0, negative or non-finite pixels have no measurement.
        K: (3, 3) intrinsics [[fx, 0, cx], [0, fy, cy], [0, 0, 1]].
        workspace: keep only points inside this box (None keeps all).
        T_box_camera: (4, 4) camera -> box frame, when the box is not in the camera frame.

    Returns:
        (N, 3) float64 points in the camera frame [m], in row-major pixel order.
    """
    depth = np.asarray(depth_m)
    if depth.ndim != 2:
        raise ValueError(f"depth_m must be an (H, W) image, got shape {depth.shape}")
    if not np.issubdtype(depth.dtype, np.floating):
        raise ValueError(f"depth_m must be float metres, got {depth.dtype} (millimetres? divide by 1000)")
    K = np.asarray(K, dtype=np.float64)
    if K.shape != (3, 3) or K[0, 0] <= 0 or K[1, 1] <= 0:
        raise ValueError(f"K must be a (3, 3) intrinsic matrix with fx, fy > 0, got {K.tolist()}")
    v, u = np.indices(depth.shape)
    z = depth.astype(np.float64)
    valid = np.isfinite(z) & (z > 0)
    z = z[valid]
    x = (u[valid] - K[0, 2]) * z / K[0, 0]
    y = (v[valid] - K[1, 2]) * z / K[1, 1]
    points = np.stack([x, y, z], axis=1)
    if workspace is not None:
        points = points[in_box(points, workspace, T_box_camera)]
    return points


def sample_points(points: NDArray, num_points: int, rng: np.random.Generator) -> NDArray:
    """Exactly ``num_points`` rows: a random subset, or (GSNet) all rows plus random repeats."""
    n = len(points)
    if n >= num_points:
        index = rng.choice(n, num_points, replace=False)
    else:
        index = np.concatenate([np.arange(n), rng.choice(n, num_points - n, replace=True)])
    return points[index]


def voxel_downsample(points: NDArray, voxel_size_m: float) -> NDArray[np.float64]:
    """(P, 3) centroids of the occupied voxels of ``points`` (N, 3)."""
    if len(points) == 0:
        return np.zeros((0, 3))
    cells = np.floor(points / voxel_size_m).astype(np.int64)
    cells -= cells.min(axis=0)
    extent = cells.max(axis=0) + 1
    keys = (cells[:, 0] * extent[1] + cells[:, 1]) * extent[2] + cells[:, 2]  # 1-D keys: much faster than axis=0
    _, inverse, counts = np.unique(keys, return_inverse=True, return_counts=True)
    sums = np.stack([np.bincount(inverse, weights=points[:, i], minlength=len(counts)) for i in range(3)], axis=1)
    return sums / counts[:, None]


def voxel_first_indices(points: ArrayLike, voxel_m: float) -> NDArray[np.int64]:
    """Indices (ascending) of the first point of ``points`` (N, 3) in each occupied voxel of side ``voxel_m``."""
    p = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    if len(p) == 0:
        return np.zeros(0, dtype=np.int64)
    _, first = np.unique(np.floor(p / voxel_m).astype(np.int64), axis=0, return_index=True)
    return np.sort(first)
