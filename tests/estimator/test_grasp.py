"""GraspSet: exact (N,17) round trip, transforms, sort/top-k and graspnetAPI-style NMS."""

from __future__ import annotations

import numpy as np
import pytest

from estimator.geometry import invert, make_transform, rot_x, rot_z, viewpoint_to_rotation
from estimator.grasp import GraspSet
from estimator.gripper import load_gripper


def make_set(n=20, seed=0):
    rng = np.random.default_rng(seed)
    R = viewpoint_to_rotation(rng.normal(size=(n, 3)), rng.uniform(0, np.pi, n))
    return GraspSet.create(
        score=rng.uniform(size=n), width=rng.uniform(0.01, 0.1, n), rotation=R,
        translation=rng.normal(size=(n, 3)), depth=rng.choice([0.01, 0.02, 0.03, 0.04], n),
        height=0.02, object_id=rng.integers(0, 88, n),
    )


def test_graspnet_row_layout_is_exact():
    g = make_set()
    rows = g.to_array(np.float64)
    assert rows.shape == (20, 17)
    np.testing.assert_array_equal(rows[:, 0], g.score)
    np.testing.assert_array_equal(rows[:, 1], g.width)
    np.testing.assert_array_equal(rows[:, 2], g.height)
    np.testing.assert_array_equal(rows[:, 3], g.depth)
    np.testing.assert_array_equal(rows[:, 4:13], g.rotation.reshape(-1, 9))  # row-major
    np.testing.assert_array_equal(rows[:, [4, 7, 10]], g.approach)  # graspnet.md 7.1
    np.testing.assert_array_equal(rows[:, 13:16], g.translation)
    np.testing.assert_array_equal(rows[:, 16], g.object_id)
    back = GraspSet.from_array(rows)
    for name in ("score", "width", "height", "depth", "rotation", "translation", "object_id"):
        np.testing.assert_array_equal(getattr(back, name), getattr(g, name))


def test_bad_shapes_are_rejected():
    with pytest.raises(ValueError, match=r"\(N, 17\)"):
        GraspSet.from_array(np.zeros((3, 16)))
    with pytest.raises(ValueError, match="rotation"):
        GraspSet(np.zeros(2), np.zeros(2), np.zeros(2), np.zeros(2), np.zeros((3, 3, 3)), np.zeros((2, 3)),
                 np.zeros(2, dtype=np.int64))


def test_sort_topk_and_transform():
    g = make_set()
    s = g.sorted()
    assert np.all(np.diff(s.score) <= 0)
    top = g.top_k(5)
    assert len(top) == 5 and top.score[0] == g.score.max()
    T = make_transform(rot_z(0.7) @ rot_x(0.2), [0.1, -0.3, 0.5])
    moved = g.transformed(T)
    np.testing.assert_allclose(moved.translation, g.translation @ T[:3, :3].T + T[:3, 3])
    back = moved.transformed(invert(T))
    np.testing.assert_allclose(back.rotation, g.rotation, atol=1e-12)
    np.testing.assert_allclose(back.translation, g.translation, atol=1e-12)
    assert len(GraspSet.empty()) == 0 and len(GraspSet.concatenate([g, g])) == 40


def test_nms_suppresses_only_close_and_aligned():
    R0 = np.eye(3)
    grasps = GraspSet.create(
        score=[0.9, 0.8, 0.7, 0.6, 0.5],
        width=0.05,
        rotation=[R0, R0, rot_x(np.deg2rad(45)), R0, rot_x(np.deg2rad(25))],
        translation=[[0, 0, 0], [0.02, 0, 0], [0.01, 0, 0], [0.05, 0, 0], [0, 0.01, 0]],
    )
    kept = grasps.nms()
    # 0.8: 2 cm away, same rotation -> suppressed; 0.7: 45 deg apart -> kept; 0.6: 5 cm -> kept;
    # 0.5: 1 cm and 25 deg -> suppressed.
    np.testing.assert_allclose(kept.score, [0.9, 0.7, 0.6])
    assert len(GraspSet.empty().nms()) == 0


def test_top_down_grasp_gives_tcp_z_down():
    gripper = load_gripper("configs/gripper/ag95.yaml")
    # Approach straight down in the base frame, closing along base y.
    R_base_grasp = viewpoint_to_rotation([[0.0, 0.0, -1.0]], [0.0])[0]
    T_base_grasp = make_transform(R_base_grasp, [0.4, 0.0, 0.05])
    T_base_tcp = gripper.tcp_poses(T_base_grasp)
    np.testing.assert_allclose(T_base_tcp[:3, 2], [0, 0, -1], atol=1e-12)  # TCP z = approach = down
    np.testing.assert_allclose(T_base_tcp[:3, 1], R_base_grasp[:, 1], atol=1e-12)  # TCP y = closing
    np.testing.assert_allclose(T_base_tcp[:3, 3], [0.4, 0.0, 0.05], atol=1e-12)
