"""GSNet graspness: per-point fraction of valid collision-free grasps, nearest grasp point, min-max."""

import numpy as np
import pytest

from estimator.data.graspness import best_views, per_object_graspness, point_graspness, scene_graspness
from estimator.geometry import make_transform, rot_z

SHAPE = (300, 12, 4)


def _scores(n_points):
    return -np.ones((n_points, *SHAPE), dtype=np.float32)


def test_point_graspness_counts_only_valid_collision_free_cells_up_to_mu_0_8():
    scores = _scores(3)
    scores[0, 5, :, :] = 0.5  # 48 valid cells
    scores[0, 6, 0, 0] = 0.8  # the threshold itself counts
    scores[0, 7, 0, 0] = 0.9  # above the threshold
    scores[1, 0:2, :, :] = 0.3  # 96 cells, of which 48 collide
    collision = np.zeros(scores.shape, dtype=bool)
    collision[1, 1] = True
    g = point_graspness(scores, collision)
    assert g.shape == (3,)
    assert g[0] == pytest.approx(49 / 14400)
    assert g[1] == pytest.approx(48 / 14400)
    assert g[2] == 0.0


def test_point_graspness_rejects_mismatched_collision():
    with pytest.raises(ValueError, match="collision shape"):
        point_graspness(_scores(2), np.zeros((3, *SHAPE), dtype=bool))


def test_best_view_is_the_view_with_most_valid_cells():
    scores = _scores(2)
    scores[0, 10, :2, :] = 0.4  # 8 cells
    scores[0, 20, :, :] = 0.4  # 48 cells -> best
    view, valid = best_views(scores, None)
    assert view[0] == 20 and valid[0]
    assert not valid[1]


def test_scene_graspness_takes_nearest_grasp_point_and_normalizes_per_frame():
    # object A at x = 0, object B posed 0.5 m away and rotated; grasp points 1 cm apart
    pts_a = np.array([[0.0, 0.0, 0.0], [0.01, 0.0, 0.0]])
    pts_b = np.array([[0.0, 0.0, 0.0]])
    pose_a = make_transform(np.eye(3), [0.0, 0.0, 0.5])
    pose_b = make_transform(rot_z(1.0), [0.5, 0.0, 0.5])
    g_a = np.array([0.2, 0.6])
    g_b = np.array([0.4])
    cloud = np.array([
        [0.001, 0.0, 0.5],  # nearest: A0 (0.2)
        [0.012, 0.0, 0.5],  # nearest: A1 (0.6)
        [0.49, 0.0, 0.5],  # nearest: B0 (0.4)
    ])
    out = scene_graspness(cloud, [pts_a, pts_b], [pose_a, pose_b[:3]], [g_a, g_b])
    assert out.shape == (3, 1) and out.dtype == np.float64
    np.testing.assert_allclose(out[:, 0], [0.0, 1.0, 0.5])


def test_scene_graspness_constant_frame_is_zero_not_nan():
    out = scene_graspness(np.ones((4, 3)), [np.zeros((2, 3))], [np.eye(4)], [np.zeros(2)])
    np.testing.assert_array_equal(out, np.zeros((4, 1)))


def test_per_object_graspness_scales_each_object_to_its_own_best_point():
    g = np.array([0.02, 0.01, 0.0, 1.0, 0.5, 0.0, 0.0, 0.03]).reshape(-1, 1)
    segment = np.array([3, 3, 3, 1, 1, 5, 5, 0])  # a flat object, a lemon, one without grasps, table
    out = per_object_graspness(g, segment)
    assert out.shape == (8, 1)
    np.testing.assert_allclose(out[:, 0], [1.0, 0.5, 0.0, 1.0, 0.5, 0.0, 0.0, 0.03])


def test_per_object_graspness_rejects_mismatched_segment():
    with pytest.raises(ValueError, match="segment has 2 points, graspness 3"):
        per_object_graspness(np.zeros(3), np.zeros(2, dtype=int))
