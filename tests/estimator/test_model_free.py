"""The model-free antipodal estimator on rendered views of a known scene."""

from __future__ import annotations

import numpy as np
import pytest

from estimator.analysis import analyze
from estimator.geometry import PinholeCamera, invert, look_at, make_transform, transform_points
from estimator.gripper import load_gripper
from estimator.model_free import ModelFreeConfig, ModelFreeEstimator
from sim.objects import ObjectLibrary
from sim.world import World

GRIPPER = load_gripper("configs/gripper/ag95.yaml")


@pytest.fixture(scope="module")
def scene():
    """A 5 cm cube and a 4x6x8 cm box on the table, seen from above (ref) and from the side (aux)."""
    world = World(ObjectLibrary())
    world.add_object(102, make_transform(np.eye(3), [0.05, 0.0, 0.0255]))
    world.add_object(100, make_transform(np.eye(3), [-0.07, 0.02, 0.0405]))
    camera = PinholeCamera.d435_640x480()
    T_ref = look_at([0.0, 0.0, 0.6], [0.0, 0.0, 0.0], up=(1.0, 0.0, 0.0))
    T_aux = look_at([0.15, -0.25, 0.28], [0.0, 0.0, 0.0], up=(0.0, 0.0, 1.0))

    def cloud(T):
        render = world.render(T, camera)
        p = render.points_camera().reshape(-1, 3)
        return p[render.depth_m.reshape(-1) > 0]

    return world, T_ref, cloud(T_ref), cloud(T_aux), invert(T_ref) @ T_aux


def test_best_grasps_hold_in_the_true_world(scene):
    world, T_ref, ref, aux, T_ref_aux = scene
    grasps = ModelFreeEstimator(GRIPPER).predict(ref, aux, T_ref_aux)
    assert len(grasps) >= 5
    assert np.all(np.diff(grasps.score) <= 0)
    assert np.all(grasps.width <= GRIPPER.max_width_m)
    top = grasps[np.arange(5)].transformed(T_ref)  # into the table frame
    result = analyze(world.analysis_scene(), top.rotation, top.translation, top.width, top.depth, GRIPPER)
    assert np.all(result.object_id >= 0)  # every one takes an object
    good = ~result.collision & (result.mu > 0) & (result.mu <= 0.5)
    assert good.sum() >= 4, (result.collision, result.mu)
    # Approaches come from above the table (within 30 deg of straight down by default).
    assert np.all(top.approach[:, 2] < -np.cos(np.deg2rad(31)))


def test_it_is_deterministic_and_single_view_works(scene):
    _, _, ref, aux, T_ref_aux = scene
    est = ModelFreeEstimator(GRIPPER, ModelFreeConfig(seed=3))
    a, b = est.predict(ref, aux, T_ref_aux), est.predict(ref, aux, T_ref_aux)
    np.testing.assert_array_equal(a.to_array(), b.to_array())
    assert len(est.predict(ref)) > 0


def test_no_objects_or_bad_input(scene):
    world, T_ref, ref, aux, T_ref_aux = scene
    est = ModelFreeEstimator(GRIPPER)
    table_only = ref[transform_points(T_ref, ref)[:, 2] < 0.003]
    assert len(est.predict(table_only)) == 0
    assert len(est.predict(np.zeros((0, 3)))) == 0
    with pytest.raises(ValueError, match="T_ref_aux"):
        est.predict(ref, aux)


def _contact_pairs_one_seed_at_a_time(est, points, normals, candidates, up, tree, rng):
    """The contact search written plainly (each seed's whole max-width ball): the oracle."""
    cfg = est.config
    max_w = GRIPPER.max_width_m - cfg.width_margin_m
    seeds = rng.choice(candidates, size=min(cfg.num_contacts, len(candidates)), replace=False)
    is_candidate = np.zeros(len(points), dtype=bool)
    is_candidate[candidates] = True
    out = []
    for i in seeds:
        near = np.asarray(tree.query_ball_point(points[i], max_w))
        near = near[is_candidate[near]]
        d, u = points[near] - points[i], -normals[i]
        s = d @ u
        ok = ((s > cfg.min_width_m) & (np.linalg.norm(d - s[:, None] * u, axis=1) < cfg.line_radius_m)
              & (normals[near] @ u > np.cos(np.deg2rad(cfg.max_normal_angle_deg))))
        if ok.any():
            j = near[ok][np.argmin(s[ok])]
            out.append((points[i], points[j], True))
            continue
        if abs(normals[i] @ up) > np.sin(np.deg2rad(cfg.max_side_tilt_deg)):
            continue
        u = u - (u @ up) * up
        u /= np.linalg.norm(u)
        s, v, lateral = d @ u, d @ up, d @ np.cross(u, up)
        band = (np.abs(lateral) < cfg.line_radius_m) & (s > 0) & (v > -cfg.line_radius_m) & (v < max_w)
        along = np.sort(s[band])
        if len(along) < 3 or along[0] > cfg.max_gap_m:
            continue
        gaps = np.flatnonzero(np.diff(along) > cfg.max_gap_m)
        extent = along[gaps[0]] if len(gaps) else along[-1]
        if cfg.min_width_m < extent < max_w:
            out.append((points[i], points[i] + extent * u, False))
    return [np.asarray(col) for col in zip(*out)]


def test_contact_search_finds_what_a_per_seed_search_finds(scene):
    from scipy.spatial import cKDTree

    _, _, ref, aux, T_ref_aux = scene
    est = ModelFreeEstimator(GRIPPER)
    views = [(ref, np.zeros(3)), (transform_points(T_ref_aux, aux), T_ref_aux[:3, 3])]
    points, normals, table, up, _ = est._fuse(views)
    candidates, tree = np.flatnonzero(~table), cKDTree(points)
    p0, _, p1, _, observed = est._contact_pairs(points, normals, candidates, up, tree, np.random.default_rng(0))
    q0, q1, q_observed = _contact_pairs_one_seed_at_a_time(est, points, normals, candidates, up, tree,
                                                           np.random.default_rng(0))
    assert observed.sum() > 10 and (~observed).sum() > 10  # both kinds of pair occur here
    np.testing.assert_array_equal(observed, q_observed)
    np.testing.assert_allclose(p0, q0, atol=1e-12)
    np.testing.assert_allclose(p1, q1, atol=1e-12)
