"""Self-supervised and supervised losses, and GSNet-style seed label assignment."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
import torch

from estimator.geometry import generate_views, make_transform, rot_z, viewpoint_to_rotation
from estimator.model.config import GraspGridConfig, LossConfig
from estimator.model.losses import (
    GraspLabels,
    GraspTargets,
    SeedLabels,
    ViewPairs,
    assign_seed_labels,
    compute_loss,
    consistency_loss,
    distinction_loss,
)
from estimator.model.network import NetworkOutput

V, A, D = 300, 12, 4


def _rows(*pairs):
    return torch.tensor([[0, i, j] for i, j in pairs], dtype=torch.long)


def test_consistency_is_zero_for_identical_features_and_grows_with_difference():
    f = torch.randn(1, 10, 8)
    assert float(consistency_loss(f, f.clone(), _rows((0, 0), (3, 3), (9, 9)))) == pytest.approx(0.0, abs=1e-12)
    ref = torch.zeros(1, 2, 2)
    aux = torch.zeros(1, 2, 2)
    ref[0, 0] = torch.tensor([3.0, 0.0])
    aux[0, 1] = torch.tensor([0.0, 0.5])  # normalised: orthogonal unit vectors, |a - b|^2 = 2
    ref[0, 1] = torch.tensor([1.0, 0.0])
    aux[0, 0] = torch.tensor([2.0, 0.0])  # normalised: identical, 0
    assert float(consistency_loss(ref, aux, _rows((0, 1), (1, 0)))) == pytest.approx(1.0)
    assert float(consistency_loss(ref, aux, _rows())) == 0.0


def test_distinction_is_zero_beyond_the_adaptive_margin():
    e = torch.eye(3)[None]  # unit features, pairwise distance sqrt(2)
    # theta = 60 deg -> margin 0.5 < sqrt(2): no loss; theta = 180 deg -> margin 2 > sqrt(2)
    assert float(distinction_loss(e, e, _rows((0, 1)), torch.tensor([math.pi / 3]))) == 0.0
    assert float(distinction_loss(e, e, _rows((0, 1)), torch.tensor([math.pi]))) == pytest.approx(
        (2.0 - math.sqrt(2.0)) ** 2, rel=1e-5)
    # identical features at 90 deg: margin 1, loss 1, and the gradient is finite
    f = torch.randn(1, 4, 5, requires_grad=True)
    loss = distinction_loss(f, f, _rows((2, 2)), torch.tensor([math.pi / 2]))
    assert float(loss.detach()) == pytest.approx(1.0, rel=1e-5)
    loss.backward()
    assert torch.isfinite(f.grad).all()


def test_view_pairs_validate_shapes():
    with pytest.raises(ValueError, match="matches"):
        ViewPairs(matches=torch.zeros(3, 2, dtype=torch.long), non_matches=torch.zeros(0, 3, dtype=torch.long),
                  non_match_angle_rad=torch.zeros(0))
    with pytest.raises(ValueError, match="non_match_angle_rad"):
        ViewPairs(matches=torch.zeros(0, 3, dtype=torch.long), non_matches=torch.zeros(2, 3, dtype=torch.long),
                  non_match_angle_rad=torch.zeros(3))


def _object(points, mu_per_point, widths=0.05, pose=None, collision=None):
    n = len(points)
    scores = np.zeros((n, V, A, D))
    for i, (view, cells) in enumerate(mu_per_point):
        for (a, d), mu in cells.items():
            scores[i, view, a, d] = mu
    return GraspTargets(points=np.asarray(points, dtype=np.float64), scores=scores,
                        widths=np.broadcast_to(widths, scores.shape).copy(),
                        pose=np.eye(4) if pose is None else pose, collision=collision)


def test_seed_labels_identity_pose_follow_gsnet_conventions():
    grid = GraspGridConfig()
    # two grasp points; seed 0 sits near point 0, seed 1 near point 1
    obj = _object(
        [[0.0, 0.0, 0.5], [0.1, 0.0, 0.5]],
        [(5, {(0, 0): 0.2, (1, 0): 0.5, (2, 3): 0.8}), (7, {(4, 1): 0.4})],
    )
    obj.widths[0, 5, 1, 0] = 0.15  # too wide: "no grasp" for the score label, still counted for view graspness
    seeds = torch.tensor([[[0.001, 0.0, 0.5], [0.099, 0.0, 0.5]]])
    labels = assign_seed_labels(seeds, torch.tensor([[5, 7]]), [[obj]], grid)
    # view graspness: count of 0 < mu <= 0.6 over 48, min-max normalised (+1e-5) over the views
    assert float(labels.view_graspness[0, 0, 5]) == pytest.approx((2 / 48) / (2 / 48 + 1e-5))
    assert float(labels.view_graspness[0, 1, 7]) == pytest.approx((1 / 48) / (1 / 48 + 1e-5))
    assert float(labels.view_graspness[0, 0, 6]) == 0.0
    # score: ln(u_max / mu) / (ln(u_max / u_min) + 1e-6) with u over the batch {0.2, 0.8, 0.4}
    den = math.log(0.8 / 0.2) + 1e-6
    assert float(labels.score[0, 0, 0, 0]) == pytest.approx(math.log(4.0) / den, rel=1e-5)
    assert float(labels.score[0, 0, 2, 3]) == pytest.approx(0.0, abs=1e-6)
    assert float(labels.score[0, 0, 1, 0]) == 0.0  # width 0.15 > 0.1
    assert float(labels.score[0, 1, 4, 1]) == pytest.approx(math.log(2.0) / den, rel=1e-5)
    assert int((labels.score > 0).sum()) == 2
    assert float(labels.width[0, 1, 4, 1]) == pytest.approx(0.05)
    # identity pose: the label rotation is the template rotation of the chosen view
    views = generate_views(300)
    np.testing.assert_allclose(labels.rotation[0, 1].numpy(), viewpoint_to_rotation(-views[7], 0.0)[0], atol=1e-6)


def test_a_score_zero_mu_fixes_u_max_and_drops_the_grasps_needing_more():
    obj = _object([[0.0, 0.0, 0.5]], [(5, {(0, 0): 0.2, (1, 0): 0.5, (2, 0): 0.6, (3, 0): 1.2})])
    labels = assign_seed_labels(torch.tensor([[[0.0, 0.0, 0.5]]]), torch.tensor([[5]]), [[obj]],
                                GraspGridConfig(), score_zero_mu=0.6)
    den = math.log(0.6 / 0.2) + 1e-6  # u_min 0.2 of the grasps kept, u_max the bound
    assert float(labels.score[0, 0, 0, 0]) == pytest.approx(1.0, rel=1e-5)
    assert float(labels.score[0, 0, 1, 0]) == pytest.approx(math.log(1.2) / den, rel=1e-5)
    assert float(labels.score[0, 0, 2, 0]) == 0.0 and float(labels.score[0, 0, 3, 0]) == 0.0
    # view graspness keeps its own bound (0.6): 0.2, 0.5 and 0.6 count
    gsnet = assign_seed_labels(torch.tensor([[[0.0, 0.0, 0.5]]]), torch.tensor([[5]]), [[obj]], GraspGridConfig())
    assert torch.equal(labels.view_graspness, gsnet.view_graspness)
    assert float(gsnet.score[0, 0, 2, 0]) > 0  # GSNet's label keeps mu 0.6 (u_max 1.2)


def test_seed_labels_rotate_views_and_apply_collision():
    grid = GraspGridConfig()
    views = generate_views(300)
    R = rot_z(np.pi / 2)
    pose = make_transform(R, [0.0, 0.0, 0.5])
    j = 40  # object view j, rotated by the pose, is nearest to template view i
    i = int(np.argmin(np.linalg.norm(views - R @ views[j], axis=1)))
    collision = np.zeros((1, V, A, D), dtype=bool)
    collision[0, j, 3, 3] = True
    obj = _object([[0.0, 0.0, 0.0]], [(j, {(0, 1): 0.3, (3, 3): 0.1})], pose=pose, collision=collision)
    labels = assign_seed_labels(torch.tensor([[[0.0, 0.0, 0.5]]]), torch.tensor([[i]]), [[obj]], grid)
    assert float(labels.view_graspness[0, 0, i]) == pytest.approx(1.0, abs=1e-3)  # the only view with grasps
    assert float(labels.score[0, 0, 3, 3]) == 0.0  # colliding
    assert float(labels.width[0, 0, 0, 1]) == pytest.approx(0.05)
    expected = R @ viewpoint_to_rotation(-views[j], 0.0)[0]
    np.testing.assert_allclose(labels.rotation[0, 0].numpy(), expected, atol=1e-6)


def test_seed_labels_without_objects_are_zero():
    labels = assign_seed_labels(torch.zeros(1, 3, 3), torch.zeros(1, 3, dtype=torch.long), [[]], GraspGridConfig())
    assert labels.score.abs().sum() == 0 and labels.view_graspness.abs().sum() == 0
    with pytest.raises(ValueError, match="2 scenes"):
        assign_seed_labels(torch.zeros(1, 3, 3), torch.zeros(1, 3, dtype=torch.long), [[], []], GraspGridConfig())


def test_object_grasps_validate_shapes():
    with pytest.raises(ValueError, match="widths"):
        GraspTargets(points=np.zeros((2, 3)), scores=np.zeros((2, 3, 2, 2)), widths=np.zeros((2, 3, 2)),
                     pose=np.eye(4))
    with pytest.raises(ValueError, match="pose"):
        GraspTargets(points=np.zeros((2, 3)), scores=np.zeros((2, 3, 2, 2)), widths=np.zeros((2, 3, 2, 2)),
                     pose=np.eye(3))


def _output(B=1, N=4, M=2, C=3, aux=True) -> NetworkOutput:
    g = torch.Generator().manual_seed(0)
    return NetworkOutput(
        points=torch.zeros(B, N, 3), objectness=torch.randn(B, N, 2, generator=g),
        graspness=torch.randn(B, N, generator=g), ref_features=torch.randn(B, N, C, generator=g),
        aux_features=torch.randn(B, N, C, generator=g) if aux else None,
        seed_index=torch.zeros(B, M, dtype=torch.long), seed_valid=torch.ones(B, M, dtype=torch.bool),
        seed_xyz=torch.zeros(B, M, 3), view_score=torch.randn(B, M, V, generator=g),
        view_index=torch.zeros(B, M, dtype=torch.long), rotation=torch.eye(3).expand(B, M, 3, 3),
        grasp_score=torch.randn(B, M, A, D, generator=g), grasp_width=torch.randn(B, M, A, D, generator=g),
    )


def _labels(out: NetworkOutput, score_positive=True) -> GraspLabels:
    B, M = out.seed_valid.shape
    score = torch.zeros(B, M, A, D)
    if score_positive:
        score[0, 0, 0, 0] = 0.5
    seeds = SeedLabels(view_graspness=torch.rand(B, M, V), score=score, width=torch.full((B, M, A, D), 0.04),
                       rotation=torch.eye(3).expand(B, M, 3, 3))
    return GraspLabels(objectness=torch.tensor([[1, 0, 1, 0]]), graspness=torch.rand(1, 4), seeds=seeds)


def test_supervised_terms_and_weights():
    out = _output()
    labels = _labels(out)
    cfg = LossConfig(spacon=False, dirdis=False)
    terms = compute_loss(out, labels, cfg)
    sl1 = torch.nn.functional.smooth_l1_loss
    obj = torch.nn.functional.cross_entropy(out.objectness[0], labels.objectness[0])
    graspness = sl1(out.graspness[0, [0, 2]], labels.graspness[0, [0, 2]])  # object points only
    width = sl1(out.grasp_width[0, 0, 0, 0], torch.tensor(0.4))  # width x 10, where the score label > 0
    view = sl1(out.view_score, labels.seeds.view_graspness)
    score = sl1(out.grasp_score, labels.seeds.score)
    for got, want in ((terms.objectness, obj), (terms.graspness, graspness), (terms.width, width),
                      (terms.view, view), (terms.score, score)):
        assert float(got) == pytest.approx(float(want), rel=1e-5)
    total = obj + 10 * graspness + 100 * view + 15 * score + 10 * width
    assert float(terms.total) == pytest.approx(float(total), rel=1e-5)
    assert float(terms.consistency) == float(terms.distinction) == 0.0
    l2 = compute_loss(out, labels, dataclasses.replace(cfg, regression="l2"))
    assert float(l2.view) == pytest.approx(float(torch.nn.functional.mse_loss(out.view_score,
                                                                             labels.seeds.view_graspness)), rel=1e-5)


def test_width_term_is_zero_without_positive_scores_and_self_terms_need_pairs():
    out = _output()
    terms = compute_loss(out, _labels(out, score_positive=False), LossConfig(spacon=False, dirdis=False))
    assert float(terms.width) == 0.0 and torch.isfinite(terms.total)
    with pytest.raises(ValueError, match="ViewPairs"):
        compute_loss(out, _labels(out), LossConfig())
    with pytest.raises(ValueError, match="ViewPairs"):
        compute_loss(_output(aux=False), _labels(out), LossConfig(), ViewPairs(
            matches=_rows((0, 0)), non_matches=_rows(), non_match_angle_rad=torch.zeros(0)))


def test_self_supervised_terms_enter_with_lambda_self():
    out = _output()
    pairs = ViewPairs(matches=_rows((0, 1), (2, 3)), non_matches=_rows((1, 2)), non_match_angle_rad=torch.tensor([3.0]))
    labels = _labels(out)
    base = compute_loss(out, labels, LossConfig(spacon=False, dirdis=False))
    full = compute_loss(out, labels, LossConfig(), pairs)
    con = consistency_loss(out.ref_features, out.aux_features, pairs.matches)
    dis = distinction_loss(out.ref_features, out.aux_features, pairs.non_matches, pairs.non_match_angle_rad)
    assert float(full.consistency) == pytest.approx(float(con)) and float(con) > 0
    assert float(full.distinction) == pytest.approx(float(dis))
    assert float(full.total - base.total) == pytest.approx(0.2 * float(con + dis), rel=1e-5)
    only_con = compute_loss(out, labels, LossConfig(dirdis=False), pairs)
    assert float(only_con.distinction) == 0.0 and float(only_con.consistency) > 0


def test_label_shape_mismatch_is_reported():
    out = _output()
    labels = _labels(out)
    bad = dataclasses.replace(labels, objectness=torch.zeros(1, 5, dtype=torch.long), graspness=torch.zeros(1, 5))
    with pytest.raises(ValueError, match="point labels"):
        compute_loss(out, bad, LossConfig(spacon=False, dirdis=False))
