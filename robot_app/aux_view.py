"""Choosing the auxiliary view per cycle: the reachable candidate that sees most of what the
reference view could not (``observation.aux_choice: occlusion``; issue 17's row beyond the paper,
which fixes its aux pose).

The workspace volume is cut into cubes of ``voxel_m``.  The reference depth image sorts every cube
centre it projects to (depth is the camera-frame z, as the RealSense reports it):

* *surface*: within one cube side of the measured depth (the cube holds a seen surface; a band of
  two cubes, so that depth noise cannot make the cubes resting on the table occluded);
* *occluded*: more than one cube side behind it, or where the pixel has no depth or the centre
  falls outside the image (the reference view cannot tell what is there);
* *free*: in front of the measured surface (seen empty).

A candidate camera *sees* an occluded cube when the cube centre projects into its image in front
of it and the straight line from the centre to the camera, sampled every half cube, crosses only
free cubes (or leaves the grid).  An occluded cube on the way blocks: it may hold the object, and
an object's inside is occluded from every side, so only the unknown volume a candidate looks
*into* counts (the frontier it faces, and the shadows it sees across free space).  The
candidate's own depth is unknown before it moves, so this is all the choice can use.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from estimator.cell import Box

__all__ = ["FREE", "OCCLUDED", "SURFACE", "occluded_seen", "reference_occupancy"]

FREE, SURFACE, OCCLUDED = 0, 1, 2
#: Occluded cubes tested per batch (bounds the (batch, samples, 3) ray array to ~50 MB).
BATCH = 2048


def _grid(box: Box, voxel_m: float) -> tuple[NDArray[np.float64], NDArray[np.int64]]:
    """(G, 3) cube centres filling ``box`` and the grid's shape (3,)."""
    shape = np.maximum(np.floor((box.hi - box.lo) / voxel_m).astype(np.int64), 1)
    axes = [box.lo[k] + voxel_m * (np.arange(shape[k]) + 0.5) for k in range(3)]
    return np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3), shape


def _project(points_base: NDArray, T_base_cam: NDArray, K: NDArray, image_hw: tuple[int, int]
             ) -> tuple[NDArray[np.float64], NDArray[np.int64], NDArray[np.int64], NDArray[np.bool_]]:
    """(camera z, pixel row, pixel column, inside the image and in front) of (N, 3) base points."""
    T_cam_base = np.linalg.inv(T_base_cam)
    p = points_base @ T_cam_base[:3, :3].T + T_cam_base[:3, 3]
    z = p[:, 2]
    with np.errstate(divide="ignore", invalid="ignore"):
        col = np.floor(K[0, 0] * p[:, 0] / z + K[0, 2]).astype(np.int64, copy=False)
        row = np.floor(K[1, 1] * p[:, 1] / z + K[1, 2]).astype(np.int64, copy=False)
    inside = (z > 1e-3) & (col >= 0) & (col < image_hw[1]) & (row >= 0) & (row < image_hw[0])
    return z, row, col, inside


def reference_occupancy(depth_m: NDArray, K: NDArray, T_base_ref: NDArray, box: Box, voxel_m: float
                        ) -> tuple[NDArray[np.float64], NDArray[np.int8], NDArray[np.int64]]:
    """The reference view's verdict on every cube of ``box`` (module docstring).

    Args:
        depth_m: (H, W) reference depth [m], 0 where unmeasured.
        K: (3, 3) intrinsics.
        T_base_ref: (4, 4) reference camera pose in the base frame.
        box: the volume to judge, base frame [m].
        voxel_m: cube side [m].

    Returns:
        (G, 3) cube centres [m, base], (G,) FREE / SURFACE / OCCLUDED, and the grid shape (3,).
    """
    centres, shape = _grid(box, voxel_m)
    z, row, col, inside = _project(centres, T_base_ref, K, depth_m.shape)
    measured = np.zeros(len(centres))
    measured[inside] = depth_m[row[inside], col[inside]]
    state = np.full(len(centres), OCCLUDED, dtype=np.int8)
    seen = inside & (measured > 0)
    state[seen & (z < measured - voxel_m)] = FREE
    state[seen & (np.abs(z - measured) <= voxel_m)] = SURFACE
    return centres, state, shape


def occluded_seen(depth_m: NDArray, K: NDArray, T_base_ref: NDArray, box: Box,
                  T_base_candidates: list[NDArray], voxel_m: float = 0.01) -> NDArray[np.int64]:
    """(C,) how many of the reference view's occluded cubes each candidate camera would see.

    Args as :func:`reference_occupancy`; ``T_base_candidates``: (4, 4) candidate camera poses
    (same intrinsics and image size as the reference camera).
    """
    centres, state, shape = reference_occupancy(depth_m, K, T_base_ref, box, voxel_m)
    opaque = (state != FREE).reshape(tuple(shape))
    targets = centres[state == OCCLUDED]
    target_cells = np.floor((targets - box.lo) / voxel_m).astype(np.int64)
    lo, step = box.lo, 0.5 * voxel_m
    counts = np.zeros(len(T_base_candidates), dtype=np.int64)
    for c, T in enumerate(T_base_candidates):
        _, _, _, in_view = _project(targets, T, K, depth_m.shape)
        eye = np.asarray(T, dtype=np.float64)[:3, 3]
        for start in range(0, len(targets), BATCH):
            mine = in_view[start:start + BATCH]
            t, own = targets[start:start + BATCH][mine], target_cells[start:start + BATCH][mine]
            if len(t) == 0:
                continue
            to_eye = eye - t
            length = np.linalg.norm(to_eye, axis=1)
            k = np.arange(1, int(np.ceil(length.max() / step)) + 1) * step  # (S,) distances along the ray
            samples = t[:, None, :] + (to_eye / length[:, None])[:, None, :] * k[None, :, None]
            cell = np.floor((samples - lo) / voxel_m).astype(np.int64)
            in_grid = np.all((cell >= 0) & (cell < shape), axis=2) & (k[None, :] < length[:, None])
            cell = np.where(in_grid[..., None], cell, 0)
            elsewhere = np.any(cell != own[:, None, :], axis=2)  # not the target cube itself
            blocked = in_grid & elsewhere & opaque[cell[..., 0], cell[..., 1], cell[..., 2]]
            counts[c] += int(np.count_nonzero(~blocked.any(axis=1)))
    return counts
