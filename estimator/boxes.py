"""Oriented boxes of a parallel-jaw gripper and counting points inside them (numpy and scipy only).

:func:`gripper_boxes` is the project's one implementation of the box model of
:class:`estimator.gripper.GripperConfig`: the mesh analysis, the GraspNet evaluation collision
model, the estimator's model-free collision filter and the planner's sweep test all use it.
:func:`points_in_boxes` / :func:`any_point_in_boxes` test points against boxes given in each
grasp's frame (graspnetAPI's test: q = R^T (p - t) strictly between the corners).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.spatial import cKDTree

from estimator.gripper import GripperConfig

__all__ = [
    "BOX_CORRIDOR",
    "BOX_INNER",
    "BOX_LEFT",
    "BOX_NAMES",
    "BOX_PALM",
    "BOX_RIGHT",
    "COLLISION_BOXES",
    "any_point_in_boxes",
    "gripper_boxes",
    "lowest_finger_height",
    "points_in_boxes",
]

BOX_LEFT, BOX_RIGHT, BOX_PALM, BOX_CORRIDOR, BOX_INNER = range(5)
BOX_NAMES = ("left_finger", "right_finger", "palm", "corridor", "inner")
COLLISION_BOXES = (BOX_PALM, BOX_LEFT, BOX_RIGHT, BOX_CORRIDOR)  # the solid parts; palm first: it hits most often
# Box cell sides [m].  Counting sends every cell through a ball query: small cells, few candidate
# points each.  The any-point test decides most cells by their nearest point alone, so fewer, larger
# cells are cheaper (0.02 m: 2.6x faster than 0.01 m on the model-free sampler's grasps, same answers).
_COUNT_CELL_M = 0.01
_ANY_CELL_M = 0.02
_MAX_CENTRES = 200_000  # points_in_boxes: cell centres per chunk (memory bound)


def gripper_boxes(gripper: GripperConfig, width: ArrayLike, depth: ArrayLike) -> NDArray[np.float64]:
    """The gripper's boxes in the grasp frame: (N, 5, 2, 3) = (grasp, box, lo/hi, xyz) [m].

    Boxes (index constants ``BOX_*``), for opening w, depth d, finger base x_b =
    ``gripper.finger_base_x(d)``, palm back x_p = x_b - palm thickness, finger width fw, height h:

    * left finger: x in (x_b, d), y in (-w/2 - fw, -w/2), |z| < h/2; right finger: y in (w/2, w/2 + fw);
    * palm: x in (x_p, x_b), |y| < w/2 + fw; corridor: x in (x_p - corridor, x_p), same y;
    * inner (the closing region): x in (x_b, d), |y| < w/2.
    """
    w = np.atleast_1d(np.asarray(width, dtype=np.float64))
    d = np.broadcast_to(np.asarray(depth, dtype=np.float64), w.shape)
    xb = gripper.finger_base_x(d)
    xp = xb - gripper.palm_thickness_m
    outer = 0.5 * w + gripper.finger_width_m
    half_h = np.full_like(w, 0.5 * gripper.height_m)
    lo = np.empty((len(w), 5, 3))
    hi = np.empty((len(w), 5, 3))
    rows = {
        BOX_LEFT: ((xb, -outer), (d, -0.5 * w)),
        BOX_RIGHT: ((xb, 0.5 * w), (d, outer)),
        BOX_PALM: ((xp, -outer), (xb, outer)),
        BOX_CORRIDOR: ((xp - gripper.approach_corridor_m, -outer), (xp, outer)),
        BOX_INNER: ((xb, -0.5 * w), (d, 0.5 * w)),
    }
    for b, ((x0, y0), (x1, y1)) in rows.items():
        lo[:, b] = np.stack([x0, y0, -half_h], axis=1)
        hi[:, b] = np.stack([x1, y1, half_h], axis=1)
    return np.stack([lo, hi], axis=2)


@dataclass(frozen=True)
class _Cells:
    """k boxes of one kind split into C cells each (side <= the cell size asked for), for the ball queries."""

    centres: NDArray[np.float64]  # (k * C, 3) cell centres in the scene frame
    owner: NDArray[np.int64]  # (k * C,) box (grasp) index of each cell
    index: NDArray[np.int64]  # (k * C, 3) integer cell coordinates in its box
    ncell: NDArray[np.int64]  # (3,) cells per axis (shared by the k boxes)
    size: NDArray[np.float64]  # (k, 3) cell size per box
    radius: float  # ball radius covering every cell (largest half diagonal)


def _box_cells(lo: NDArray[np.float64], hi: NDArray[np.float64], R: NDArray[np.float64],
               t: NDArray[np.float64], cell_m: float) -> _Cells:
    """Cells of k boxes (lo, hi (k, 3) in grasp frames R (k, 3, 3), t (k, 3))."""
    dims = hi - lo
    ncell = np.maximum(np.ceil(dims.max(axis=0) / cell_m - 1e-9), 1).astype(np.int64)
    grid = np.stack(np.meshgrid(*(np.arange(k) for k in ncell), indexing="ij"), axis=-1).reshape(-1, 3)
    size = dims / ncell
    centre_g = lo[:, None, :] + (grid[None] + 0.5) * size[:, None, :]
    centres = (t[:, None, :] + np.einsum("kij,kcj->kci", R, centre_g)).reshape(-1, 3)
    k = len(lo)
    return _Cells(centres, np.repeat(np.arange(k), len(grid)), np.tile(grid, (k, 1)), ncell, size,
                  0.5 * float(np.linalg.norm(size, axis=1).max()) * (1 + 1e-9))


def _cell_hits(
    tree: cKDTree, points: NDArray[np.float64], cells: _Cells, pick: NDArray[np.int64] | None,
    R: NDArray[np.float64], t: NDArray[np.float64], lo: NDArray[np.float64], hi: NDArray[np.float64],
    unique: bool,
) -> NDArray[np.int64]:
    """Box index of every (point, cell) pair whose point is strictly inside the box.

    ``pick`` selects the cells to query (None = all).  Points are compared in the box's grasp
    frame, q = R^T (p - t), exactly like graspnetAPI; with ``unique`` a pair also needs the point to
    lie in the cell that found it (cell = floor((q - lo) / size)), so each point counts once per box.
    """
    centres = cells.centres if pick is None else cells.centres[pick]
    pairs = tree.sparse_distance_matrix(cKDTree(centres), cells.radius, output_type="ndarray")
    if len(pairs) == 0:
        return np.zeros(0, dtype=np.int64)
    j = pairs["j"] if pick is None else pick[pairs["j"]]
    g = cells.owner[j]
    q = np.einsum("nji,nj->ni", R[g], points[pairs["i"]] - t[g])
    inside = np.all((q > lo[g]) & (q < hi[g]), axis=1)
    if unique:
        k = np.minimum(np.floor((q - lo[g]) / cells.size[g]).astype(np.int64), cells.ncell - 1)
        inside &= np.all(k == cells.index[j], axis=1)
    return g[inside]


def _chunks(todo: NDArray[np.int64], lo: NDArray[np.float64], hi: NDArray[np.float64],
            cell_m: float) -> list[NDArray[np.int64]]:
    """Split box indices so each chunk has at most ~``_MAX_CENTRES`` cells (memory bound)."""
    if len(todo) == 0:
        return []
    cells = int(np.prod(np.maximum(np.ceil((hi[todo] - lo[todo]).max(axis=0) / cell_m - 1e-9), 1)))
    step = max(1, _MAX_CENTRES // cells)
    return [todo[i:i + step] for i in range(0, len(todo), step)]


def points_in_boxes(
    points: NDArray[np.float64],
    R: NDArray[np.float64],
    t: NDArray[np.float64],
    boxes: NDArray[np.float64],
    tree: cKDTree | None = None,
) -> NDArray[np.int64]:
    """Count points strictly inside each grasp's boxes: (N, B) counts.

    Args:
        points: (M, 3) points in the scene frame.
        R, t: (N, 3, 3), (N, 3) grasp poses in the scene frame.
        boxes: (N, B, 2, 3) lo/hi corners in each grasp frame (e.g. a slice of :func:`gripper_boxes`).
        tree: a ``cKDTree`` of ``points`` to reuse (built if None).

    The test is graspnetAPI's: q = R^T (p - t) strictly between lo and hi.  To avoid N x M work,
    each box is split into cells of side at most ``_COUNT_CELL_M``, candidate points come from a dual-tree
    ball query around the cell centres, and a point counts for the one cell that contains it.
    """
    n, nb = boxes.shape[:2]
    counts = np.zeros((n, nb), dtype=np.int64)
    if n == 0 or len(points) == 0:
        return counts
    tree = cKDTree(points) if tree is None else tree
    for b in range(nb):
        lo, hi = boxes[:, b, 0], boxes[:, b, 1]
        for idx in _chunks(np.flatnonzero(np.all(hi > lo, axis=1)), lo, hi, _COUNT_CELL_M):
            cells = _box_cells(lo[idx], hi[idx], R[idx], t[idx], _COUNT_CELL_M)
            hits = _cell_hits(tree, points, cells, None, R[idx], t[idx], lo[idx], hi[idx], unique=True)
            counts[idx, b] += np.bincount(hits, minlength=len(idx))
    return counts


def any_point_in_boxes(
    points: NDArray[np.float64],
    R: NDArray[np.float64],
    t: NDArray[np.float64],
    boxes: NDArray[np.float64],
    tree: cKDTree | None = None,
) -> NDArray[np.bool_]:
    """(N,) True where any point lies strictly inside any of the grasp's boxes.

    Same test as :func:`points_in_boxes`, faster: each cell's nearest point decides most cells (none
    within the cell's ball: nothing there; inside the box: a hit), only the undecided cells go
    through the ball query, and grasps already hit skip the remaining boxes.
    """
    n, nb = boxes.shape[:2]
    hit = np.zeros(n, dtype=bool)
    if n == 0 or len(points) == 0:
        return hit
    tree = cKDTree(points) if tree is None else tree
    for b in range(nb):
        lo, hi = boxes[:, b, 0], boxes[:, b, 1]
        for idx in _chunks(np.flatnonzero(np.all(hi > lo, axis=1) & ~hit), lo, hi, _ANY_CELL_M):
            Rk, tk, lok, hik = R[idx], t[idx], lo[idx], hi[idx]
            cells = _box_cells(lok, hik, Rk, tk, _ANY_CELL_M)
            dist, nearest = tree.query(cells.centres, distance_upper_bound=cells.radius, workers=-1)
            near = np.flatnonzero(np.isfinite(dist))
            g = cells.owner[near]
            q = np.einsum("nji,nj->ni", Rk[g], points[nearest[near]] - tk[g])
            inside = np.all((q > lok[g]) & (q < hik[g]), axis=1)
            done = np.zeros(len(idx), dtype=bool)
            done[g[inside]] = True
            undecided = near[~inside & ~done[g]]
            if len(undecided):
                done[_cell_hits(tree, points, cells, undecided, Rk, tk, lok, hik, unique=False)] = True
            hit[idx] |= done
    return hit


def lowest_finger_height(boxes: NDArray, R: NDArray, t: NDArray, up: NDArray, offset: float) -> NDArray[np.float64]:
    """(N,) height above a plane [m] of the lowest corner of each grasp's two finger boxes.

    Args:
        boxes: (N, 5, 2, 3) from :func:`gripper_boxes` (only ``BOX_LEFT`` / ``BOX_RIGHT`` are used).
        R, t: (N, 3, 3) and (N, 3) grasp poses in the plane's frame.
        up, offset: the plane: height of p = up . p + offset (``pointcloud.fit_table_plane``).
    """
    fingers = boxes[:, [BOX_LEFT, BOX_RIGHT]]
    corners = np.stack(np.meshgrid([0, 1], [0, 1], [0, 1], indexing="ij"), -1).reshape(-1, 3)
    local = np.where(corners[None, None, :, :] == 0, fingers[:, :, None, 0], fingers[:, :, None, 1])
    up_local = np.einsum("nji,j->ni", R, up)  # "up" in each grasp frame
    height = np.einsum("nbkj,nj->nbk", local, up_local) + (t @ up + offset)[:, None, None]
    return height.min(axis=(1, 2))
