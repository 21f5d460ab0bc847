"""Candidate filters before planning: the width rule (an estimator's width is an opening request)."""

from __future__ import annotations

import dataclasses

import numpy as np

from estimator.geometry import viewpoint_to_rotation
from estimator.grasp import GraspSet
from robot_app.app_config import load_app_config
from robot_app.kinematics import RobotModel
from robot_app.selection import CandidateRejection, select_candidates
from tests.robot_app.app_helpers import DEMO


def test_a_request_a_little_wider_than_the_gripper_opens_it_fully_and_a_much_wider_one_is_dropped():
    cfg = load_app_config(DEMO)
    model = RobotModel.from_config(cfg.robot_config)
    g, excess = model.gripper, cfg.selection.max_width_excess_m
    centre = np.asarray(model.cell.table_origin_base_m) + [0.0, 0.0, 0.03]
    widths = [0.05, g.max_width_m + 0.5 * excess, g.max_width_m + 2.0 * excess]
    down = viewpoint_to_rotation(np.array([[0.0, 0.0, -1.0]] * 3), np.zeros(3))
    grasps = GraspSet.create(score=[0.9, 0.8, 0.7], width=widths, rotation=down, translation=[centre] * 3, depth=0.02)
    kept, rejected = select_candidates(grasps, g, cfg, model.cell)
    assert [i for i, _ in kept] == [0, 1]
    assert rejected == {CandidateRejection.TOO_WIDE: 1}
    strict = dataclasses.replace(cfg, selection=dataclasses.replace(cfg.selection, max_width_excess_m=0.0))
    assert [i for i, _ in select_candidates(grasps, g, strict, model.cell)[0]] == [0]


def _four_top_down_grasps():
    """(demo config without its probability floor, robot model, 4 top-down grasps 3 cm above the table
    centre scored 0.9, 0.2, 0.7, 0.4)."""
    cfg = load_app_config(DEMO)
    cfg = dataclasses.replace(cfg, selection=dataclasses.replace(cfg.selection, min_probability=0.0))
    model = RobotModel.from_config(cfg.robot_config)
    centre = np.asarray(model.cell.table_origin_base_m) + [0.0, 0.0, 0.03]
    down = viewpoint_to_rotation(np.array([[0.0, 0.0, -1.0]] * 4), np.zeros(4))
    grasps = GraspSet.create(score=[0.9, 0.2, 0.7, 0.4], width=0.05, rotation=down, translation=[centre] * 4,
                             depth=0.02)
    return cfg, model, grasps


def test_preferred_candidates_go_first_each_group_in_score_order():
    cfg, model, grasps = _four_top_down_grasps()
    order = [i for i, _ in select_candidates(grasps, model.gripper, cfg, model.cell)[0]]
    assert order == [0, 2, 3, 1]
    preferred = np.array([False, True, False, True])
    order = [i for i, _ in select_candidates(grasps, model.gripper, cfg, model.cell, preferred=preferred)[0]]
    assert order == [3, 1, 0, 2]


def test_a_ranker_key_replaces_the_score_order_and_min_score_still_applies_to_the_score():
    cfg, model, grasps = _four_top_down_grasps()
    key = np.array([0.1, 0.8, 0.3, 0.6])
    assert [i for i, _ in select_candidates(grasps, model.gripper, cfg, model.cell, key=key)[0]] == [1, 3, 2, 0]
    picky = dataclasses.replace(cfg, selection=dataclasses.replace(cfg.selection, min_score=0.3))
    kept, rejected = select_candidates(grasps, model.gripper, picky, model.cell, key=key)
    assert [i for i, _ in kept] == [3, 2, 0] and rejected == {CandidateRejection.LOW_SCORE: 1}
    unlikely = dataclasses.replace(cfg, selection=dataclasses.replace(cfg.selection, min_probability=0.5))
    kept, rejected = select_candidates(grasps, model.gripper, unlikely, model.cell, key=key)
    assert [i for i, _ in kept] == [1, 3] and rejected == {CandidateRejection.LOW_PROBABILITY: 2}
    # after a failure the stricter floor holds, where one is set
    for after, kept_after in ((None, [1, 3]), (0.7, [1])):
        sel = dataclasses.replace(cfg.selection, min_probability=0.5, min_probability_after_failure=after)
        careful = dataclasses.replace(cfg, selection=sel)
        assert [i for i, _ in select_candidates(grasps, model.gripper, careful, model.cell, key=key)[0]] == [1, 3]
        kept, rejected = select_candidates(grasps, model.gripper, careful, model.cell, key=key, after_failure=True)
        assert [i for i, _ in kept] == kept_after
        assert rejected == {CandidateRejection.LOW_PROBABILITY: 4 - len(kept_after)}


def test_a_failed_grasp_is_not_repeated_and_its_neighbours_go_last():
    cfg = load_app_config(DEMO)
    sel = dataclasses.replace(cfg.selection, min_probability=0.0, failed_grasp_repeat_m=0.01,
                              failed_grasp_repeat_deg=30.0)
    cfg = dataclasses.replace(cfg, selection=sel)
    model = RobotModel.from_config(cfg.robot_config)
    centre = np.asarray(model.cell.table_origin_base_m) + [0.0, 0.0, 0.03]
    # 0: the failed grasp itself; 1: it with the fingers swapped (a half turn about the approach);
    # 2: a quarter turn about the approach, same place; 3: the same grasp 2 cm away; 4: 10 cm away
    angles = np.deg2rad([0.0, 180.0, 90.0, 0.0, 0.0])
    rotation = viewpoint_to_rotation(np.array([[0.0, 0.0, -1.0]] * 5), angles)
    offsets = np.array([[0, 0, 0], [0, 0, 0], [0, 0, 0], [0.02, 0, 0], [0.1, 0, 0]])
    grasps = GraspSet.create(score=[0.9, 0.8, 0.7, 0.6, 0.5], width=0.05, rotation=rotation,
                             translation=centre + offsets, depth=0.02)
    first, _ = select_candidates(grasps, model.gripper, cfg, model.cell)
    assert [i for i, _ in first] == [0, 1, 2, 3, 4]
    failed = np.array([first[0][1]])  # candidate 0's execution pose failed
    kept, rejected = select_candidates(grasps, model.gripper, cfg, model.cell, failed)
    assert [i for i, _ in kept] == [4, 2, 3] and rejected == {CandidateRejection.REPEATS_FAILURE: 2}
    # without the repeat test, the failed grasp and its twin are only tried last
    reorder_only = dataclasses.replace(cfg, selection=dataclasses.replace(sel, failed_grasp_repeat_m=None))
    kept, rejected = select_candidates(grasps, model.gripper, reorder_only, model.cell, failed)
    assert [i for i, _ in kept] == [4, 0, 1, 2, 3] and not rejected
