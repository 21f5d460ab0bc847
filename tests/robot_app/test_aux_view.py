"""The per-cycle aux-view choice: what the reference view could not see, and who would see it."""

from __future__ import annotations

import numpy as np
import pytest

from estimator.cell import Box
from estimator.geometry import PinholeCamera, look_at
from robot_app.aux_view import FREE, OCCLUDED, SURFACE, occluded_seen, reference_occupancy
from sim.objects import ObjectLibrary
from sim.world import World

CAMERA = PinholeCamera.d435_640x480()
T_REF = look_at([0.0, 0.0, 0.6], [0.0, 0.0, 0.0], up=(1.0, 0.0, 0.0))
BOX = Box.of([-0.15, -0.15, 0.0], [0.15, 0.15, 0.2])


def test_cubes_in_front_of_at_and_behind_a_measured_plane():
    depth = np.full((CAMERA.height, CAMERA.width), 0.5)  # a plane 0.1 m above the table
    depth[:, : CAMERA.width // 8] = 0.0  # a strip without depth
    centres, state, shape = reference_occupancy(depth, CAMERA.K, T_REF, BOX, 0.02)
    assert len(centres) == np.prod(shape) == 15 * 15 * 10
    height = centres[:, 2]
    # camera x is base -y here (image up = base +x): the pixel column of each centre
    column = np.floor(CAMERA.K[0, 0] * -centres[:, 1] / (0.6 - height) + CAMERA.K[0, 2])
    measured = column >= CAMERA.width // 8
    assert np.all(state[measured & (height > 0.1 + 0.02)] == FREE)
    assert np.all(state[measured & (np.abs(height - 0.1) < 0.02)] == SURFACE)
    assert np.all(state[measured & (height < 0.1 - 0.02)] == OCCLUDED)
    assert np.all(state[~measured] == OCCLUDED)
    assert {FREE, SURFACE, OCCLUDED} == set(state[measured].tolist())


@pytest.fixture(scope="module")
def tall_object_depth():
    """The 25 cm bleach bottle upright, 10 cm off the centre in +x, seen from 0.6 m above the centre."""
    library = ObjectLibrary()
    poses = library.get(18).stable_poses
    T = poses[int(np.argmax(poses[:, 2, 2]))].copy()
    T[:2, 3] += [0.1, 0.0]
    world = World(library)
    world.add_object(18, T)
    return world.render(T_REF, CAMERA).depth_m


def test_the_camera_beyond_the_object_sees_its_shadow_and_the_one_before_it_does_not(tall_object_depth):
    # Perspective: the top-down view cannot see the table beyond the bottle's far (+x) side.
    beyond = look_at([0.35, 0.0, 0.2], [0.0, 0.0, 0.0])
    before = look_at([-0.35, 0.0, 0.2], [0.0, 0.0, 0.0])
    above = look_at([0.0, 0.01, 0.6], [0.0, 0.0, 0.0], up=(1.0, 0.0, 0.0))
    tall = Box.of(BOX.lo, [0.15, 0.15, 0.3])
    seen = occluded_seen(tall_object_depth, CAMERA.K, T_REF, tall, [beyond, before, above])
    assert seen[0] > 1.5 * seen[1] and seen[1] > 0
    assert seen[2] < seen[1]  # the reference pose itself sees into nothing but the bottle's top layer


def test_an_empty_table_leaves_nothing_to_see():
    depth = np.full((CAMERA.height, CAMERA.width), 0.6)
    seen = occluded_seen(depth, CAMERA.K, T_REF, BOX, [look_at([0.3, 0.0, 0.3], [0.0, 0.0, 0.0])])
    assert seen.tolist() == [0]
