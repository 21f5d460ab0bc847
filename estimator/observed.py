"""Grasp tests on the observed clouds alone (no meshes): oriented normals and antipodal contacts.

A camera sees only the near side of each object, so these tests are one-sided: a grasp whose
fingers would close on observed surfaces with opposing normals is likely to hold; a grasp with
no observed surface at a finger tells nothing.

* :func:`oriented_normals`: PCA normals over neighbours, each flipped toward the camera that saw
  the point (so normals point out of the objects);
* :class:`ObservedSurface`: the clouds of several views in one frame with their normals, each
  view's normals estimated in its own cloud (a small error in the views' relative pose would
  otherwise blend two offset copies of a surface);
* :func:`observed_contact_mu`: per grasp, the force-closure friction its fingers need on the
  observed surface: the fingertip slab of the closing region (the last ``slab_m`` of the fingers,
  within the finger height) is searched for the first point each finger meets while closing; the
  friction cone test (``estimator.analysis.force_closure_mu``) takes their normals and the closing
  axis (the direction the jaws push), so two points off to the side of each other on opposing
  faces still count as antipodal.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import open3d as o3d
from numpy.typing import NDArray
from scipy.spatial import cKDTree

from estimator.analysis import FingerContacts, force_closure_mu
from estimator.geometry import transform_points
from estimator.grasp import GraspSet
from estimator.pointcloud import voxel_first_indices

__all__ = ["ObservedSurface", "observed_contact_mu", "oriented_normals", "views_in_ref"]


def oriented_normals(points: NDArray, viewpoints: NDArray, neighbours: int,
                     where: NDArray[np.bool_] | None = None) -> NDArray[np.float64]:
    """Unit normals (N, 3) from PCA over ``neighbours`` points, flipped toward each point's viewpoint (N, 3).

    ``where`` (N,) bool: only these points' normals are wanted (NaN elsewhere); they are the same as
    without it, since the estimate runs on these points and their neighbours, at a fraction of the
    cost when few are wanted.
    """
    points = np.asarray(points, dtype=np.float64)
    normals = np.full(points.shape, np.nan)
    subset = np.arange(len(points))
    if where is not None and not where.all():
        if not where.any():
            return normals
        _, nearest = cKDTree(points).query(points[where], min(neighbours, len(points)))
        needed = np.zeros(len(points), dtype=bool)
        needed[nearest] = True
        subset = np.flatnonzero(needed)
    pcd = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(points[subset]))
    pcd.estimate_normals(o3d.geometry.KDTreeSearchParamKNN(neighbours))
    found = np.asarray(pcd.normals)
    flip = np.einsum("ij,ij->i", found, viewpoints[subset] - points[subset]) < 0
    found[flip] *= -1.0
    normals[subset] = found
    if where is not None:
        normals[~where] = np.nan
    return normals


def views_in_ref(ref: NDArray, aux: NDArray | None = None,
                 T_ref_aux: NDArray | None = None) -> list[tuple[NDArray[np.float64], NDArray[np.float64]]]:
    """(cloud (M, 3), camera position (3,)) per view in the reference camera frame, for
    :meth:`ObservedSurface.from_views`: the reference cloud at the origin, the aux cloud moved by
    ``T_ref_aux`` (required with it) with its camera at ``T_ref_aux``'s translation."""
    views = [(np.asarray(ref, dtype=np.float64).reshape(-1, 3), np.zeros(3))]
    if aux is not None:
        if T_ref_aux is None:
            raise ValueError("an auxiliary cloud needs T_ref_aux")
        T = np.asarray(T_ref_aux, dtype=np.float64)
        views.append((transform_points(T, np.asarray(aux, dtype=np.float64).reshape(-1, 3)), T[:3, 3]))
    return views


