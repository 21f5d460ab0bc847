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


def _plain_run(along, max_gap):
    """How far sorted values (>= 0) run from 0 before the first gap wider than ``max_gap``; inf when
    there are none or the first is already beyond it."""
    if len(along) == 0 or along[0] > max_gap:
        return np.inf
    gaps = np.flatnonzero(np.diff(along) > max_gap)
    return along[gaps[0]] if len(gaps) else along[-1]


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
        if len(along) < 3:
            continue
        extent = _plain_run(along, cfg.max_gap_m)
        if cfg.min_width_m < extent < max_w:
            out.append((points[i], points[i] + extent * u, False))
    return [np.asarray(col) for col in zip(*out)]


def _strip_pairs_one_seed_at_a_time(est, points, normals, seeds, up, tree, is_candidate):
    """The strip search written plainly: [(edge, other edge)] per top seed that is on a strip."""
    cfg = est.config
    max_w = GRIPPER.max_width_m - cfg.width_margin_m
    out = []
    top = [i for i in seeds if normals[i] @ up >= np.cos(np.deg2rad(cfg.max_strip_tilt_deg))]
    for i in top[: cfg.strip_seeds]:
        near = np.asarray(tree.query_ball_point(points[i], cfg.strip_radius_m))
        d = points[near[is_candidate[near]]] - points[i]
        h = d - np.outer(d @ up, up)
        e = np.linalg.eigh(h.T @ h)[1][:, 1]  # the 3 x 3 spread: up (~0), then the narrow direction

        def ends(direction, d=d):
            band = (np.abs(d @ np.cross(up, direction)) < cfg.line_radius_m) & (np.abs(d @ up) < cfg.max_gap_m)
            s = d[band] @ direction
            # the seed (0) starts both runs
            return [_plain_run(np.sort(s[s >= 0]), cfg.max_gap_m), _plain_run(np.sort(-s[s <= 0]), cfg.max_gap_m)]

        plus, minus = ends(e)
        if (max(plus, minus) < cfg.strip_radius_m - cfg.max_gap_m
                and cfg.min_strip_width_m < plus + minus < max_w
                and min(ends(np.cross(up, e))) >= cfg.min_strip_run_m):
            out.append((points[i] - minus * e, points[i] + plus * e))
    return out


def test_contact_search_finds_what_a_per_seed_search_finds(scene):
    from scipy.spatial import cKDTree

    _, _, ref, aux, T_ref_aux = scene
    est = ModelFreeEstimator(GRIPPER)
    views = [(ref, np.zeros(3)), (transform_points(T_ref_aux, aux), T_ref_aux[:3, 3])]
    points, normals, table, up, _ = est._fuse(views)
    candidates, tree = np.flatnonzero(~table), cKDTree(points)
    p0, _, p1, _, observed, strip = est._contact_pairs(points, normals, candidates, up,
                                                       np.random.default_rng(0))
    q0, q1, q_observed = _contact_pairs_one_seed_at_a_time(est, points, normals, candidates, up, tree,
                                                           np.random.default_rng(0))
    assert observed.sum() > 10 and (~observed & ~strip).sum() > 10  # both kinds of pair occur here
    np.testing.assert_array_equal(observed[~strip], q_observed)
    np.testing.assert_allclose(p0[~strip], q0, atol=1e-12)
    np.testing.assert_allclose(p1[~strip], q1, atol=1e-12)
    # The strip pairs: the same edges, the pair's order aside (a narrow axis has no sign).
    seeds = np.random.default_rng(0).choice(candidates, size=min(est.config.num_contacts, len(candidates)),
                                            replace=False)
    is_candidate = np.zeros(len(points), dtype=bool)
    is_candidate[candidates] = True
    plain = _strip_pairs_one_seed_at_a_time(est, points, normals, seeds, up, tree, is_candidate)
    assert strip.sum() > 5 and len(plain) == strip.sum()  # the 4 cm wide box top is a strip
    for (a, b), c, d in zip(plain, p0[strip], p1[strip]):
        if np.linalg.norm(a - c) > np.linalg.norm(a - d):
            c, d = d, c
        np.testing.assert_allclose([c, d], [a, b], atol=1e-9)


def _bar_cloud(T_table_camera, width_m=0.016, height_m=0.016, length_m=0.15, spacing_m=0.0015):
    """What a camera straight above sees of a bar lying along table x (its top face and the
    table around it), in the camera frame."""
    g = np.arange(-0.12, 0.12, spacing_m)
    x, y = np.meshgrid(g, g, indexing="ij")
    on_bar = (np.abs(x) < length_m / 2) & (np.abs(y) < width_m / 2)
    p = np.stack([x.ravel(), y.ravel(), np.where(on_bar, height_m, 0.0).ravel()], axis=1)
    return transform_points(invert(T_table_camera), p)


def test_a_thin_bar_seen_from_above_is_closed_across_its_top():
    import trimesh

    from estimator.analysis import AnalysisScene

    T_ref = look_at([0.0, 0.0, 0.5], [0.0, 0.0, 0.0], up=(1.0, 0.0, 0.0))
    grasps = ModelFreeEstimator(GRIPPER).predict(_bar_cloud(T_ref))
    assert len(grasps) >= 3  # along the bar, after NMS
    top = grasps.transformed(T_ref)
    # No side of the bar is seen: every grasp is a strip pair just below its top, straight across it
    # (none on its corners, where one finger would miss it).
    assert np.all(np.isin(top.depth, ModelFreeConfig().strip_depths_m))
    assert np.all(np.abs(top.rotation[:, 1, 1]) > np.cos(np.deg2rad(5)))  # closing along table y
    np.testing.assert_allclose(top.width, 0.016 + ModelFreeConfig().width_margin_m, atol=0.004)
    assert np.all(np.abs(top.translation[:, 1]) < 0.002) and np.all(np.abs(top.translation[:, 0]) < 0.07)
    bar = AnalysisScene([trimesh.creation.box((0.15, 0.016, 0.016))], [7],
                        make_transform(np.eye(3), [0.0, 0.0, 0.008])[None])
    result = analyze(bar, top.rotation, top.translation, top.width, top.depth, GRIPPER)
    assert np.all(~result.collision & (result.object_id == 7) & (result.mu > 0) & (result.mu <= 0.5)), result.mu
