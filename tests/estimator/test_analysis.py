"""Grasp analysis on analytic shapes: friction labels, contacts, collision, emptiness, object ids."""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import numpy as np
import pytest
import trimesh

from estimator import boxes as boxes_module
from estimator.analysis import (
    AnalysisConfig,
    AnalysisScene,
    analyze,
    graspnet_collision,
    min_friction,
    table_grid_points,
)
from estimator.boxes import BOX_INNER, BOX_LEFT, BOX_PALM, BOX_RIGHT, any_point_in_boxes, gripper_boxes, points_in_boxes
from estimator.gripper import load_gripper

CONFIGS = Path(__file__).resolve().parents[2] / "configs" / "gripper"
GN = load_gripper(CONFIGS / "graspnet_eval.yaml")  # opens 0.1, fingers x in (-0.02, depth)
AG95 = load_gripper(CONFIGS / "ag95.yaml")  # opens 0.095, 45 mm fingers, 30 mm palm, 50 mm corridor


def frame(approach, closing) -> np.ndarray:
    """Grasp rotation (3, 3) with columns approach, closing, approach x closing."""
    a = np.asarray(approach, dtype=float)
    y = np.asarray(closing, dtype=float)
    return np.stack([a, y, np.cross(a, y)], axis=1)


TOP_DOWN_X = frame((0, 0, -1), (1, 0, 0))  # approach from above, close along world x


def wedge(half_base: float, height: float, length: float = 0.04) -> trimesh.Trimesh:
    """Triangular prism along y: cross-section (-b, 0), (b, 0), (0, h) in x-z; faces tilt atan2(b, h)."""
    tri = np.array([[-half_base, 0.0], [half_base, 0.0], [0.0, height]])
    verts = np.array([[x, y, z] for y in (-length / 2, length / 2) for x, z in tri])
    faces = np.array([[0, 2, 1], [3, 4, 5], [0, 1, 4], [0, 4, 3], [1, 2, 5], [1, 5, 4], [2, 0, 3], [2, 3, 5]])
    mesh = trimesh.Trimesh(verts, faces)
    trimesh.repair.fix_normals(mesh)
    assert mesh.is_watertight and mesh.volume > 0
    return mesh


@pytest.fixture(scope="module")
def box_scene() -> AnalysisScene:
    """Box 0.04 x 0.06 x 0.08 m centred at the origin, object id 5, no table."""
    return AnalysisScene.single(trimesh.creation.box(extents=(0.04, 0.06, 0.08)), object_id=5)


def test_box_across_parallel_faces_needs_smallest_mu(box_scene):
    a = analyze(box_scene, TOP_DOWN_X[None], [[0.0, 0.0, 0.04]], 0.08, 0.02, GN)
    assert a.mu.tolist() == [0.1]
    assert a.mu_required[0] == pytest.approx(0.0, abs=1e-6)
    assert not a.collision[0] and not a.empty[0] and a.width_fits[0]
    assert a.object_id.tolist() == [5]
    # finger 0 starts at -y (world -x) and stops on the x = -0.02 face, finger 1 on x = +0.02
    assert a.contacts[0, :, 0] == pytest.approx([-0.02, 0.02], abs=1e-6)
    assert a.normals[0, 0] == pytest.approx([-1, 0, 0], abs=1e-6)
    assert a.normals[0, 1] == pytest.approx([1, 0, 0], abs=1e-6)
    assert a.contact_width[0] == pytest.approx(0.04, abs=1e-6)
    assert min_friction(box_scene, TOP_DOWN_X[None], [[0.0, 0.0, 0.04]], 0.08, 0.02, GN).tolist() == [0.1]


