"""Table-plane RANSAC (``estimator.pointcloud.fit_table_plane``)."""

import numpy as np

from estimator.geometry import rot_x
from estimator.pointcloud import fit_table_plane


def _tilted_table(rng: np.random.Generator, n_table: int = 20000, n_clutter: int = 6000):
    """A table 0.55 m below the camera tilted 20 deg about x, with 1 mm noise, and a box on it."""
    R = rot_x(np.deg2rad(20.0))
    up = R @ np.array([0.0, 0.0, -1.0])  # toward the camera
    centre = np.array([0.0, 0.0, 0.55])
    u, v = R[:, 0], R[:, 1]
    st = rng.uniform(-0.2, 0.2, (n_table, 2))
    table = centre + st[:, :1] * u + st[:, 1:] * v + rng.normal(0.0, 0.001, (n_table, 1)) * up
    box = centre + rng.uniform(-0.04, 0.04, (n_clutter, 1)) * u + rng.uniform(-0.04, 0.04, (n_clutter, 1)) * v \
        + rng.uniform(0.01, 0.08, (n_clutter, 1)) * up
    return np.concatenate([table, box]), n_table, up, -float(centre @ up)


def test_recovers_a_tilted_table_under_clutter():
    points, n_table, up_true, offset_true = _tilted_table(np.random.default_rng(0))
    inliers, up, offset = fit_table_plane(points, distance_m=0.005, iterations=200, seed=0)
    assert np.degrees(np.arccos(min(1.0, up @ up_true))) < 0.2
    assert abs(offset - offset_true) < 0.0005
    assert inliers[:n_table].mean() > 0.99  # the table's points
    assert inliers[n_table:].mean() < 0.1  # and hardly any of the box (its bottom 1 cm touches the band)


def test_scoring_a_subsample_picks_the_plane_full_scoring_picks():
    points, *_ = _tilted_table(np.random.default_rng(1), n_table=60000, n_clutter=20000)
    sub = fit_table_plane(points, 0.005, 100, seed=3)
    full = fit_table_plane(points, 0.005, 100, seed=3, max_scored=len(points))
    assert np.count_nonzero(sub[0] != full[0]) <= 0.001 * len(points)
    assert np.degrees(np.arccos(min(1.0, sub[1] @ full[1]))) < 0.05


def test_no_dominant_plane_is_none():
    rng = np.random.default_rng(2)
    sphere = rng.normal(size=(5000, 3))
    sphere = 0.1 * sphere / np.linalg.norm(sphere, axis=1, keepdims=True) + np.array([0.0, 0.0, 0.5])
    assert fit_table_plane(sphere, 0.005, 200, seed=0) is None


def test_ball_pairs_are_the_ball_queries_pairs_in_their_order():
    from scipy.spatial import cKDTree

    from estimator.pointcloud import ball_pairs

    rng = np.random.default_rng(5)
    tree = cKDTree(rng.uniform(0.0, 1.0, (2000, 3)))
    centres = rng.uniform(0.0, 1.0, (60, 3))
    owner, point = ball_pairs(centres, tree, 0.1)
    lists = tree.query_ball_point(centres, 0.1)
    assert owner.tolist() == [c for c, near in enumerate(lists) for _ in near]
    assert point.tolist() == [j for near in lists for j in sorted(near)]
    assert len(point) > 100
    # runs of three centres share an owner: each point once per owner
    owner3, point3 = ball_pairs(centres, tree, 0.1, group=3)
    expected = [(g, j) for g in range(20) for j in sorted(set().union(*lists[3 * g:3 * g + 3]))]
    assert list(zip(owner3.tolist(), point3.tolist())) == expected
    assert len(expected) < len(point)  # the test exercised shared points
    assert [len(a) for a in ball_pairs(np.zeros((0, 3)), tree, 0.1)] == [0, 0]
