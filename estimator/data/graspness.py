"""Point graspness labels exactly as GSNet's ``generate_graspness.py`` defines them.

For each object grasp point, ``graspness = #{(view, angle, depth): 0 < mu <= 0.8 and no scene
collision} / (300 * 12 * 4)``.  Each masked scene point (table included) takes the graspness of
its nearest object grasp point (all objects, no distance limit), and the frame is min-max
normalized.  The result is saved as ``graspness/scene_XXXX/{camera}/NNNN.npy``, shape
(N_masked, 1) float64, in row-major order of the masked pixels (mask = depth > 0 and the
GraspNet workspace mask), so a reader must rebuild exactly the same mask to index it.

A frame whose graspness is constant (e.g. no valid grasp at all) would divide by zero in GSNet;
here it is all zeros.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from numpy.typing import NDArray
from scipy.spatial import cKDTree

from estimator.geometry import transform_points

__all__ = ["GRASPNESS_MU_MAX", "best_views", "per_object_graspness", "point_graspness", "scene_graspness"]

GRASPNESS_MU_MAX = 0.8


def _valid(scores: NDArray, collision: NDArray | None, mu_max: float) -> NDArray[np.bool_]:
    valid = (scores > 0) & (scores <= mu_max)
    if collision is not None:
        if collision.shape != scores.shape:
            raise ValueError(f"collision shape {collision.shape} does not match scores shape {scores.shape}")
        valid &= ~collision
    return valid


def point_graspness(
    scores: NDArray, collision: NDArray[np.bool_] | None, mu_max: float = GRASPNESS_MU_MAX
) -> NDArray[np.float64]:
    """Graspness of each grasp point.

    Args:
        scores: (Np, V, A, D) minimal force-closure mu, -1 = invalid.
        collision: (Np, V, A, D) scene collision, or None.
        mu_max: largest mu that counts as a good grasp (GSNet: 0.8).

    Returns:
        (Np,) fraction of (view, angle, depth) cells that are valid and collision-free.
    """
    valid = _valid(scores, collision, mu_max)
    return valid.reshape(len(valid), -1).sum(axis=1) / float(np.prod(valid.shape[1:]))


def best_views(
    scores: NDArray, collision: NDArray[np.bool_] | None, mu_max: float = GRASPNESS_MU_MAX
) -> tuple[NDArray[np.int64], NDArray[np.bool_]]:
    """The view with the most valid collision-free (angle, depth) cells of each grasp point.

    Returns:
        (Np,) view index (ties: the lowest index) and (Np,) whether the point has any valid grasp.
    """
    valid = _valid(scores, collision, mu_max)
    counts = valid.reshape(valid.shape[0], valid.shape[1], -1).sum(axis=2)
    return np.argmax(counts, axis=1).astype(np.int64), counts.max(axis=1) > 0


def scene_graspness(
    cloud_masked: NDArray[np.float64],
    object_points: Sequence[NDArray],
    object_poses: Sequence[NDArray],
    object_graspness: Sequence[NDArray],
) -> NDArray[np.float64]:
    """Per-point graspness of a masked frame cloud, min-max normalized over the frame.

    Args:
        cloud_masked: (N, 3) masked scene points in the camera frame [m].
        object_points: per object, (Np_i, 3) grasp points in the object frame [m].
        object_poses: per object, (4, 4) or (3, 4) T_camera_object.
        object_graspness: per object, (Np_i,) from :func:`point_graspness`.

    Returns:
        (N, 1) float64 in [0, 1] (GSNet's file format).
    """
    if not (len(object_points) == len(object_poses) == len(object_graspness)):
        raise ValueError("object_points, object_poses and object_graspness must have one entry per object")
    cloud = np.asarray(cloud_masked, dtype=np.float64).reshape(-1, 3)
    if len(cloud) == 0:
        return np.zeros((0, 1))
    if not object_points or sum(len(p) for p in object_points) == 0:
        return np.zeros((len(cloud), 1))
    pts = []
    for p, pose in zip(object_points, object_poses):
        T = np.eye(4)
        T[:3, :] = np.asarray(pose, dtype=np.float64)[:3, :]
        pts.append(transform_points(T, p))
    grasp_points = np.concatenate(pts)
    values = np.concatenate([np.asarray(g, dtype=np.float64) for g in object_graspness])
    _, nearest = cKDTree(grasp_points).query(cloud, k=1)
    g = values[nearest]
    lo, hi = g.min(), g.max()
    g = (g - lo) / (hi - lo) if hi > lo else np.zeros_like(g)
    return g.reshape(-1, 1)


def per_object_graspness(graspness: NDArray, segment: NDArray) -> NDArray[np.float64]:
    """Graspness rescaled so that each object's best point in the frame has 1.

    GSNet's min-max over the whole frame leaves objects that the table blocks for most
    approaches (flat ones: a spoon, scissors, a brick) at 1e-4 of the frame's best, below any
    seed threshold, so a network trained on it never puts a seed on them.  Dividing by each
    object's own maximum keeps the order of points within an object and makes every object
    with a valid grasp a seed candidate.  Background points (segment 0) and objects without a
    valid grasp keep their value.

    Args:
        graspness: (N,) or (N, 1) frame-normalised graspness of the masked cloud.
        segment: (N,) segmentation label of the same points (0 = background, else object id + 1).

    Returns:
        the same shape as ``graspness``, float64 in [0, 1].
    """
    g = np.asarray(graspness, dtype=np.float64)
    seg = np.asarray(segment).reshape(-1)
    if seg.shape[0] != g.shape[0]:
        raise ValueError(f"segment has {seg.shape[0]} points, graspness {g.shape[0]}")
    flat = g.reshape(len(seg))
    peak = np.zeros(int(seg.max(initial=0)) + 1)
    np.maximum.at(peak, seg, flat)
    scale = np.where(peak > 0, peak, 1.0)
    scale[0] = 1.0
    return (flat / scale[seg]).reshape(g.shape)
