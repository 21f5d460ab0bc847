"""Dex-Net's contact search and force-closure verdict on an SDF (graspnetAPI's evaluation model)."""

import numpy as np
import pytest
import trimesh

from estimator.analysis import SdfContacts, sdf_close_fingers, sdf_force_closure_mu, sdf_min_friction
from estimator.sdf import SignedDistanceField, build_sdf, format_sdf, parse_sdf

RADIUS = 0.03
FRICTIONS = (0.2, 0.4, 0.6, 0.8, 1.0, 1.2)


@pytest.fixture(scope="module")
def sphere_sdf() -> SignedDistanceField:
    # through SDFGen's text, as the evaluator reads it
    return parse_sdf(format_sdf(build_sdf(trimesh.creation.icosphere(subdivisions=4, radius=RADIUS))))


def _axes(n: int, seed: int) -> np.ndarray:
    a = np.random.default_rng(seed).normal(size=(n, 3))
    return a / np.linalg.norm(a, axis=1, keepdims=True)


def test_jaws_through_the_centre_touch_the_sphere_with_radial_normals(sphere_sdf):
    axis = _axes(20, 0)
    c = sdf_close_fingers(sphere_sdf, np.zeros((20, 3)), axis, 0.08)
    assert c.found.all()
    np.testing.assert_allclose(np.linalg.norm(c.points, axis=-1), RADIUS, atol=0.5e-3)
    # finger 0 closes along +axis from -0.04 axis: it touches at -r axis, finger 1 at +r axis
    np.testing.assert_allclose(c.points[:, 0], -RADIUS * axis, atol=0.5e-3)
    np.testing.assert_allclose(c.points[:, 1], RADIUS * axis, atol=0.5e-3)
    # Dex-Net's tangent plane is fitted to the few on-surface points of a 27-point stencil of radius
    # 1.5 cells: a coarse normal (graspnetAPI's, up to ~12 deg off the sphere's radial one here)
    radial = c.points / np.linalg.norm(c.points, axis=-1, keepdims=True)
    error = np.rad2deg(np.arccos(np.clip(np.einsum("nfi,nfi->nf", c.normals, radial), -1, 1)))
    assert error.max() < 15.0 and np.median(error) < 8.0
    assert np.isin(sdf_force_closure_mu(c, FRICTIONS), (0.2, 0.4)).all()  # atan(0.4) = 21.8 deg


def test_a_chord_far_off_the_centre_has_no_closure(sphere_sdf):
    # a chord at distance r sin(70 deg) meets the normals at 70 deg, beyond atan(1.2) = 50.2 deg
    axis = _axes(12, 1)
    side = np.cross(axis, _axes(12, 2))
    side /= np.linalg.norm(side, axis=1, keepdims=True)
    c = sdf_close_fingers(sphere_sdf, RADIUS * np.sin(np.deg2rad(70.0)) * side, axis, 0.08)
    assert c.found.all()
    assert (sdf_force_closure_mu(c, FRICTIONS) == -1.0).all()


def test_a_jaw_that_misses_finds_no_contact(sphere_sdf):
    c = sdf_close_fingers(sphere_sdf, np.array([[0.0, 0.0, 0.05]]), np.array([[1.0, 0.0, 0.0]]), 0.08)
    assert not c.found.any() and np.isnan(c.points).all()
    assert sdf_force_closure_mu(c, FRICTIONS)[0] == -1.0


def test_min_friction_closes_from_the_fingertips_along_the_y_axis(sphere_sdf):
    # gripper x (approach) = +z, y (closing) = +x, z = +y: the fingertips at t + depth (+z)
    R = np.array([np.column_stack([[0.0, 0.0, 1.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])])
    on_centre = sdf_min_friction(sphere_sdf, R, np.array([[0.0, 0.0, -0.02]]), 0.08, 0.02, FRICTIONS)
    above = sdf_min_friction(sphere_sdf, R, np.array([[0.0, 0.0, 0.02]]), 0.08, 0.02, FRICTIONS)
    assert on_centre[0] == 0.2 and above[0] == -1.0  # the second reaches z = 0.04, past the sphere


def test_flat_crossings_are_refused_unless_accepted():
    # a field exactly linear along x (a flat face at x = 20.3 cells): Dex-Net's parabola is flat
    res = 0.001
    i = np.arange(40, dtype=np.float64)
    data = np.broadcast_to(((i - 20.3) * res)[:, None, None], (40, 40, 40)).copy()
    sdf = SignedDistanceField(data, np.zeros(3), res)
    centre = np.array([[0.0325, 0.02, 0.02]])  # the jaw from x = 0.0125 m = 12.5 cells marches +x
    refused = sdf_close_fingers(sdf, centre, np.array([[1.0, 0.0, 0.0]]), 0.04)
    accepted = sdf_close_fingers(sdf, centre, np.array([[1.0, 0.0, 0.0]]), 0.04, accept_flat_crossings=True)
    assert not refused.found[0, 0]
    assert accepted.found[0, 0]
    assert accepted.points[0, 0, 0] == pytest.approx(0.0203, abs=1e-6)
    np.testing.assert_allclose(np.abs(accepted.normals[0, 0]), [1.0, 0.0, 0.0], atol=1e-6)


def _contacts(n0, n1, p0=(-0.02, 0, 0), p1=(0.02, 0, 0), found=(True, True)):
    return SdfContacts(np.array([[p0, p1]], dtype=float), np.array([[n0, n1]], dtype=float), np.array([found]))


def test_force_closure_uses_unsigned_normals_and_needs_two_distinct_contacts():
    tilt = np.deg2rad(30.0)  # 30 deg between normal and contact line: atan(0.6) = 31 deg holds, atan(0.4) not
    n = (-np.cos(tilt), np.sin(tilt), 0.0)
    assert sdf_force_closure_mu(_contacts(n, (1, 0, 0)), FRICTIONS)[0] == 0.6
    flipped = tuple(-v for v in n)  # Dex-Net's test takes |n . d|: the orientation does not matter
    assert sdf_force_closure_mu(_contacts(flipped, (1, 0, 0)), FRICTIONS)[0] == 0.6
    assert sdf_force_closure_mu(_contacts((0, 1, 0), (1, 0, 0)), FRICTIONS)[0] == -1.0  # 90 deg
    assert sdf_force_closure_mu(_contacts((-1, 0, 0), (1, 0, 0), p1=(-0.02, 0, 0)), FRICTIONS)[0] == -1.0
    assert sdf_force_closure_mu(_contacts((-1, 0, 0), (1, 0, 0), found=(True, False)), FRICTIONS)[0] == -1.0