@pytest.mark.parametrize(("half_base", "height", "expected_mu"), [
    (0.03, 0.03, 1.0),                          # 45 deg: tan = 1.0 exactly
    (0.03, 0.03 / math.tan(math.radians(30)), 0.6),   # 30 deg: tan = 0.577 -> next grid value 0.6
    (0.03, 0.03 / math.tan(math.radians(10)), 0.2),   # 10 deg: tan = 0.176 -> 0.2
    (0.03, 0.03 / math.tan(math.radians(55)), -1.0),  # 55 deg: tan = 1.43 > 1.2 -> no closure
])
@pytest.mark.parametrize("rays_x", [1, 3])
def test_wedge_faces_need_tan_of_their_tilt(half_base, height, expected_mu, rays_x):
    scene = AnalysisScene.single(wedge(half_base, height))
    depth = 0.3 * height  # the fingertip line crosses both slanted faces below the apex
    cfg = AnalysisConfig(finger_rays_x=rays_x)
    a = analyze(scene, TOP_DOWN_X[None], [[0.0, 0.0, height]], 0.09, depth, GN, cfg)
    assert a.mu.tolist() == [expected_mu]
    tilt = math.atan2(half_base, height)
    assert a.mu_required[0] == pytest.approx(math.tan(tilt), rel=1e-4)
    assert a.object_id.tolist() == [0]  # both fingers touch it even when friction is insufficient


def test_fingers_below_the_table_collide():
    box = trimesh.creation.box(extents=(0.04, 0.06, 0.08))
    on_table = np.eye(4)
    on_table[2, 3] = 0.04  # resting on z = 0
    scene = AnalysisScene([box], [1], on_table[None], table_z_m=0.0)
    t = [[0.0, 0.0, 0.08], [0.0, 0.0, 0.01]]  # fingertips at z = 0.06 and at z = -0.01
    a = analyze(scene, np.stack([TOP_DOWN_X] * 2), t, 0.08, 0.02, GN)
    assert a.collision.tolist() == [False, True]
    assert a.mu.tolist() == [0.1, 0.1]  # friction does not look at collisions
    assert a.good().tolist() == [True, False]


def test_wider_than_the_opening_fails(box_scene):
    a = analyze(box_scene, TOP_DOWN_X[None], [[0.0, 0.0, 0.04]], GN.max_width_m + 0.01, 0.02, GN)
    assert not a.width_fits[0]
    assert a.mu.tolist() == [-1.0] and not a.good()[0]
    assert min_friction(box_scene, TOP_DOWN_X[None], [[0.0, 0.0, 0.04]], 0.11, 0.02, GN).tolist() == [-1.0]


def test_empty_grasp_is_detected(box_scene):
    a = analyze(box_scene, TOP_DOWN_X[None], [[0.2, 0.0, 0.04]], 0.08, 0.02, GN)
    assert a.empty.tolist() == [True]
    assert a.mu.tolist() == [-1.0] and a.object_id.tolist() == [-1]
    assert np.isnan(a.contacts).all() and not a.collision[0]


def test_object_id_in_a_two_object_scene():
    box = trimesh.creation.box(extents=(0.04, 0.06, 0.08))
    poses = np.stack([np.eye(4)] * 2)
    poses[:, 2, 3] = 0.04
    poses[0, 0, 3], poses[1, 0, 3] = -0.1, 0.1
    scene = AnalysisScene([box, box], [7, 42], poses, table_z_m=0.0)
    t = [[-0.1, 0.0, 0.08], [0.1, 0.0, 0.08], [0.0, 0.0, 0.08]]
    a = analyze(scene, np.stack([TOP_DOWN_X] * 3), t, 0.08, 0.02, GN)
    assert a.object_id.tolist() == [7, 42, -1]
    assert a.empty.tolist() == [False, False, True]
    # a 0.25 m grasp straddles both boxes: each finger touches a different object -> no object
    wide = dataclasses.replace(GN, max_width_m=0.3)
    b = analyze(scene, TOP_DOWN_X[None], [[0.0, 0.0, 0.08]], 0.25, 0.02, wide)
    assert b.object_id.tolist() == [-1] and b.mu.tolist() == [-1.0] and not b.empty[0]


