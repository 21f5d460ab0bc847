"""Transforms, approach views and the view+angle -> rotation convention (graspnet.md 2.4-2.5)."""

from __future__ import annotations

import numpy as np
import pytest

from estimator.geometry import (
    generate_views,
    invert,
    make_transform,
    matrix_from_quat_xyzw,
    quat_xyzw_from_matrix,
    rot_x,
    rot_z,
    rotation_angle,
    transform_points,
    viewpoint_to_rotation,
)


def random_rotations(rng, n):
    q = rng.normal(size=(n, 4))
    return matrix_from_quat_xyzw(q / np.linalg.norm(q, axis=1, keepdims=True))


def test_invert_and_compose():
    rng = np.random.default_rng(1)
    T_a_b = make_transform(random_rotations(rng, 1)[0], rng.normal(size=3))
    p_b = rng.normal(size=(10, 3))
    p_a = transform_points(T_a_b, p_b)
    np.testing.assert_allclose(transform_points(invert(T_a_b), p_a), p_b, atol=1e-12)
    np.testing.assert_allclose(invert(T_a_b) @ T_a_b, np.eye(4), atol=1e-12)


def test_quaternion_round_trip_and_order():
    q = quat_xyzw_from_matrix(rot_z(np.pi / 2))
    np.testing.assert_allclose(q, [0, 0, np.sqrt(0.5), np.sqrt(0.5)], atol=1e-12)  # scalar last
    rng = np.random.default_rng(2)
    R = random_rotations(rng, 5)
    np.testing.assert_allclose(matrix_from_quat_xyzw(quat_xyzw_from_matrix(R)), R, atol=1e-12)


def test_rotation_angle():
    assert rotation_angle(np.eye(3), rot_x(0.3)) == pytest.approx(0.3)
    assert rotation_angle(rot_z(0.1), rot_z(-0.2)) == pytest.approx(0.3)


def test_views_follow_the_fibonacci_formula():
    v = generate_views(300)
    assert v.shape == (300, 3)
    np.testing.assert_allclose(np.linalg.norm(v, axis=1), 1.0, atol=1e-12)
    phi = (np.sqrt(5) - 1) / 2
    for i in (0, 1, 150, 299):
        z = (2 * i + 1) / 300 - 1
        rho, a = np.sqrt(1 - z * z), 2 * np.pi * i * phi
        expected = [rho * np.cos(a), rho * np.sin(a), z]
        np.testing.assert_allclose(v[i], expected, atol=1e-12)
    # Roughly uniform: no direction far from some view.
    dirs = random_rotations(np.random.default_rng(0), 200)[:, :, 0]
    assert np.max(np.min(np.arccos(np.clip(dirs @ v.T, -1, 1)), axis=1)) < np.deg2rad(12)


def test_viewpoint_to_rotation_convention():
    # Approach along +x of the camera: x = a, y = normalize(-a_y, a_x, 0) = (0, 1, 0), z = (0, 0, 1).
    R = viewpoint_to_rotation([[2.0, 0.0, 0.0]], [0.0])[0]
    np.testing.assert_allclose(R, np.eye(3), atol=1e-12)
    # The in-plane angle rotates about the approach axis: R = R0 @ Rx(theta).
    R = viewpoint_to_rotation([[1.0, 0.0, 0.0]], [np.pi / 2])[0]
    np.testing.assert_allclose(R, rot_x(np.pi / 2), atol=1e-12)
    # Approach straight down the z axis: y is undefined by the formula -> (0, 1, 0).
    R = viewpoint_to_rotation([[0.0, 0.0, -1.0]], [0.0])[0]
    np.testing.assert_allclose(R[:, 0], [0, 0, -1], atol=1e-12)
    np.testing.assert_allclose(R[:, 1], [0, 1, 0], atol=1e-12)
    rng = np.random.default_rng(3)
    a = rng.normal(size=(50, 3))
    Rs = viewpoint_to_rotation(a, rng.uniform(0, np.pi, 50))
    np.testing.assert_allclose(Rs[:, :, 0], a / np.linalg.norm(a, axis=1, keepdims=True), atol=1e-12)
    np.testing.assert_allclose(np.einsum("nji,njk->nik", Rs, Rs), np.broadcast_to(np.eye(3), (50, 3, 3)), atol=1e-12)
    np.testing.assert_allclose(np.linalg.det(Rs), 1.0, atol=1e-12)