@dataclass(frozen=True)
class ObservedSurface:
    """Observed points (N, 3) and their outward normals (N, 3), in one frame [m]."""

    points: NDArray[np.float64]
    normals: NDArray[np.float64]

    @classmethod
    def from_views(cls, views: Sequence[tuple[NDArray, NDArray]], voxel_m: float = 0.003,
                   neighbours: int = 16, around: GraspSet | None = None) -> ObservedSurface:
        """From (cloud (M, 3), camera position (3,)) per view, all in the same frame: each cloud
        voxel-downsampled (first point per voxel) and given normals toward its own camera.

        ``around``: keep only the points within reach of these grasps' closing regions plus
        ``NORMAL_MARGIN_M`` (so the kept points near a grasp have the same neighbours, hence the
        same normals): :func:`observed_contact_mu` of those grasps is unchanged, and a wide table
        view costs a fraction of the normal estimation."""
        pts, nrm = [], []
        keep = None if around is None else _within_reach(around)
        for cloud, eye in views:
            p = np.asarray(cloud, dtype=np.float64).reshape(-1, 3)
            p = p[voxel_first_indices(p, voxel_m)]
            if keep is not None:
                p = p[keep(p)]
            if len(p) < neighbours:
                continue
            pts.append(p)
            nrm.append(oriented_normals(p, np.broadcast_to(np.asarray(eye, dtype=np.float64), p.shape), neighbours))
        if not pts:
            return cls(np.zeros((0, 3)), np.zeros((0, 3)))
        return cls(np.concatenate(pts), np.concatenate(nrm))


FINGERTIP_SLAB_M = 0.01  # the last centimetre of the fingers, where they meet the surface first
NORMAL_MARGIN_M = 0.03  # beyond any 16-neighbour patch of a 3 mm voxel cloud


def _within_reach(grasps: GraspSet):
    """A mask function: points (M, 3) within a closing region's reach of a grasp centre, plus the margin."""
    reach = np.sqrt(np.maximum(np.asarray(grasps.depth), FINGERTIP_SLAB_M) ** 2 + (0.5 * np.asarray(grasps.width)) ** 2
                    + (0.5 * np.asarray(grasps.height)) ** 2)
    radius = float(reach.max(initial=0.0)) + NORMAL_MARGIN_M
    tree = cKDTree(np.asarray(grasps.translation, dtype=np.float64).reshape(-1, 3))

    def keep(points: NDArray) -> NDArray[np.bool_]:
        if tree.n == 0:
            return np.zeros(len(points), dtype=bool)
        return np.isfinite(tree.query(points, distance_upper_bound=radius)[0])
    return keep


def observed_contact_mu(surface: ObservedSurface, grasps: GraspSet,
                        slab_m: float = FINGERTIP_SLAB_M) -> NDArray[np.float64]:
    """(N,) friction the grasps need on the observed surface (the analysis grid's mu), -1 where
    the fingertip slab holds no observed point on one side of the grasp centre or the contacts
    admit no force closure (module docstring).  Grasps are in the surface's frame."""
    mu = np.full(len(grasps), -1.0)
    if len(surface.points) == 0:
        return mu
    c0 = np.full((len(grasps), 3), np.nan)
    c1, n0, n1 = c0.copy(), c0.copy(), c0.copy()
    for i in range(len(grasps)):
        R, t = grasps.rotation[i], grasps.translation[i]
        q = (surface.points - t) @ R  # grasp frame: x approach, y closing, z finger height
        d, half_w, half_h = grasps.depth[i], 0.5 * grasps.width[i], 0.5 * grasps.height[i]
        inside = np.flatnonzero((q[:, 0] > d - slab_m) & (q[:, 0] <= d) & (np.abs(q[:, 2]) < half_h)
                                & (np.abs(q[:, 1]) < half_w))
        if len(inside) < 2:
            continue
        y = q[inside, 1]
        j0, j1 = inside[np.argmin(y)], inside[np.argmax(y)]  # finger 0 closes from -y, finger 1 from +y
        if q[j0, 1] >= 0 or q[j1, 1] <= 0:
            continue
        # The jaws push along the closing axis: the contacts on it, where the fingers meet them
        c0[i], c1[i] = t + q[j0, 1] * R[:, 1], t + q[j1, 1] * R[:, 1]
        n0[i], n1[i] = surface.normals[j0], surface.normals[j1]
    found = np.isfinite(c0[:, 0])
    if found.any():
        k = int(found.sum())
        contacts = FingerContacts(points=np.stack([c0[found], c1[found]], axis=1),
                                  normals=np.stack([n0[found], n1[found]], axis=1),
                                  hit=np.ones((k, 2), dtype=bool), object_id=np.zeros((k, 2), dtype=np.int64),
                                  start_inside=np.zeros((k, 2), dtype=bool))
        mu[found] = force_closure_mu(contacts)[0]
    return mu