def test_finger_starting_inside_the_object_collides(box_scene):
    # 0.03 m opening on a 0.04 m wide box: both fingers start inside it
    a = analyze(box_scene, TOP_DOWN_X[None], [[0.0, 0.0, 0.04]], 0.03, 0.02, GN)
    assert a.collision.tolist() == [True]
    assert a.mu.tolist() == [-1.0] and a.object_id.tolist() == [-1]


def test_palm_box_collides(box_scene):
    # AG-95: 45 mm fingers; a 50 mm depth puts the palm (finger base at d - 0.045) 5 mm into the box top
    a = analyze(box_scene, np.stack([TOP_DOWN_X] * 2), [[0.0, 0.0, 0.04]] * 2, 0.08, [0.02, 0.05], AG95)
    assert a.collision.tolist() == [False, True]


def test_approach_corridor_collides():
    # A 3 cm cube on the table and a plate floating at z in (0.10, 0.11): a top-down grasp of the cube
    # (tips at z = 0.01, finger bases 0.055, palm to 0.085) sweeps the plate only with its 50 mm corridor.
    cube, plate = trimesh.creation.box(extents=(0.03,) * 3), trimesh.creation.box(extents=(0.2, 0.2, 0.01))
    poses = np.stack([np.eye(4)] * 2)
    poses[0, 2, 3], poses[1, 2, 3] = 0.015, 0.105
    scene = AnalysisScene([cube, plate], [1, 2], poses, table_z_m=0.0)
    no_corridor = dataclasses.replace(AG95, approach_corridor_m=0.0)
    for gripper, expected in ((AG95, True), (no_corridor, False)):
        a = analyze(scene, TOP_DOWN_X[None], [[0.0, 0.0, 0.03]], 0.08, 0.02, gripper)
        assert a.collision.tolist() == [expected]
        assert a.object_id.tolist() == [1]


def test_gripper_boxes_match_graspnet_eval_model():
    b = gripper_boxes(GN, [0.08], [0.03])[0]
    # graspnetAPI: fingers x in (-depth_base, depth), |y| in (w/2, w/2 + fw), |z| < h/2; palm x in (-0.03, -0.02)
    np.testing.assert_allclose(b[BOX_LEFT], [[-0.02, -0.05, -0.01], [0.03, -0.04, 0.01]], atol=1e-12)
    np.testing.assert_allclose(b[BOX_RIGHT], [[-0.02, 0.04, -0.01], [0.03, 0.05, 0.01]], atol=1e-12)
    np.testing.assert_allclose(b[BOX_PALM], [[-0.03, -0.05, -0.01], [-0.02, 0.05, 0.01]], atol=1e-12)
    np.testing.assert_allclose(b[BOX_INNER], [[-0.02, -0.04, -0.01], [0.03, 0.04, 0.01]], atol=1e-12)


def test_points_in_boxes_matches_brute_force(monkeypatch):
    rng = np.random.default_rng(3)
    points = rng.uniform(-0.1, 0.1, (3000, 3))
    n = 200
    R = np.linalg.qr(rng.normal(size=(n, 3, 3)))[0]
    R *= np.sign(np.linalg.det(R))[:, None, None]
    t = rng.uniform(-0.05, 0.05, (n, 3))
    boxes = gripper_boxes(AG95, rng.uniform(0.02, 0.09, n), rng.uniform(0.0, 0.04, n))
    monkeypatch.setattr(boxes_module, "_MAX_CENTRES", 500)  # force many chunks
    counts = points_in_boxes(points, R, t, boxes)
    local = np.einsum("nji,nmj->nmi", R, points[None] - t[:, None])  # R^T (p - t)
    lo, hi = boxes[:, :, 0], boxes[:, :, 1]
    brute = np.all((local[:, None] > lo[:, :, None]) & (local[:, None] < hi[:, :, None]), axis=-1).sum(-1)
    assert counts.tolist() == brute.tolist()
    assert counts.sum() > 100  # the test exercised real hits
    few = points[:60]  # sparse enough that some grasps hit nothing
    hit = any_point_in_boxes(few, R, t, boxes)
    brute_few = np.all((local[:, None, :60] > lo[:, :, None]) & (local[:, None, :60] < hi[:, :, None]), axis=-1)
    assert hit.tolist() == brute_few.any(axis=(1, 2)).tolist()
    assert 10 < hit.sum() < n - 10
    # one box at a time, denser: cells whose nearest point lies outside the box (the ball-query path)
    some = local[:, :400]
    for b in range(boxes.shape[1]):
        inside = np.all((some > lo[:, b, None]) & (some < hi[:, b, None]), axis=-1)
        hit = any_point_in_boxes(points[:400], R, t, boxes[:, [b]])
        assert hit.tolist() == inside.any(axis=1).tolist()
        assert 0 < hit.sum() < n


