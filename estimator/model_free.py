"""A model-free grasp estimator: antipodal sampling on the *observed* clouds of both views.

It sees only what the cameras saw, never a simulator's meshes:

1. fuse the clouds in the reference frame (the aux cloud moved with ``T_ref_aux``), voxel-downsample;
2. find the dominant plane (the table) with RANSAC: its points are obstacles, never contacts, and
   take its normal; estimate the other points' normals from the points (PCA over neighbours), each
   oriented toward the camera that saw the point;
3. sample contact points; from each, search the cloud along the inward normal for an opposing
   surface point within the gripper's opening; the pair gives the closing axis and the width.
   Side faces seen from one side get their far contact inferred where the visible top ends; thin
   parts lying flat (a spoon's handle, a clamp's jaw) show only a narrow top strip, and are closed
   across its narrow extent just below its edges;
4. spin approach directions about the closing axis (within ``max_approach_angle_deg`` of the
   reference camera's viewing direction, since the table is in front of it) at the GraspNet depths;
5. score each grasp by the antipodal force-closure test on the observed normals
   (``estimator.analysis.force_closure_mu``) and drop grasps whose fingers, palm or approach
   corridor hold observed points (``estimator.boxes.any_point_in_boxes``) or that are empty;
6. NMS and top-k; grasps are returned in the reference camera frame (GraspNet convention).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from scipy.spatial import cKDTree

from estimator.analysis import FingerContacts, force_closure_mu
from estimator.boxes import (
    BOX_CORRIDOR,
    BOX_INNER,
    BOX_LEFT,
    BOX_PALM,
    BOX_RIGHT,
    any_point_in_boxes,
    gripper_boxes,
    lowest_finger_height,
)
from estimator.config import check
from estimator.grasp import GraspSet
from estimator.gripper import GripperConfig
from estimator.observed import oriented_normals, views_in_ref
from estimator.pointcloud import ball_pairs, fit_table_plane, voxel_first_indices

__all__ = ["ModelFreeConfig", "ModelFreeEstimator"]


@dataclass(frozen=True)
class ModelFreeConfig:
    """Settings of the antipodal sampler (module docstring).

    Attributes:
        voxel_m: downsampling voxel of the fused cloud [m].
        normal_neighbours: points used per normal estimate.
        num_contacts: contact points sampled per call.
        max_pairs: contact pairs (best friction first) whose approaches are collision-tested.
        line_radius_m: an opposing point must lie this close to the closing line [m].
        max_gap_m: an inferred far contact is where the visible top has a gap larger than this [m].
        max_side_tilt_deg: seeds of inferred pairs have normals within this of horizontal.
        inferred_penalty: score handicap of pairs whose far contact is inferred, not observed.
        strip_radius_m: a seed on a top face (normal within ``max_strip_tilt_deg`` of up) is on a thin
            part when its visible top, searched this far around it, ends on both sides of it across
            the part's narrow extent (strip pairs, see ``_strip_pairs``) [m].
        max_strip_tilt_deg: seeds of strip pairs have normals within this of up.
        strip_seeds: top-face seeds searched for strips (the first of the random seeds; the search
            around each is the sampler's costliest step per seed).
        strip_depths_m: finger depths past the top edges tried for strip pairs: the part is thin, so
            the fingers reach only a few millimetres below its top.
        min_strip_width_m: narrowest strip closed on [m] (``min_width_m`` guards observed pairs
            against pairing a surface with itself; a strip's width is measured, not paired).
        min_strip_run_m: the strip runs on at least this far either side of the seed along its
            length, so that both finger pads meet it (no strip pairs on its corners) [m].
        min_width_m: smallest contact distance considered [m].
        width_margin_m: the gripper opens this much wider than the contact distance [m].
        max_normal_angle_deg: the opposing normal must be within this of the closing axis.
        approach_angles: approach directions tried per contact pair.
        max_approach_angle_deg: approaches deviate at most this much from the reference camera's view axis.
        depths_m: finger depths past the contact line tried (GraspNet's 0.01 ... 0.04).
        table_distance_m: RANSAC inlier distance of the table plane [m].
        table_ransac_iterations: plane hypotheses tried.
        collision_margin_m: a grasp collides when an observed point lies in its finger, palm or corridor
            boxes grown by this much on every side [m]; it is empty with no point between the fingers.
        table_clearance_m: every finger corner stays this far above the table plane [m].
        max_grasps: grasps returned (after NMS).
        seed: sampling seed (each call restarts from it: same input, same output).
    """

    voxel_m: float = 0.003
    normal_neighbours: int = 20
    num_contacts: int = 1500
    max_pairs: int = 150
    line_radius_m: float = 0.003
    max_gap_m: float = 0.006
    max_side_tilt_deg: float = 15.0
    inferred_penalty: float = 1.0
    strip_radius_m: float = 0.03
    max_strip_tilt_deg: float = 30.0
    strip_seeds: int = 300
    strip_depths_m: tuple[float, ...] = (0.005, 0.01)
    min_strip_width_m: float = 0.006
    min_strip_run_m: float = 0.005
    min_width_m: float = 0.018
    width_margin_m: float = 0.02
    max_normal_angle_deg: float = 20.0
    approach_angles: int = 5
    max_approach_angle_deg: float = 30.0
    depths_m: tuple[float, ...] = (0.01, 0.02, 0.03)
    table_distance_m: float = 0.004
    table_ransac_iterations: int = 200
    collision_margin_m: float = 0.002
    table_clearance_m: float = 0.007
    max_grasps: int = 50
    seed: int = 0

    def __post_init__(self) -> None:
        check(self.voxel_m > 0, "voxel_m", "must be > 0")
        check(self.normal_neighbours >= 5, "normal_neighbours", "must be >= 5")
        check(self.num_contacts >= 1, "num_contacts", "must be >= 1")
        check(self.approach_angles >= 1, "approach_angles", "must be >= 1")
        check(0 < self.max_normal_angle_deg < 90, "max_normal_angle_deg", "must be in (0, 90)")
        check(0 <= self.max_approach_angle_deg <= 90, "max_approach_angle_deg", "must be in [0, 90]")
        check(len(self.depths_m) >= 1 and min(self.depths_m) >= 0, "depths_m", "needs values >= 0")
        check(len(self.strip_depths_m) >= 1 and min(self.strip_depths_m) >= 0, "strip_depths_m", "needs values >= 0")
        check(0 <= self.max_strip_tilt_deg < 90, "max_strip_tilt_deg", "must be in [0, 90)")
        check(self.strip_radius_m > self.max_gap_m, "strip_radius_m", "must exceed max_gap_m")
        check(self.max_grasps >= 1, "max_grasps", "must be >= 1")


class ModelFreeEstimator:
    """Antipodal grasps from observed points; ``predict(ref, aux, T_ref_aux) -> GraspSet`` (ref frame)."""

    name = "model_free_antipodal"

    def __init__(self, gripper: GripperConfig, config: ModelFreeConfig | None = None) -> None:
        self.gripper = gripper
        self.config = config or ModelFreeConfig()

    def predict(self, ref: NDArray, aux: NDArray | None = None, T_ref_aux: NDArray | None = None) -> GraspSet:
        """Grasps in the reference camera frame from (N, 3) clouds, each in its own camera frame."""
        cfg = self.config
        rng = np.random.default_rng(cfg.seed)
        points, normals, table, up, table_offset = self._fuse(views_in_ref(ref, aux, T_ref_aux))
        if len(points) < cfg.normal_neighbours:
            return GraspSet.empty()
        candidates = np.flatnonzero(~table)
        if len(candidates) < 2:
            return GraspSet.empty()
        contacts = self._contact_pairs(points, normals, candidates, up, rng)
        if len(contacts[0]) == 0:
            return GraspSet.empty()
        return self._grasps(points, up, table_offset, *contacts)

    def _fuse(self, views: list[tuple[NDArray, NDArray]]):
        """Fused, voxel-downsampled points (first point per voxel), their normals, the table mask and
        the table plane ("up" unit normal and offset; see ``_table``).

        Normals and the table are found in each view's own cloud before fusing: a small error in
        T_ref_aux (calibration, robot accuracy) would otherwise blend two offset copies of a surface.
        The table plane reported is the reference view's (the grasps are in its frame).
        """
        cfg = self.config
        pts, nrm, tab = [], [], []
        plane = None
        for cloud, eye in views:
            p = cloud[voxel_first_indices(cloud, cfg.voxel_m)]
            if len(p) < cfg.normal_neighbours:
                continue
            mask, up, offset = self._table(p)
            plane = plane or ((up, offset) if offset is not None else None)
            # Contacts are never on the table: its points get the plane's normal, and the costly PCA
            # runs for the others only.
            normals = oriented_normals(p, np.broadcast_to(eye, p.shape), cfg.normal_neighbours, where=~mask)
            normals[mask] = up
            pts.append(p)
            nrm.append(normals)
            tab.append(mask)
        if not pts:
            return np.zeros((0, 3)), np.zeros((0, 3)), np.zeros(0, dtype=bool), np.array([0.0, 0.0, -1.0]), None
        points, normals, table = np.concatenate(pts), np.concatenate(nrm), np.concatenate(tab)
        keep = voxel_first_indices(points, self.config.voxel_m)
        up, offset = plane if plane is not None else (np.array([0.0, 0.0, -1.0]), None)
        return points[keep], normals[keep], table[keep], up, offset

    def _table(self, points: NDArray) -> tuple[NDArray[np.bool_], NDArray[np.float64], float | None]:
        """(inliers of the table plane, unit "up" toward the camera, offset: height = up . p + offset)
        from ``pointcloud.fit_table_plane``; without a table, no inliers, "up" toward the reference
        camera (-z of its frame) and offset None."""
        plane = fit_table_plane(points, self.config.table_distance_m, self.config.table_ransac_iterations,
                                self.config.seed)
        if plane is None:
            return np.zeros(len(points), dtype=bool), np.array([0.0, 0.0, -1.0]), None
        return plane

    def _contact_pairs(self, points, normals, candidates, up, rng):
        """Contact pairs (p0, n0, p1, n1 each (M, 3), observed (M,) bool, strip (M,) bool).

        From each seed contact, the closing line runs along its inward normal.  An *observed* pair
        has a second cloud point on that line whose normal opposes it.  Otherwise, for a seed on a
        side face (normal within ``max_side_tilt_deg`` of horizontal), the far contact is *inferred*
        where the object's visible top ends along the (horizontal) closing line, with the mirrored
        normal: the back of an object is never seen from two views on one side of it.  Seeds on top
        faces add the *strip* pairs of ``_strip_pairs`` (inferred too).
        """
        cfg = self.config
        r = cfg.line_radius_m
        seeds = rng.choice(candidates, size=min(cfg.num_contacts, len(candidates)), replace=False)
        max_w = self.gripper.max_width_m - cfg.width_margin_m
        # Contacts are searched among the candidates only: a tree of them alone (the table is most of
        # the cloud) makes every ball query below several times cheaper.
        near_to = _Searchable(cKDTree(points[candidates]), candidates)
        u = -normals[seeds]  # closing directions from contact 0 into the object
        # Candidate points within line_radius_m of each seed's closing line, min_width_m..max_w along
        # it: balls of radius r * sqrt(1.25) every r along the line cover that cylinder.
        along = np.arange(cfg.min_width_m, max_w + r, r)
        centres = points[seeds][:, None, :] + along[None, :, None] * u[:, None, :]
        owner, near = _pairs_within(near_to, centres, np.sqrt(1.25) * r)
        d = points[near] - points[seeds][owner]
        s = _rowdot(d, u[owner])
        perp = np.linalg.norm(d - s[:, None] * u[owner], axis=1)
        ok = ((s > cfg.min_width_m) & (perp < r) & (_rowdot(d, d) <= max_w**2)
              & (_rowdot(normals[near], u[owner]) > np.cos(np.deg2rad(cfg.max_normal_angle_deg))))
        # The nearest opposing surface along the line: the far side of the part the seed is on.
        first = _first_per_group(owner[ok], s[ok], len(seeds))
        far = np.where(first >= 0, near[ok][np.maximum(first, 0)] if ok.any() else -1, -1)
        extent, u_side = self._inferred_extent(points, seeds, u, normals[seeds], up, near_to, far >= 0)
        rows = np.flatnonzero((far >= 0) | np.isfinite(extent))
        is_obs = far[rows] >= 0
        p0, n0 = points[seeds[rows]], normals[seeds[rows]]
        p1 = np.where(is_obs[:, None], points[np.maximum(far[rows], 0)],
                      p0 + np.nan_to_num(extent[rows], posinf=0.0)[:, None] * u_side[rows])
        n1 = np.where(is_obs[:, None], normals[np.maximum(far[rows], 0)], u_side[rows])
        top = seeds[normals[seeds] @ up >= np.cos(np.deg2rad(cfg.max_strip_tilt_deg))][: cfg.strip_seeds]
        s0, s1, e = self._strip_pairs(points, top, up, near_to)
        return (np.concatenate([p0, s0]), np.concatenate([n0, -e]), np.concatenate([p1, s1]),
                np.concatenate([n1, e]), np.concatenate([is_obs, np.zeros(len(e), dtype=bool)]),
                np.concatenate([np.zeros(len(rows), dtype=bool), np.ones(len(e), dtype=bool)]))

    def _strip_pairs(self, points, seeds, up, near_to):
        """Pairs across thin parts lying flat: (p0 (S', 3), p1 (S', 3), closing direction e (S', 3)).

        Around each top-face seed, the candidate points within ``strip_radius_m`` give the part's
        narrow horizontal direction e (the minor axis of their horizontal spread).  In the band
        ``line_radius_m`` either side of the line through the seed along e (and within
        ``max_gap_m`` of its height), the visible top must end on both sides (a gap wider than
        ``max_gap_m``, or nothing more) before ``strip_radius_m`` less ``max_gap_m``, and along the
        line across it run on ``min_strip_run_m`` either way: then the part is a strip of that
        width, and the contacts are its two edges at the seed's height, with normals -e and +e.
        """
        cfg = self.config
        r, radius = cfg.line_radius_m, cfg.strip_radius_m
        max_w = self.gripper.max_width_m - cfg.width_margin_m
        empty = np.zeros((0, 3))
        owner, near = _pairs_within(near_to, points[seeds][:, None, :], radius)
        if len(owner) == 0:
            return empty, empty, empty
        d = points[near] - points[seeds][owner]
        # a horizontal basis (b1, b2) and each seed's 2 x 2 spread in it
        b1 = np.cross(up, [1.0, 0.0, 0.0] if abs(up[0]) < 0.9 else [0.0, 1.0, 0.0])
        b1 /= np.linalg.norm(b1)
        b2 = np.cross(up, b1)
        h1, h2 = d @ b1, d @ b2
        c11, c12, c22 = (np.bincount(owner, w, len(seeds)) for w in (h1 * h1, h1 * h2, h2 * h2))
        # the spread's major axis is at angle 0.5 atan2(2 c12, c11 - c22) from b1; the narrow one across it
        angle = 0.5 * np.arctan2(2 * c12, c11 - c22) + 0.5 * np.pi
        e = np.cos(angle)[:, None] * b1 + np.sin(angle)[:, None] * b2
        across, along = _rowdot(d, e[owner]), _rowdot(d, np.cross(up, e)[owner])
        level = np.abs(d @ up) < cfg.max_gap_m

        def runs(s, off_line):
            # how far the visible top runs from the seed along s, each way, near the line (the seed
            # itself, at 0, starts both runs: nothing beyond it is a run of 0)
            band = level & (np.abs(off_line) < r)
            o, s = owner[band], s[band]
            ahead, behind = s >= 0, s <= 0
            return (_run_extent(o[ahead], s[ahead], len(seeds), cfg.max_gap_m),
                    _run_extent(o[behind], -s[behind], len(seeds), cfg.max_gap_m))

        plus, minus = runs(across, along)
        width = plus + minus
        ok = ((plus < radius - cfg.max_gap_m) & (minus < radius - cfg.max_gap_m)
              & (width > cfg.min_strip_width_m) & (width < max_w)
              & (np.minimum(*runs(along, across)) >= cfg.min_strip_run_m))
        p, e = points[seeds[ok]], e[ok]
        return p - minus[ok][:, None] * e, p + plus[ok][:, None] * e, e

    def _inferred_extent(self, points, seeds, u, seed_normals, up, near_to, has_pair):
        """Per seed, the inferred contact distance along the horizontal closing line (inf where none)
        and that line's direction (S, 3).

        Only seeds without an observed pair on a side face (normal within ``max_side_tilt_deg`` of
        horizontal) qualify.  The far contact is where the object's visible top, seen in the vertical
        band (``line_radius_m`` either side of the line, from ``line_radius_m`` below the seed up to
        ``max_w`` above it, within ``max_w`` of it), first has a gap wider than ``max_gap_m``.
        """
        cfg = self.config
        r = cfg.line_radius_m
        max_w = self.gripper.max_width_m - cfg.width_margin_m
        extent = np.full(len(u), np.inf)
        u_side = u - (u @ up)[:, None] * up
        side = np.flatnonzero(~has_pair & (np.abs(seed_normals @ up) <= np.sin(np.deg2rad(cfg.max_side_tilt_deg))))
        u_side[side] /= np.linalg.norm(u_side[side], axis=1, keepdims=True)
        # Balls on a grid of cells of side 2h in the band's mid-plane, each reaching the corners of its
        # cell's part of the band (radius sqrt(2 h^2 + r^2)), cover the band.  h = 2r: fewer, larger balls
        # are cheaper than many that just cover it (the tree of ball centres is the costly part).
        h = 2 * r
        a, b = np.meshgrid(np.arange(h, max_w + 2 * h, 2 * h), np.arange(h - r, max_w + 2 * h, 2 * h), indexing="ij")
        grid = a.reshape(-1, 1, 1) * u_side[side][None] + b.reshape(-1, 1, 1) * up  # (G, S', 3)
        centres = points[seeds[side]][:, None, :] + grid.transpose(1, 0, 2)
        local, near = _pairs_within(near_to, centres, np.sqrt(2 * h**2 + r**2))
        owner = side[local]
        d = points[near] - points[seeds][owner]
        uh = u_side[owner]
        along, v = _rowdot(d, uh), d @ up
        lateral = _rowdot(d, np.cross(uh, up))
        band = ((np.abs(lateral) < r) & (along > 0) & (v > -r) & (v < max_w) & (_rowdot(d, d) <= max_w**2))
        owner, along = owner[band], along[band]
        value = _run_extent(owner, along, len(u), cfg.max_gap_m)
        count = np.bincount(owner, minlength=len(u))
        # too few points to tell
        valid = (count >= 3) & (value > cfg.min_width_m) & (value < max_w)
        extent[valid] = value[valid]
        return extent, u_side

    def _grasps(self, points, up, table_offset, p0, n0, p1, n1, observed, strip) -> GraspSet:
        cfg, g = self.config, self.gripper
        tree = cKDTree(points)  # every observed point is an obstacle, the table's too
        # Rank the pairs by their friction need first: the approach does not change it, and the
        # collision test of every approach and depth is the expensive part.
        mu, _ = force_closure_mu(FingerContacts(
            points=np.stack([p0, p1], axis=1), normals=np.stack([n0, n1], axis=1),
            hit=np.ones((len(p0), 2), dtype=bool), object_id=np.zeros((len(p0), 2), dtype=np.int64),
            start_inside=np.zeros((len(p0), 2), dtype=bool)))
        pre = np.where(mu > 0, 1.3 - mu - cfg.inferred_penalty * ~observed, -np.inf)
        order = [i for i in np.argsort(-pre, kind="stable") if np.isfinite(pre[i])][: cfg.max_pairs]
        if not order:
            return GraspSet.empty()
        order = np.asarray(order)
        p0, p1, mu, pre, strip = p0[order], p1[order], mu[order], pre[order], strip[order]
        axis = p1 - p0
        width = np.linalg.norm(axis, axis=1)
        y = axis / width[:, None]
        centre = 0.5 * (p0 + p1)
        # Approach directions perpendicular to y, around straight down onto the table.
        down = -up
        a0 = down - (y @ down)[:, None] * y
        tilt_ok = np.linalg.norm(a0, axis=1) > 1e-3
        a0[~tilt_ok] = np.cross(y[~tilt_ok], [1.0, 0.0, 0.0])
        a0 /= np.linalg.norm(a0, axis=1, keepdims=True)
        b0 = np.cross(y, a0)
        span = np.deg2rad(cfg.max_approach_angle_deg)
        angles = np.linspace(-span, span, cfg.approach_angles) if cfg.approach_angles > 1 else np.zeros(1)
        # (pairs, D) finger depths per pair: its kind's, NaN-padded to the longer list
        n_dep = max(len(cfg.depths_m), len(cfg.strip_depths_m))
        rows = [np.pad(np.asarray(d, dtype=np.float64), (0, n_dep - len(d)), constant_values=np.nan)
                for d in (cfg.depths_m, cfg.strip_depths_m)]
        depths = np.where(strip[:, None], rows[1], rows[0])
        n_pair, n_ang = len(p0), len(angles)
        x = (np.cos(angles)[None, :, None] * a0[:, None, :] + np.sin(angles)[None, :, None] * b0[:, None, :])
        x = np.broadcast_to(x[:, :, None, :], (n_pair, n_ang, n_dep, 3)).reshape(-1, 3)
        yy = np.broadcast_to(y[:, None, None, :], (n_pair, n_ang, n_dep, 3)).reshape(-1, 3)
        R = np.stack([x, yy, np.cross(x, yy)], axis=2)
        pair = np.repeat(np.arange(n_pair), n_ang * n_dep)
        depth = np.broadcast_to(depths[:, None, :], (n_pair, n_ang, n_dep)).reshape(-1)
        real = np.flatnonzero(np.isfinite(depth))
        R, pair, depth = R[real], pair[real], depth[real]
        open_w = np.minimum(width[pair] + cfg.width_margin_m, g.max_width_m)
        t = centre[pair]
        # The gripper approaches opened to the grasp's width, so its boxes are tested at that opening,
        # grown by a margin for calibration and robot errors (the inner box is not grown).
        boxes = gripper_boxes(g, open_w, depth)
        m = cfg.collision_margin_m
        boxes[:, :BOX_INNER, 0] -= m
        boxes[:, :BOX_INNER, 1] += m
        blocked = np.zeros(len(R), dtype=bool)
        if table_offset is not None:
            # The lowest finger corner must clear the table (noise and calibration make the observed
            # table points an unreliable test this close to it).  The cheap test first: only the
            # grasps it passes go through the point test.
            blocked = lowest_finger_height(boxes, R, t, up, table_offset) < cfg.table_clearance_m
        test = np.flatnonzero(~blocked)
        blocked[test] = any_point_in_boxes(points, R[test], t[test],
                                           boxes[test][:, [BOX_LEFT, BOX_RIGHT, BOX_PALM, BOX_CORRIDOR]], tree)
        free = np.flatnonzero(~blocked)
        holds = any_point_in_boxes(points, R[free], t[free], boxes[free][:, [BOX_INNER]], tree)
        keep = free[holds]
        if len(keep) == 0:
            return GraspSet.empty()
        # Among equals prefer approaches straight down and deeper fingers (more contact area).
        score = pre[pair[keep]] + 0.6 * (R[keep, :, 0] @ down) + 0.5 * depth[keep]
        grasps = GraspSet.create(score=score, width=open_w[keep], rotation=R[keep], translation=t[keep],
                                 depth=depth[keep], height=g.height_m)
        return grasps.nms().top_k(cfg.max_grasps)


def _rowdot(a: NDArray, b: NDArray) -> NDArray[np.float64]:
    """(N,) row-wise dot products of (N, 3) arrays."""
    return np.einsum("ij,ij->i", a, b)


@dataclass(frozen=True)
class _Searchable:
    """The cloud points a search may return: a tree of ``points[index]`` and ``index`` (ascending)."""

    tree: cKDTree
    index: NDArray[np.int64]


def _pairs_within(searchable: _Searchable, centres: NDArray,
                  radius: float) -> tuple[NDArray[np.int64], NDArray[np.int64]]:
    """(owner, point) index pairs, each once, of the searchable cloud points within ``radius`` of any
    of the (S, K, 3) ``centres`` of owner s; grouped by owner, points ascending (cloud indices)."""
    owner, point = ball_pairs(centres.reshape(-1, 3), searchable.tree, radius, group=centres.shape[1])
    return owner, searchable.index[point]


def _run_extent(owner: NDArray[np.int64], along: NDArray, n: int, max_gap: float) -> NDArray[np.float64]:
    """(n,) per owner id in [0, n), how far its ``along`` values (>= 0) run from 0 without a gap wider
    than ``max_gap``: the value before the first such gap, or the largest; inf for an owner without
    values or whose smallest is already beyond ``max_gap`` (nothing next to it)."""
    out = np.full(n, np.inf)
    if len(owner) == 0:
        return out
    order = np.lexsort((along, owner))
    owner, along = owner[order], along[order]
    groups, start, count = np.unique(owner, return_index=True, return_counts=True)
    end = start + count  # one past each owner's last value, ascending within
    # each owner's first gap (a gap position k: along[k + 1] - along[k] > max_gap, same owner)
    gap = np.zeros(len(along), dtype=bool)
    gap[:-1] = (np.diff(along) > max_gap) & (owner[1:] == owner[:-1])
    gaps = np.append(np.flatnonzero(gap), len(along))  # sentinel: no gap
    first_gap = gaps[np.searchsorted(gaps, start)]
    value = along[np.where(first_gap < end, first_gap, end - 1)]
    near = along[start] <= max_gap
    out[groups[near]] = value[near]
    return out


def _first_per_group(group: NDArray[np.int64], key: NDArray, n: int) -> NDArray[np.int64]:
    """(n,) per group id in [0, n), the position in ``group`` of its smallest ``key`` (the first such
    in order on ties), or -1 for a group without members."""
    out = np.full(n, -1, dtype=np.int64)
    order = np.lexsort((key, group))
    ids, first = np.unique(group[order], return_index=True)
    out[ids] = order[first]
    return out
