"""Cross-view pairs: view choice, T_ref_aux, matches that coincide in 3-D, non-matches with angles."""

import subprocess
import sys

import numpy as np
import pytest

from estimator.data.pairs import ViewPolicy, choose_aux_view, find_matches, find_non_matches, relative_pose
from estimator.data.reader import FrameSample
from estimator.geometry import invert, make_transform, rot_x, rot_y, transform_points


def _look_at(eye, target=(0.0, 0.0, 0.0)):
    """T_table_camera of an OpenCV camera at ``eye`` looking at ``target`` (table z up)."""
    z = np.asarray(target, float) - np.asarray(eye, float)
    z /= np.linalg.norm(z)
    x = np.cross(z, [0.0, 0.0, 1.0])
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    return make_transform(np.stack([x, y, z], axis=1), eye)


def _camera_poses():
    eyes = [(0.4 * np.cos(a), 0.4 * np.sin(a), 0.4) for a in np.linspace(0, 2 * np.pi, 8, endpoint=False)]
    T_table = np.stack([_look_at(e) for e in eyes])
    return np.stack([invert(T_table[0]) @ T for T in T_table]), T_table  # relative to view 0, as the layout


def test_relative_pose_maps_aux_camera_points_into_ref_camera():
    poses, T_table = _camera_poses()
    p_table = np.array([[0.05, -0.02, 0.03]])
    p_ref = transform_points(invert(T_table[2]), p_table)
    p_aux = transform_points(invert(T_table[5]), p_table)
    np.testing.assert_allclose(transform_points(relative_pose(poses, 2, 5), p_aux), p_ref, atol=1e-12)


def test_matches_coincide_in_3d():
    poses, T_table = _camera_poses()
    rng = np.random.default_rng(3)
    grid = np.stack(np.meshgrid(*(np.arange(10) * 0.01,) * 3, indexing="ij"), -1).reshape(-1, 3)  # 1 cm apart
    ref_idx = rng.choice(len(grid), 600, replace=False)
    aux_idx = rng.choice(len(grid), 600, replace=False)
    ref = transform_points(invert(T_table[1]), grid[ref_idx])
    aux = transform_points(invert(T_table[4]), grid[aux_idx]) + rng.normal(0, 0.0005, (600, 3))
    pairs, dist = find_matches(ref, aux, relative_pose(poses, 1, 4), radius_m=0.005)
    common = np.intersect1d(ref_idx, aux_idx)
    assert len(pairs) == len(common) > 100
    np.testing.assert_array_equal(ref_idx[pairs[:, 0]], aux_idx[pairs[:, 1]])  # same grid point
    # moved into the table frame, both ends of a match are within the radius
    gap = transform_points(T_table[1], ref[pairs[:, 0]]) - transform_points(T_table[4], aux[pairs[:, 1]])
    assert np.linalg.norm(gap, axis=1).max() < 0.005
    np.testing.assert_allclose(dist, np.linalg.norm(gap, axis=1), atol=1e-9)


def test_uniform_policy_never_returns_the_reference_and_covers_others():
    poses, _ = _camera_poses()
    rng = np.random.default_rng(0)
    picks = {choose_aux_view(poses, 3, ViewPolicy(), rng) for _ in range(200)}
    assert picks == set(range(8)) - {3}


def test_angular_policy_stays_in_range():
    poses, T_table = _camera_poses()
    rng = np.random.default_rng(0)
    policy = ViewPolicy(mode="angular", min_angle_deg=20.0, max_angle_deg=60.0)
    z = T_table[:, :3, 2]
    for _ in range(50):
        aux = choose_aux_view(poses, 0, policy, rng)
        angle = np.rad2deg(np.arccos(np.clip(z[0] @ z[aux], -1, 1)))
        assert 20.0 <= angle <= 60.0
    with pytest.raises(ValueError, match="at least 2 views"):
        choose_aux_view(poses[:1], 0, ViewPolicy(), rng)


def _sample(points, segment, approach, has):
    n = len(points)
    return FrameSample(
        scene=0, ann=0, points=points.astype(np.float32), indices=np.arange(n), segment=segment.astype(np.int32),
        graspness=np.zeros(n, np.float32), best_approach=approach.astype(np.float32), has_approach=has,
        object_ids=np.zeros(0, np.int64), object_poses=np.zeros((0, 4, 4)), grasps=(), T_table_camera=np.eye(4),
        K=np.eye(3),
    )


def test_non_matches_are_same_object_pairs_with_large_approach_angle():
    rng = np.random.default_rng(1)
    T_ref_aux = make_transform(rot_y(0.7) @ rot_x(0.2), [0.1, 0.0, 0.0])
    n = 40
    seg_ref = np.repeat([1, 2], n // 2)
    seg_aux = np.repeat([1, 2], n // 2)
    dirs = rng.normal(size=(n, 3))
    dirs /= np.linalg.norm(dirs, axis=1, keepdims=True)
    dirs_aux = rng.normal(size=(n, 3))
    dirs_aux /= np.linalg.norm(dirs_aux, axis=1, keepdims=True)
    has_aux = np.ones(n, bool)
    has_aux[5] = False
    ref = _sample(rng.normal(size=(n, 3)), seg_ref, dirs, np.ones(n, bool))
    aux = _sample(rng.normal(size=(n, 3)), seg_aux, dirs_aux, has_aux)
    pairs, ang = find_non_matches(ref, aux, T_ref_aux, 60.0, max_pairs=10_000, rng=rng)
    assert len(pairs) > 50
    assert np.all(seg_ref[pairs[:, 0]] == seg_aux[pairs[:, 1]])
    assert 5 not in pairs[:, 1]
    in_ref = dirs_aux[pairs[:, 1]] @ T_ref_aux[:3, :3].T  # aux approaches seen from the ref camera
    expected = np.arccos(np.clip(np.sum(dirs[pairs[:, 0]] * in_ref, axis=1), -1, 1))
    np.testing.assert_allclose(ang, expected, atol=1e-5)
    assert ang.min() > np.deg2rad(60.0)
    # every qualifying pair was found (no cap hit)
    all_in_ref = dirs_aux @ T_ref_aux[:3, :3].T
    count = sum(
        1 for i in range(n) for j in range(n)
        if seg_ref[i] == seg_aux[j] and has_aux[j] and dirs[i] @ all_in_ref[j] < 0.5
    )
    assert len(pairs) == count
    capped, _ = find_non_matches(ref, aux, T_ref_aux, 60.0, max_pairs=7, rng=rng)
    assert len(capped) == 7


def test_data_package_does_not_import_torch():
    code = "import sys, estimator.data; assert 'torch' not in sys.modules, 'estimator.data imported torch'"
    subprocess.run([sys.executable, "-c", code], check=True, timeout=60)