def test_points_on_internal_cell_faces_count_once():
    # Grasp-frame points at x = 0 and z = 0 lie on the faces between the cells the boxes are split
    # into; each must still count exactly once, also after a rotation blurs them by round-off.
    local = np.array([[0.0, 0.045, 0.0], [0.01, -0.045, 0.0], [0.0, 0.0, 0.0], [-0.025, 0.0, 0.0]])
    boxes = gripper_boxes(GN, [0.08], [0.02])
    for R in (np.eye(3), TOP_DOWN_X, frame((0.6, 0.0, -0.8), (0.0, 1.0, 0.0))):
        t = np.array([0.1, -0.2, 0.3])
        world = local @ R.T + t
        counts = points_in_boxes(world, R[None], t[None], boxes)[0]
        assert counts[[BOX_LEFT, BOX_RIGHT, BOX_PALM, BOX_INNER]].tolist() == [1, 1, 1, 1]
        assert any_point_in_boxes(world[:1], R[None], t[None], boxes[:, [BOX_RIGHT]]).tolist() == [True]


def test_graspnet_collision_on_points():
    box = trimesh.creation.box(extents=(0.04, 0.06, 0.08))
    points, _ = trimesh.sample.sample_surface_even(box, 6000, seed=0)
    R = np.stack([TOP_DOWN_X] * 3)
    t = [[0.0, 0.0, 0.04], [0.025, 0.0, 0.04], [0.3, 0.0, 0.0]]
    collision, empty = graspnet_collision(points, R, t, 0.08, 0.02, GN)
    # centred: clear; shifted 25 mm: the left finger (x in (-0.025, -0.015)) cuts the box (x >= -0.02);
    # far away: nothing between the fingers -> empty
    assert collision.tolist() == [False, True, False]
    assert empty.tolist() == [False, False, True]


def test_table_grid_points_cover_the_graspnet_table():
    p = table_grid_points()
    assert p[:, 2].min() == pytest.approx(-0.05) and p[:, 2].max() == pytest.approx(0.0)
    assert p[:, 0].min() == pytest.approx(-0.5) and p[:, 1].max() == pytest.approx(0.5)


def test_bad_inputs_raise(box_scene):
    with pytest.raises(ValueError, match="R must be"):
        analyze(box_scene, np.eye(3), [[0, 0, 0]], 0.05, 0.02, GN)
    with pytest.raises(ValueError, match="t must be"):
        analyze(box_scene, TOP_DOWN_X[None], [0, 0, 0, 1], 0.05, 0.02, GN)
    with pytest.raises(ValueError, match="widths must be > 0"):
        analyze(box_scene, TOP_DOWN_X[None], [[0, 0, 0]], 0.0, 0.02, GN)
    with pytest.raises(ValueError, match="non-finite"):
        analyze(box_scene, TOP_DOWN_X[None], [[np.nan, 0, 0]], 0.05, 0.02, GN)
    with pytest.raises(ValueError, match="at least one object mesh"):
        AnalysisScene([], [])
