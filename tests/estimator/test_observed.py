"""Grasp tests on observed clouds: oriented normals and the fingertip contacts' friction."""

from __future__ import annotations

import numpy as np
import pytest

from estimator.geometry import make_transform
from estimator.grasp import GraspSet
from estimator.observed import ObservedSurface, observed_contact_mu, oriented_normals


def _face(x: float, rng: np.random.Generator, n: int = 400) -> np.ndarray:
    """Points of the side face x = const of a 4 cm wide block, y in +-2 cm, z in 0..4 cm."""
    return np.column_stack([np.full(n, x), rng.uniform(-0.02, 0.02, n), rng.uniform(0.0, 0.04, n)])


def _top(rng: np.random.Generator, n: int = 400) -> np.ndarray:
    return np.column_stack([rng.uniform(-0.02, 0.02, n), rng.uniform(-0.02, 0.02, n), np.full(n, 0.04)])


def _down_grasp(width: float = 0.07) -> GraspSet:
    """Straight down onto the block's top centre, closing along x (its 4 cm side), fingertips 2 cm deep."""
    R = np.column_stack([[0.0, 0.0, -1.0], [1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])  # x approach, y closing
    return GraspSet.create(score=[1.0], width=[width], rotation=R[None], translation=[[0.0, 0.0, 0.04]], depth=0.02)


def test_normals_point_toward_the_camera_that_saw_the_points():
    rng = np.random.default_rng(0)
    face = _face(0.02, rng)
    for eye, sign in (([1.0, 0.0, 0.02], 1.0), ([-1.0, 0.0, 0.02], -1.0)):
        n = oriented_normals(face, np.broadcast_to(np.array(eye), face.shape), 16)
        np.testing.assert_allclose(n[:, 0], sign, atol=1e-6)


def test_normals_of_some_points_are_those_of_the_whole_cloud():
    rng = np.random.default_rng(4)
    table = np.column_stack([rng.uniform(-0.1, 0.1, (3000, 2)), rng.normal(0.0, 2e-4, 3000)])
    cloud = np.concatenate([table, _face(0.02, rng), _top(rng)])
    eye = np.broadcast_to(np.array([0.3, 0.0, 0.5]), cloud.shape)
    wanted = cloud[:, 2] > 0.003  # the block, not the table it stands on
    some = oriented_normals(cloud, eye, 16, where=wanted)
    np.testing.assert_array_equal(some[wanted], oriented_normals(cloud, eye, 16)[wanted])
    assert np.isnan(some[~wanted]).all()
    assert np.isnan(oriented_normals(cloud, eye, 16, where=np.zeros(len(cloud), dtype=bool))).all()
    np.testing.assert_array_equal(oriented_normals(cloud, eye, 16, where=np.ones(len(cloud), dtype=bool)),
                                  oriented_normals(cloud, eye, 16))


def test_opposing_observed_faces_need_the_least_friction():
    rng = np.random.default_rng(1)
    # two cameras, one on each side, see the two side faces; a third sees the top
    views = [(_face(0.02, rng), np.array([0.5, 0.0, 0.3])), (_face(-0.02, rng), np.array([-0.5, 0.0, 0.3])),
             (_top(rng), np.array([0.0, 0.0, 0.5]))]
    assert observed_contact_mu(ObservedSurface.from_views(views), _down_grasp())[0] == pytest.approx(0.1)
    # one side seen: the other finger meets nothing observed
    one_side = ObservedSurface.from_views(views[0:1] + views[2:])
    assert observed_contact_mu(one_side, _down_grasp())[0] == -1.0
    # the top alone: contacts at the slab's edges face up, no force closure
    assert observed_contact_mu(ObservedSurface.from_views(views[2:]), _down_grasp())[0] == -1.0
    # an opening narrower than the block puts both contacts inside it: points between the fingers only
    # come from the top, whose normals give no closure
    assert observed_contact_mu(ObservedSurface.from_views(views), _down_grasp(width=0.03))[0] == -1.0
    assert len(observed_contact_mu(ObservedSurface.from_views([]), _down_grasp())) == 1


def test_a_surface_cropped_around_the_grasps_gives_them_the_same_contacts():
    rng = np.random.default_rng(2)
    far = _face(0.02, rng) + [0.4, 0.0, 0.0]  # another block 40 cm away
    views = [(np.concatenate([_face(0.02, rng), far]), np.array([0.5, 0.0, 0.3])),
             (_face(-0.02, rng), np.array([-0.5, 0.0, 0.3])), (_top(rng), np.array([0.0, 0.0, 0.5]))]
    shifted = _down_grasp().transformed(make_transform(np.eye(3), [0.01, 0.0, 0.0]))
    grasps = GraspSet.concatenate([_down_grasp(), _down_grasp(width=0.03), shifted])
    full, cropped = ObservedSurface.from_views(views), ObservedSurface.from_views(views, around=grasps)
    assert len(cropped.points) < len(full.points) and np.all(cropped.points[:, 0] < 0.3)  # the far block is gone
    np.testing.assert_array_equal(observed_contact_mu(cropped, grasps), observed_contact_mu(full, grasps))
    assert len(ObservedSurface.from_views(views, around=GraspSet.empty()).points) == 0
