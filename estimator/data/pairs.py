"""Cross-view pairs: a reference and an auxiliary view of one scene, with point correspondences.

For views i (ref) and j (aux) of one scene and camera, ``T_ref_aux = inv(camera_poses[i]) @
camera_poses[j]`` (camera_poses[k] = T_cam0_camk).  *Matches* are (ref, aux) point index pairs
whose positions coincide in 3-D: each aux point moved into the ref frame takes its nearest ref
point when that lies within ``match_radius_m`` (default 5 mm, one voxel).  *Non-matches* are
(ref, aux) pairs on the same object whose best approach directions (see
:class:`estimator.data.reader.FrameSample`) differ by more than ``non_match_angle_deg``; they carry
that angle theta for the adaptive margin M = 1 - cos(theta) of the self-supervised loss.

Example:
    >>> reader = GraspNetReader(root)  # doctest: +SKIP
    >>> pair = make_pair(reader, scene=0, ref_ann=0, cfg=PairConfig(), rng=np.random.default_rng(0))
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal

import numpy as np
from numpy.typing import NDArray
from scipy.spatial import cKDTree

from estimator.config import check
from estimator.data.reader import FrameSample, GraspNetReader, SampleConfig
from estimator.geometry import invert, transform_points

__all__ = [
    "PairConfig",
    "PairSample",
    "ViewPolicy",
    "choose_aux_view",
    "find_matches",
    "find_non_matches",
    "make_pair",
    "relative_pose",
    "view_angles",
]

_MAX_CANDIDATES = 2048


@dataclass(frozen=True)
class ViewPolicy:
    """How the auxiliary view is drawn for a reference view.

    ``uniform``: any other view of the scene, uniformly (the paper's test protocol).
    ``angular``: a view whose optical axis makes an angle in [min_angle_deg, max_angle_deg] with
    the reference's; if none does, the closest one outside the range.
    """

    mode: Literal["uniform", "angular"] = "uniform"
    min_angle_deg: float = 0.0
    max_angle_deg: float = 180.0

    def __post_init__(self) -> None:
        check(0.0 <= self.min_angle_deg <= self.max_angle_deg <= 180.0, "max_angle_deg",
              f"need 0 <= min_angle_deg <= max_angle_deg <= 180, got {self.min_angle_deg}, {self.max_angle_deg}")


@dataclass(frozen=True)
class PairConfig:
    """Cross-view pair construction.

    Attributes:
        sample: how each view is sampled.
        view_policy: how the aux view is chosen.
        match_radius_m: largest distance of a match [m] (GSNet's voxel size, 5 mm).
        non_match_angle_deg: smallest approach-direction difference of a non-match [deg].
        max_non_matches: cap on non-matches per pair (drawn at random).
    """

    sample: SampleConfig = field(default_factory=SampleConfig)
    view_policy: ViewPolicy = field(default_factory=ViewPolicy)
    match_radius_m: float = 0.005
    non_match_angle_deg: float = 60.0
    max_non_matches: int = 2048

    def __post_init__(self) -> None:
        check(self.match_radius_m > 0, "match_radius_m", f"must be > 0, got {self.match_radius_m}")
        check(0 < self.non_match_angle_deg < 180, "non_match_angle_deg",
              f"must be in (0, 180), got {self.non_match_angle_deg}")
        check(self.max_non_matches >= 0, "max_non_matches", f"must be >= 0, got {self.max_non_matches}")


@dataclass(frozen=True)
class PairSample:
    """Two views of one scene with their correspondences (no torch).

    Attributes:
        ref, aux: the two sampled frames (each in its own camera frame).
        T_ref_aux: (4, 4) maps aux camera coordinates into the ref camera frame.
        matches: (K, 2) int64 (ref index, aux index) into ``ref.points`` / ``aux.points``.
        match_distance_m: (K,) float32 3-D distance of each match after moving aux into ref.
        non_matches: (L, 2) int64 (ref index, aux index).
        non_match_angle_rad: (L,) float32 angle between the two points' best approaches.
    """

    ref: FrameSample
    aux: FrameSample
    T_ref_aux: NDArray[np.float64]
    matches: NDArray[np.int64]
    match_distance_m: NDArray[np.float32]
    non_matches: NDArray[np.int64]
    non_match_angle_rad: NDArray[np.float32]


def relative_pose(camera_poses: NDArray, ref: int, aux: int) -> NDArray[np.float64]:
    """T_ref_aux = inv(camera_poses[ref]) @ camera_poses[aux]."""
    return invert(camera_poses[ref]) @ np.asarray(camera_poses[aux], dtype=np.float64)


def view_angles(camera_poses: NDArray, ref: int) -> NDArray[np.float64]:
    """(V,) angle [rad] between the optical axis (camera z) of each view and that of ``ref``."""
    z = np.asarray(camera_poses, dtype=np.float64)[:, :3, 2]
    return np.arccos(np.clip(z @ z[ref], -1.0, 1.0))


def choose_aux_view(camera_poses: NDArray, ref: int, policy: ViewPolicy, rng: np.random.Generator) -> int:
    """An aux view index != ``ref`` drawn by ``policy``."""
    n = len(camera_poses)
    if n < 2:
        raise ValueError(f"a scene needs at least 2 views for a pair, got {n}")
    if not 0 <= ref < n:
        raise ValueError(f"reference view {ref} out of range 0..{n - 1}")
    others = np.delete(np.arange(n), ref)
    if policy.mode == "uniform":
        return int(rng.choice(others))
    ang = np.rad2deg(view_angles(camera_poses, ref))[others]
    inside = others[(ang >= policy.min_angle_deg) & (ang <= policy.max_angle_deg)]
    if len(inside):
        return int(rng.choice(inside))
    gap = np.maximum(policy.min_angle_deg - ang, ang - policy.max_angle_deg)
    return int(others[np.argmin(gap)])


def find_matches(
    ref_points: NDArray, aux_points: NDArray, T_ref_aux: NDArray, radius_m: float
) -> tuple[NDArray[np.int64], NDArray[np.float32]]:
    """(K, 2) (ref, aux) index pairs: each aux point's nearest ref point within ``radius_m``,
    after moving the aux points into the ref frame; and the (K,) distances."""
    if len(ref_points) == 0 or len(aux_points) == 0:
        return np.zeros((0, 2), dtype=np.int64), np.zeros(0, dtype=np.float32)
    moved = transform_points(T_ref_aux, aux_points)
    dist, nearest = cKDTree(np.asarray(ref_points, dtype=np.float64)).query(moved, k=1, distance_upper_bound=radius_m)
    ok = np.isfinite(dist)
    pairs = np.stack([nearest[ok], np.nonzero(ok)[0]], axis=1).astype(np.int64)
    return pairs, dist[ok].astype(np.float32)


def find_non_matches(
    ref: FrameSample, aux: FrameSample, T_ref_aux: NDArray, min_angle_deg: float, max_pairs: int,
    rng: np.random.Generator,
) -> tuple[NDArray[np.int64], NDArray[np.float32]]:
    """(L, 2) (ref, aux) pairs on the same object whose best approaches (aux rotated into the ref
    frame) differ by more than ``min_angle_deg``, with the (L,) angles [rad]; at most ``max_pairs``
    pairs, drawn at random from all such pairs, spread over objects in proportion to their count."""
    R = np.asarray(T_ref_aux, dtype=np.float64)[:3, :3]
    aux_approach = aux.best_approach.astype(np.float64) @ R.T
    cos_max = np.cos(np.deg2rad(min_angle_deg))
    per_object: list[tuple[NDArray, NDArray, NDArray]] = []
    for seg in np.intersect1d(ref.segment[ref.segment > 0], aux.segment[aux.segment > 0]):
        i = np.nonzero((ref.segment == seg) & ref.has_approach)[0]
        j = np.nonzero((aux.segment == seg) & aux.has_approach)[0]
        if len(i) == 0 or len(j) == 0:
            continue
        # bound the (i, j) angle table; the pairs are subsampled at random below anyway
        i = np.sort(rng.choice(i, min(len(i), _MAX_CANDIDATES), replace=False))
        j = np.sort(rng.choice(j, min(len(j), _MAX_CANDIDATES), replace=False))
        cos = ref.best_approach[i].astype(np.float64) @ aux_approach[j].T
        ii, jj = np.nonzero(cos < cos_max)
        if len(ii):
            per_object.append((i[ii], j[jj], np.arccos(np.clip(cos[ii, jj], -1.0, 1.0))))
    if not per_object or max_pairs == 0:
        return np.zeros((0, 2), dtype=np.int64), np.zeros(0, dtype=np.float32)
    i_all, j_all, ang = (np.concatenate(x) for x in zip(*per_object))
    if len(ang) > max_pairs:
        keep = np.sort(rng.choice(len(ang), max_pairs, replace=False))
        i_all, j_all, ang = i_all[keep], j_all[keep], ang[keep]
    return np.stack([i_all, j_all], axis=1).astype(np.int64), ang.astype(np.float32)


def make_pair(
    reader: GraspNetReader, scene: int, ref_ann: int, cfg: PairConfig, rng: np.random.Generator,
    aux_ann: int | None = None,
) -> PairSample:
    """Sample a cross-view pair for reference view ``ref_ann`` (aux drawn by the policy unless given)."""
    poses = reader.camera_poses(scene)
    if aux_ann is None:
        aux_ann = choose_aux_view(poses, ref_ann, cfg.view_policy, rng)
    T_ref_aux = relative_pose(poses, ref_ann, aux_ann)
    ref = reader.frame_sample(scene, ref_ann, cfg.sample, rng)
    aux = reader.frame_sample(scene, aux_ann, cfg.sample, rng)
    matches, dist = find_matches(ref.points, aux.points, T_ref_aux, cfg.match_radius_m)
    non_matches, angles = find_non_matches(ref, aux, T_ref_aux, cfg.non_match_angle_deg, cfg.max_non_matches, rng)
    return PairSample(ref=ref, aux=aux, T_ref_aux=T_ref_aux, matches=matches, match_distance_m=dist,
                      non_matches=non_matches, non_match_angle_rad=angles)
