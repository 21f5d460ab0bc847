"""SELECT: turn the estimator's candidates into an ordered list of grasps worth planning.

Filters, cheapest first: score, width (gripper opening), grasp centre inside the workspace,
and approach tilt from straight down.  IK reachability, limits, table collision and the sweep of
the opened gripper against the observed cloud are decided by planning, candidate by candidate, in
``ClutterRemoval``; earlier failures push nearby candidates to the end, and with
``selection.failed_grasp_repeat_m`` a candidate that repeats one (same place, same orientation up to
the fingers' swap) is dropped.
"""

from __future__ import annotations

import enum
from collections import Counter

import numpy as np
from numpy.typing import NDArray

from estimator.cell import CellConfig
from estimator.geometry import make_transform, rotation_angle
from estimator.grasp import GraspSet
from estimator.gripper import GripperConfig
from robot_app.app_config import AppConfig

__all__ = ["CandidateRejection", "execution_pose", "select_candidates"]


class CandidateRejection(enum.Enum):
    LOW_SCORE = "LOW_SCORE"
    TOO_WIDE = "TOO_WIDE"
    OUTSIDE_WORKSPACE = "OUTSIDE_WORKSPACE"
    TILT = "TILT"
    LOW_PROBABILITY = "LOW_PROBABILITY"
    REPEATS_FAILURE = "REPEATS_FAILURE"
    SAFETY = "SAFETY"


def execution_pose(grasps_base: GraspSet, i: int) -> NDArray[np.float64]:
    """(4, 4) pose to plan for grasp i: the grasp frame moved to the fingertip line.

    A GraspNet grasp's fingers reach ``depth`` past its centre along the approach; the robot's
    TCP sits at the fingertips, so the TCP goes to ``t + depth * approach``.
    """
    R = grasps_base.rotation[i]
    return make_transform(R, grasps_base.translation[i] + grasps_base.depth[i] * R[:, 0])


def select_candidates(grasps_base: GraspSet, gripper: GripperConfig, cfg: AppConfig, cell: CellConfig,
                      failed_base: NDArray | None = None, preferred: NDArray | None = None,
                      key: NDArray | None = None, after_failure: bool = False,
                      ) -> tuple[list[tuple[int, NDArray[np.float64]]], Counter]:
    """Candidates that pass the cheap filters, preferred ones first, each group highest key first.

    Args:
        grasps_base: the estimator's grasps moved into the base frame.
        gripper: the gripper model (opening).
        cfg: the app config (selection section).
        cell: the work cell (workspace box).
        failed_base: (F, 4, 4) execution poses (``execution_pose``) of grasps that failed earlier in
            the run; candidates within ``selection.failed_grasp_radius_m`` of one go after all
            others, so a failure is not simply repeated, and those that repeat one
            (``selection.failed_grasp_repeat_m`` / ``_deg``) are dropped.
        preferred: (N,) bool, candidates to try before the others; None = key order alone.
        key: (N,) the order to try candidates in, highest first (a grasp ranker's probability:
            ``selection.min_probability`` applies to it); None = the estimator's score.
            ``selection.min_score`` always applies to the score.
        after_failure: the last attempt failed (``selection.min_probability_after_failure``
            applies instead).

    Returns:
        ([(index into grasps_base, T_base_grasp for planning)], Counter of rejections by reason).
    """
    sel = cfg.selection
    rejected: Counter = Counter()
    inside = cell.workspace_base(xy_margin_m=sel.workspace_margin_m).contains(grasps_base.translation)
    cos_tilt = np.cos(np.deg2rad(sel.max_tilt_deg))
    out = []
    first = np.zeros(len(grasps_base), dtype=bool) if preferred is None else np.asarray(preferred, dtype=bool)
    order_key = grasps_base.score if key is None else np.asarray(key, dtype=np.float64)
    min_probability = sel.probability_floor(after_failure)
    for i in np.lexsort((-order_key, ~first)):  # stable: equal keys keep the estimator's order
        if grasps_base.score[i] < sel.min_score:
            rejected[CandidateRejection.LOW_SCORE] += 1
        elif grasps_base.width[i] > gripper.max_width_m + sel.max_width_excess_m:
            rejected[CandidateRejection.TOO_WIDE] += 1
        elif not inside[i]:
            rejected[CandidateRejection.OUTSIDE_WORKSPACE] += 1
        elif -grasps_base.rotation[i][2, 0] < cos_tilt:  # approach . (0, 0, -1)
            rejected[CandidateRejection.TILT] += 1
        elif key is not None and order_key[i] < min_probability:
            rejected[CandidateRejection.LOW_PROBABILITY] += 1
        else:
            out.append((int(i), execution_pose(grasps_base, int(i))))
    if failed_base is not None and len(failed_base) and out:
        failed = np.asarray(failed_base, dtype=np.float64).reshape(-1, 4, 4)
        T = np.array([T for _, T in out])
        dist = np.linalg.norm(T[:, None, :3, 3] - failed[None, :, :3, 3], axis=2)  # (candidates, failures)
        if sel.failed_grasp_repeat_m is not None:
            # the half turn about the approach swaps the fingers: the same grasp
            turned = failed[:, :3, :3] * np.array([1.0, -1.0, -1.0])
            angle = np.minimum(rotation_angle(T[:, None, :3, :3], failed[None, :, :3, :3]),
                               rotation_angle(T[:, None, :3, :3], turned[None]))
            repeat = np.any((dist < sel.failed_grasp_repeat_m) & (angle < np.deg2rad(sel.failed_grasp_repeat_deg)),
                            axis=1)
            rejected[CandidateRejection.REPEATS_FAILURE] += int(repeat.sum())
            out, dist = [c for c, r in zip(out, repeat) if not r], dist[~repeat]
        retry = np.min(dist, axis=1) < sel.failed_grasp_radius_m if len(out) else np.zeros(0, bool)
        out = [c for c, r in zip(out, retry) if not r] + [c for c, r in zip(out, retry) if r]
    return out, rejected
