"""A model-free grasp estimator: antipodal sampling on the *observed* clouds of both views.

It sees only what the cameras saw, never a simulator's meshes:

1. fuse the clouds in the reference frame (the aux cloud moved with ``T_ref_aux``), voxel-downsample;
2. estimate normals from the points (PCA over neighbours), each oriented toward the camera that saw
   the point; find the dominant plane (the table) with RANSAC: its points are obstacles, never contacts;
3. sample contact points; from each, search the cloud along the inward normal for an opposing
   surface point within the gripper's opening; the pair gives the closing axis and the width;
4. spin approach directions about the closing axis (within ``max_approach_angle_deg`` of the
   reference camera's viewing direction, since the table is in front of it) at the GraspNet depths;
5. score each grasp by the antipodal force-closure test on the observed normals
   (``estimator.analysis.force_closure_mu``) and drop grasps whose fingers, palm or approach
   corridor hold observed points (``estimator.analysis.points_in_boxes``) or that are empty;
6. NMS and top-k; grasps are returned in the reference camera frame (GraspNet convention).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import open3d as o3d
from numpy.typing import NDArray
from scipy.spatial import cKDTree

from estimator.analysis import (
    BOX_CORRIDOR,
    BOX_INNER,
    BOX_LEFT,
    BOX_PALM,
    BOX_RIGHT,
    FingerContacts,
    force_closure_mu,
    gripper_boxes,
    points_in_boxes,
)
from estimator.config import check
from estimator.geometry import transform_points
from estimator.grasp import GraspSet
from estimator.gripper import GripperConfig

__all__ = ["ModelFreeConfig", "ModelFreeEstimator"]


@dataclass(frozen=True)
class ModelFreeConfig:
    """Settings of the antipodal sampler (module docstring).

    Attributes:
        voxel_m: downsampling voxel of the fused cloud [m].
        normal_neighbours: points used per normal estimate.
        num_contacts: contact points sampled per call.
        line_radius_m: an opposing point must lie this close to the closing line [m].
        min_width_m: smallest contact distance considered [m].
        width_margin_m: the gripper opens this much wider than the contact distance [m].
        max_normal_angle_deg: the opposing normal must be within this of the closing axis.
        approach_angles: approach directions tried per contact pair.
        max_approach_angle_deg: approaches deviate at most this much from the reference camera's view axis.
        depths_m: finger depths past the contact line tried (GraspNet's 0.01 ... 0.04).
        table_distance_m: RANSAC inlier distance of the table plane [m].
        collision_points: a grasp collides when more observed points than this are in its boxes.
        min_inner_points: a grasp is empty with fewer observed points than this between the fingers.
        max_grasps: grasps returned (after NMS).
        seed: sampling seed (each call restarts from it: same input, same output).
    """

    voxel_m: float = 0.003
    normal_neighbours: int = 20
    num_contacts: int = 600
    line_radius_m: float = 0.003
    min_width_m: float = 0.006
    width_margin_m: float = 0.012
    max_normal_angle_deg: float = 30.0
    approach_angles: int = 7
    max_approach_angle_deg: float = 50.0
    depths_m: tuple[float, ...] = (0.01, 0.02, 0.03)
    table_distance_m: float = 0.004
    collision_points: int = 1
    min_inner_points: int = 3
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
        check(self.max_grasps >= 1, "max_grasps", "must be >= 1")


def _normals_toward(points: NDArray, viewpoints: NDArray, neighbours: int) -> NDArray[np.float64]:
    """Unit normals (N, 3) from PCA over ``neighbours`` points, flipped toward each point's viewpoint."""
    pcd = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(points))
    pcd.estimate_normals(o3d.geometry.KDTreeSearchParamKNN(neighbours))
    normals = np.asarray(pcd.normals)
    flip = np.einsum("ij,ij->i", normals, viewpoints - points) < 0
    normals[flip] *= -1.0
    return normals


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
        ref = np.asarray(ref, dtype=np.float64).reshape(-1, 3)
        views = [(ref, np.zeros(3))]
        if aux is not None:
            if T_ref_aux is None:
                raise ValueError("an auxiliary cloud needs T_ref_aux")
            T = np.asarray(T_ref_aux, dtype=np.float64)
            views.append((transform_points(T, np.asarray(aux, dtype=np.float64).reshape(-1, 3)), T[:3, 3]))
        points, viewpoints = self._fuse(views)
        if len(points) < cfg.normal_neighbours:
            return GraspSet.empty()
        normals = _normals_toward(points, viewpoints, cfg.normal_neighbours)
        candidates = np.flatnonzero(~self._table_mask(points))
        if len(candidates) < 2:
            return GraspSet.empty()
        tree = cKDTree(points)
        pairs = self._antipodal_pairs(points, normals, candidates, tree, rng)
        if pairs is None:
            return GraspSet.empty()
        return self._grasps(points, normals, tree, *pairs)

    def _fuse(self, views: list[tuple[NDArray, NDArray]]) -> tuple[NDArray, NDArray]:
        """Voxel-downsampled fused points (first point per voxel) and the camera origin that saw each."""
        pts = np.concatenate([p for p, _ in views])
        eyes = np.concatenate([np.broadcast_to(e, p.shape) for p, e in views])
        if len(pts) == 0:
            return pts, eyes
        keys = np.floor(pts / self.config.voxel_m).astype(np.int64)
        _, first = np.unique(keys, axis=0, return_index=True)
        first = np.sort(first)
        return pts[first], eyes[first]

    def _table_mask(self, points: NDArray) -> NDArray[np.bool_]:
        """Inliers of the dominant plane when it is large (the table), else nothing."""
        pcd = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(points))
        o3d.utility.random.seed(self.config.seed)
        _, inliers = pcd.segment_plane(self.config.table_distance_m, 3, 200)
        mask = np.zeros(len(points), dtype=bool)
        if len(inliers) > 0.2 * len(points):
            mask[np.asarray(inliers)] = True
        return mask

    def _antipodal_pairs(self, points, normals, candidates, tree, rng):
        """(contact 0 index, contact 1 index) arrays of antipodal pairs, or None."""
        cfg = self.config
        seeds = rng.choice(candidates, size=min(cfg.num_contacts, len(candidates)), replace=False)
        max_w = self.gripper.max_width_m - cfg.width_margin_m
        cos_max = np.cos(np.deg2rad(cfg.max_normal_angle_deg))
        is_candidate = np.zeros(len(points), dtype=bool)
        is_candidate[candidates] = True
        first, second = [], []
        # Points within the largest width around each seed; keep those near its inward normal line.
        for i, near in zip(seeds, tree.query_ball_point(points[seeds], max_w)):
            near = np.asarray(near)
            near = near[is_candidate[near]]
            u = -normals[i]  # closing direction from contact 0 into the object
            d = points[near] - points[i]
            s = d @ u
            perp = np.linalg.norm(d - s[:, None] * u, axis=1)
            ok = (s > cfg.min_width_m) & (perp < cfg.line_radius_m) & (normals[near] @ u > cos_max)
            if not ok.any():
                continue
            # The nearest opposing surface along the line: the far side of the part the seed is on.
            j = near[ok][np.argmin(s[ok])]
            first.append(i)
            second.append(j)
        if not first:
            return None
        return np.asarray(first), np.asarray(second)

    def _grasps(self, points, normals, tree, i0, i1) -> GraspSet:
        cfg, g = self.config, self.gripper
        p0, p1 = points[i0], points[i1]
        axis = p1 - p0
        width = np.linalg.norm(axis, axis=1)
        y = axis / width[:, None]
        centre = 0.5 * (p0 + p1)
        # Approach directions perpendicular to y, around the camera's view axis (+z of the ref frame).
        view = np.array([0.0, 0.0, 1.0])
        a0 = view - (y @ view)[:, None] * y
        tilt_ok = np.linalg.norm(a0, axis=1) > 1e-3
        a0[~tilt_ok] = np.cross(y[~tilt_ok], [1.0, 0.0, 0.0])
        a0 /= np.linalg.norm(a0, axis=1, keepdims=True)
        b0 = np.cross(y, a0)
        span = np.deg2rad(cfg.max_approach_angle_deg)
        angles = np.linspace(-span, span, cfg.approach_angles) if cfg.approach_angles > 1 else np.zeros(1)
        depths = np.asarray(cfg.depths_m)
        n_pair, n_ang, n_dep = len(i0), len(angles), len(depths)
        x = (np.cos(angles)[None, :, None] * a0[:, None, :] + np.sin(angles)[None, :, None] * b0[:, None, :])
        x = np.broadcast_to(x[:, :, None, :], (n_pair, n_ang, n_dep, 3)).reshape(-1, 3)
        yy = np.broadcast_to(y[:, None, None, :], (n_pair, n_ang, n_dep, 3)).reshape(-1, 3)
        R = np.stack([x, yy, np.cross(x, yy)], axis=2)
        pair = np.repeat(np.arange(n_pair), n_ang * n_dep)
        depth = np.tile(depths, n_pair * n_ang)
        open_w = np.minimum(width[pair] + cfg.width_margin_m, g.max_width_m)
        t = centre[pair]
        # The gripper approaches opened to the grasp's width, so its boxes are tested at that opening.
        counts = points_in_boxes(points, R, t, gripper_boxes(g, open_w, depth), tree)
        blocked = counts[:, [BOX_LEFT, BOX_RIGHT, BOX_PALM, BOX_CORRIDOR]].sum(axis=1) > cfg.collision_points
        keep = ~blocked & (counts[:, BOX_INNER] >= cfg.min_inner_points)
        if not keep.any():
            return GraspSet.empty()
        k = np.flatnonzero(keep)
        contacts = FingerContacts(
            points=np.stack([p0[pair[k]], p1[pair[k]]], axis=1),
            normals=np.stack([normals[i0[pair[k]]], normals[i1[pair[k]]]], axis=1),
            hit=np.ones((len(k), 2), dtype=bool),
            object_id=np.zeros((len(k), 2), dtype=np.int64),
            start_inside=np.zeros((len(k), 2), dtype=bool),
        )
        mu, _ = force_closure_mu(contacts)
        good = mu > 0
        if not good.any():
            return GraspSet.empty()
        k, mu = k[good], mu[good]
        # Lower required friction is better; among equals prefer approaches along the view axis
        # (best observed) and deeper fingers (more contact area).
        score = (1.3 - mu) + 0.6 * (R[k, 2, 0]) + 0.5 * depth[k]
        grasps = GraspSet.create(score=score, width=open_w[k], rotation=R[k], translation=t[k], depth=depth[k],
                                 height=g.height_m)
        return grasps.nms().top_k(cfg.max_grasps)
