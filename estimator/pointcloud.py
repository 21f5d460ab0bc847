"""Point-cloud helpers shared by the estimators and the robot app (numpy and scipy, no torch).

Clouds are (N, 3) float arrays [m] in the frame their producer states.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.spatial import cKDTree

from estimator.cell import Box

__all__ = ["ball_pairs", "cloud_from_depth", "depth_image_points", "fit_table_plane", "measured_pixels",
           "pixel_points", "sample_indices", "sample_points", "voxel_downsample", "voxel_first_indices"]


def _intrinsics(K: ArrayLike) -> NDArray[np.float64]:
    K = np.asarray(K, dtype=np.float64)
    if K.shape != (3, 3) or K[0, 0] <= 0 or K[1, 1] <= 0:
        raise ValueError(f"K must be a (3, 3) intrinsic matrix with fx, fy > 0, got {K.tolist()}")
    return K


def depth_image_points(depth_m: ArrayLike, K: ArrayLike) -> NDArray[np.float64]:
    """The project's one back-projection: an organised cloud (H, W, 3) [m] in the camera frame,
    z = depth, x = (u - cx) z / fx, y = (v - cy) z / fy (pixel centres at integer u, v); a pixel
    without depth (0) gives (0, 0, 0)."""
    depth = np.asarray(depth_m, dtype=np.float64)
    if depth.ndim != 2:
        raise ValueError(f"depth_m must be an (H, W) image, got shape {depth.shape}")
    v, u = np.indices(depth.shape)
    return _back_project(u, v, depth, _intrinsics(K))


def _back_project(u: NDArray, v: NDArray, z: NDArray, K: NDArray[np.float64]) -> NDArray[np.float64]:
    """(..., 3) camera-frame points of pixels (u, v) at depth z (the formula of depth_image_points)."""
    return np.stack([(u - K[0, 2]) * z / K[0, 0], (v - K[1, 2]) * z / K[1, 1], z], axis=-1)


def measured_pixels(depth_m: ArrayLike) -> tuple[NDArray[np.int64], NDArray[np.int64], NDArray[np.floating]]:
    """(u, v, z): column and row (N,) and depth (N,) [m, the image's dtype] of the pixels of an
    (H, W) float depth image that have a measurement (finite, > 0), in row-major order."""
    depth = np.asarray(depth_m)
    if depth.ndim != 2:
        raise ValueError(f"depth_m must be an (H, W) image, got shape {depth.shape}")
    if not np.issubdtype(depth.dtype, np.floating):
        raise ValueError(f"depth_m must be float metres, got {depth.dtype} (millimetres? divide by 1000)")
    valid = np.isfinite(depth) & (depth > 0)
    v, u = np.nonzero(valid)  # only the measured pixels: this runs on every capture
    return u, v, depth[valid]


def pixel_points(u: NDArray, v: NDArray, z: NDArray, K: ArrayLike) -> NDArray[np.float64]:
    """(N, 3) camera-frame points [m] of pixels (u, v) (N,) at depth z (N,) [m]: the back-projection
    of :func:`depth_image_points`."""
    return _back_project(u, v, np.asarray(z, dtype=np.float64), _intrinsics(K))


def cloud_from_depth(
    depth_m: ArrayLike,
    K: ArrayLike,
    workspace: Box | None = None,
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
    points = pixel_points(*measured_pixels(depth_m), K)
    if workspace is not None:
        points = points[workspace.contains(points, T_box_camera)]
    return points


def sample_indices(n: int, num_points: int, rng: np.random.Generator) -> NDArray[np.int64]:
    """GSNet's sampling: ``num_points`` distinct indices of ``range(n)``, or all of them plus
    random repeats when ``n < num_points``.  ``n == 0`` raises ValueError."""
    if n <= 0:
        raise ValueError("cannot sample points from an empty cloud (the mask selects nothing)")
    if n >= num_points:
        return rng.choice(n, num_points, replace=False).astype(np.int64)
    return np.concatenate([np.arange(n), rng.choice(n, num_points - n, replace=True)]).astype(np.int64)


def sample_points(points: NDArray, num_points: int, rng: np.random.Generator) -> NDArray:
    """Exactly ``num_points`` rows of ``points`` chosen by :func:`sample_indices`."""
    index = sample_indices(len(points), num_points, rng)
    return points[index]


def _voxel_keys(points: NDArray, voxel_m: float) -> NDArray[np.int64]:
    """(N,) one int64 per voxel of side ``voxel_m`` of ``points`` (N >= 1, 3), ordered as the voxels'
    (x, y, z) indices: a 1-D ``np.unique`` is ~10x faster than ``axis=0`` on rows."""
    cells = np.floor(points / voxel_m).astype(np.int64)
    # column by column: numpy reduces an (N, 3) array along axis 0 ~10x slower
    cells -= [cells[:, i].min() for i in range(3)]
    extent = [cells[:, i].max() + 1 for i in range(3)]
    return (cells[:, 0] * extent[1] + cells[:, 1]) * extent[2] + cells[:, 2]


def voxel_downsample(points: NDArray, voxel_size_m: float) -> NDArray[np.float64]:
    """(P, 3) centroids of the occupied voxels of ``points`` (N, 3)."""
    if len(points) == 0:
        return np.zeros((0, 3))
    _, inverse, counts = np.unique(_voxel_keys(points, voxel_size_m), return_inverse=True, return_counts=True)
    sums = np.stack([np.bincount(inverse, weights=points[:, i], minlength=len(counts)) for i in range(3)], axis=1)
    return sums / counts[:, None]


def voxel_first_indices(points: ArrayLike, voxel_m: float) -> NDArray[np.int64]:
    """Indices (ascending) of the first point of ``points`` (N, 3) in each occupied voxel of side ``voxel_m``."""
    p = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    if len(p) == 0:
        return np.zeros(0, dtype=np.int64)
    _, first = np.unique(_voxel_keys(p, voxel_m), return_index=True)
    return np.sort(first)


def fit_table_plane(points: NDArray, distance_m: float, iterations: int, seed: int, max_scored: int = 4096
                    ) -> tuple[NDArray[np.bool_], NDArray[np.float64], float] | None:
    """The dominant plane of a cloud in its camera frame, if it is large enough to be the table.

    Seeded RANSAC over point triples (Open3D's threaded one is not reproducible across runs), then a
    least-squares refit on the inliers.  Hypotheses are scored on every k-th point, at most
    ``max_scored`` of them: the table holds thousands of points, so the winner is the same plane (on
    24 mock views of 20-30k points, at most 3 of the refit's inliers differ) at a sixteenth of the cost.

    Args:
        points: (N, 3) cloud in the camera frame [m].
        distance_m: inlier distance [m].
        iterations: plane hypotheses tried.
        seed: RANSAC seed.
        max_scored: points each hypothesis is scored on (evenly strided through the cloud).

    Returns:
        (inliers (N,) bool, "up" (3,): the unit normal toward the camera, offset: a point's height
        above the table is up . p + offset [m]), or None when the best plane holds at most 20 % of
        the points.
    """
    rng = np.random.default_rng(seed)
    triples = points[rng.integers(0, len(points), size=(iterations, 3))]
    normals = np.cross(triples[:, 1] - triples[:, 0], triples[:, 2] - triples[:, 0])
    length = np.linalg.norm(normals, axis=1)
    ok = length > 1e-9
    normals, triples = normals[ok] / length[ok, None], triples[ok]
    if len(normals) == 0:
        return None
    scored = points[::max(1, -(-len(points) // max_scored))]
    offsets = np.einsum("hj,hj->h", triples[:, 0], normals)
    inliers = np.count_nonzero(np.abs(scored @ normals.T - offsets) < distance_m, axis=0)  # (h,)
    best = int(np.argmax(inliers))  # the first of the best, as a sequential search would keep
    mask = np.abs((points - triples[best, 0]) @ normals[best]) < distance_m
    if mask.sum() <= 0.2 * len(points):
        return None
    inliers = points[mask]
    centre = inliers.mean(axis=0)
    up = np.linalg.svd(inliers - centre, full_matrices=False)[2][2]
    if up @ -centre < 0:  # the camera (origin) is above the table
        up = -up
    return np.abs((points - centre) @ up) < distance_m, up, -float(centre @ up)


def ball_pairs(centres: NDArray, tree: cKDTree, radius: float,
               group: int = 1) -> tuple[NDArray[np.int64], NDArray[np.int64]]:
    """(owner, point) index pairs, each once, of the ``tree`` points within ``radius`` of any of the
    (M, 3) ``centres``; centre c belongs to owner c // ``group`` (runs of ``group`` centres share one).
    Sorted by owner, then point: the order of ``tree.query_ball_point(centres, radius)``'s lists for
    ``group`` 1, without building them (a Python list per centre costs ~10x more on 10^5 pairs)."""
    centres = np.asarray(centres, dtype=np.float64).reshape(-1, 3)
    if len(centres) == 0 or tree.n == 0:
        return np.zeros(0, dtype=np.int64), np.zeros(0, dtype=np.int64)
    hits = cKDTree(centres).sparse_distance_matrix(tree, radius, output_type="ndarray")
    n = tree.n
    key = np.sort(hits["i"].astype(np.int64) // group * n + hits["j"].astype(np.int64))
    first = np.ones(len(key), dtype=bool)
    first[1:] = key[1:] != key[:-1]
    key = key[first]  # np.unique(key), ~8x faster on these
    return key // n, key % n
