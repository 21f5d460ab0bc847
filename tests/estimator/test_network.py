"""The cross-view grasp network: module shapes, grouping, alignment, FPS, gradients, ablations,
frame consistency and decoding."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest
import torch

from estimator.geometry import generate_views, make_transform, rot_x, rot_z, viewpoint_to_rotation
from estimator.model import grouping
from estimator.model.alignment import similarity_align
from estimator.model.attention import AlternatingAttention, PooledFusion, PositionalEmbedding, cylindrical_coordinates
from estimator.model.config import CylinderConfig, EstimatorConfig, load_estimator_config
from estimator.model.grouping import CloudCrop, cylinder_group
from estimator.model.heads import ApproachHead, GraspableHead, GraspHead
from estimator.model.losses import (
    GraspLabels,
    GraspTargets,
    SeedLabels,
    ViewPairs,
    assign_seed_labels,
    compute_loss,
)
from estimator.model.network import CrossViewGraspNet, NetworkOutput, decode_grasps
from estimator.model.sampling import farthest_point_sample

TINY = Path(__file__).resolve().parents[2] / "configs/estimator/tiny.yaml"
VOXEL = 0.005


def tiny_config(**model_changes) -> EstimatorConfig:
    cfg = load_estimator_config(TINY)
    cross = {k: model_changes.pop(k) for k in ("aux_view", "simali", "cylreg", "altatt") if k in model_changes}
    model = dataclasses.replace(cfg.model, cross_view=dataclasses.replace(cfg.model.cross_view, **cross),
                                **model_changes)
    return dataclasses.replace(cfg, model=model)


def lattice_cloud(rng: np.random.Generator, n: int, origin_voxels=(0, 0, 120)) -> np.ndarray:
    """n points of a box-and-table scene, each 0.3 voxel or more from its voxel faces, so that
    translations by whole voxels give exactly the same voxel contents."""
    i, j = np.meshgrid(np.arange(-16, 16), np.arange(-16, 16), indexing="ij")
    table = np.column_stack([i.ravel(), j.ravel(), np.zeros(i.size, dtype=int)])
    box_top = table[(np.abs(table[:, 0] + 0.5) < 8) & (np.abs(table[:, 1] + 0.5) < 8)] - [0, 0, 6]  # 3 cm closer
    cells = np.concatenate([table, box_top])
    cells = cells[rng.choice(len(cells), n, replace=False)]
    jitter = rng.uniform(-0.2, 0.2, size=cells.shape)
    return (cells + np.asarray(origin_voxels) + 0.5 + jitter) * VOXEL


def make_all_graspable(net: CrossViewGraspNet) -> None:
    """Bias the graspable head so every point is an object point with graspness 5."""
    with torch.no_grad():
        net.graspable.conv.weight.zero_()
        net.graspable.conv.bias.copy_(torch.tensor([-5.0, 5.0, 5.0]))


# -- modules ----------------------------------------------------------------------------


def test_graspable_head_shapes_and_seed_rule():
    head = GraspableHead(8)
    objectness, graspness = head(torch.randn(2, 50, 8))
    assert objectness.shape == (2, 50, 2) and graspness.shape == (2, 50)
    obj = torch.tensor([[[0.0, 1.0], [1.0, 0.0], [0.0, 1.0]]])
    g = torch.tensor([[0.5, 0.5, 0.05]])
    assert GraspableHead.graspable_mask(obj, g, 0.1).tolist() == [[True, False, False]]


def test_approach_head_argmax_in_eval_and_template_rotation():
    head = ApproachHead(8, 300).eval()
    out = head(torch.randn(2, 5, 8))
    assert out.view_score.shape == (2, 5, 300) and out.features.shape == (2, 5, 8)
    assert torch.equal(out.view_index, out.view_score.argmax(-1))
    views = generate_views(300)
    i = int(out.view_index[1, 3])
    expected = viewpoint_to_rotation(-views[i], 0.0)[0]
    np.testing.assert_allclose(out.rotation[1, 3].numpy(), expected, atol=1e-6)
    np.testing.assert_allclose(out.rotation[1, 3, :, 0].numpy(), -views[i], atol=1e-6)  # approach = -view


def test_approach_head_samples_in_training_from_the_scores():
    head = ApproachHead(4, 300).train()
    with torch.no_grad():
        head.conv2.weight.zero_()
        head.conv2.bias.fill_(0.0)
        head.conv2.bias[7] = 1.0  # normalised scores: 1 for view 7, 0 elsewhere
    out = head(torch.randn(1, 64, 4), generator=torch.Generator().manual_seed(0))
    assert torch.all(out.view_index == 7)


def test_grasp_head_layout_matches_swadnet():
    head = GraspHead(6, 10, 12, 4)
    with torch.no_grad():
        head.conv_swad.weight.zero_()
        head.conv_swad.bias.copy_(torch.arange(96, dtype=torch.float32))
    score, width = head(torch.randn(2, 3, 6))
    assert score.shape == width.shape == (2, 3, 12, 4)
    # channel = s * 48 + a * 4 + d
    assert float(score[0, 0, 5, 2].detach()) == 5 * 4 + 2
    assert float(width[1, 2, 11, 3].detach()) == 48 + 11 * 4 + 3


def test_fps_picks_farthest_points_and_pads_by_repetition():
    xyz = torch.tensor([[[0.0, 0, 0], [1.0, 0, 0], [0.1, 0, 0], [0.5, 0, 0], [5.0, 0, 0]]])
    mask = torch.tensor([[True, True, True, True, False]])  # the far point is not a candidate
    index, valid = farthest_point_sample(xyz, mask, 6)
    assert index[0, :4].tolist() == [0, 1, 3, 2]  # start at the first candidate, then farthest-first
    assert index[0, 4:].tolist() == [0, 1]  # padding repeats the picks
    assert valid.tolist() == [[True] * 4 + [False] * 2]


def test_fps_without_candidates_returns_all_invalid():
    index, valid = farthest_point_sample(torch.rand(2, 10, 3), torch.zeros(2, 10, dtype=torch.bool), 4)
    assert index.shape == (2, 4) and not valid.any()


# -- grouping ---------------------------------------------------------------------------


def _inside_numpy(points, center, R, cyl: CylinderConfig) -> set[int]:
    q = (points - center) @ R  # R^T (p - c) for row vectors
    inside = (q[:, 0] > cyl.hmin_m) & (q[:, 0] < cyl.hmax_m) & (q[:, 1] ** 2 + q[:, 2] ** 2 < cyl.radius_m**2)
    return set(np.flatnonzero(inside).tolist())


@pytest.mark.parametrize("selection", ["random", "nearest", "index_order"])
def test_grouping_returns_exactly_the_points_inside_the_cylinder(selection):
    rng = np.random.default_rng(3)
    cyl = CylinderConfig()
    points = rng.uniform(-0.08, 0.08, size=(400, 3))
    centers = rng.uniform(-0.02, 0.02, size=(5, 3))
    R = viewpoint_to_rotation(rng.normal(size=(5, 3)), rng.uniform(0, np.pi, 5))
    group = cylinder_group(torch.tensor(points)[None], torch.tensor(centers)[None], torch.tensor(R)[None], 400, cyl,
                           selection)
    for m in range(5):
        expected = _inside_numpy(points, centers[m], R[m], cyl)
        got = group.index[0, m][group.valid[0, m]].tolist()
        assert len(expected) > 5
        assert len(got) == len(set(got)) and set(got) == expected
        np.testing.assert_allclose(group.local[0, m, 0].numpy(), (points[got[0]] - centers[m]) @ R[m], atol=1e-12)


@pytest.mark.parametrize("selection", ["random", "nearest", "index_order"])
def test_blocked_grouping_equals_the_one_pass_test(monkeypatch, selection):
    # seeds spread over many blocks, some at block borders, and a point mask
    rng = np.random.default_rng(7)
    cyl = CylinderConfig()
    points = torch.tensor(rng.uniform([-0.3, -0.2, 0.0], [0.3, 0.2, 0.15], size=(2, 3000, 3)), dtype=torch.float32)
    centers = torch.cat([points[:, :40], torch.tensor([[[0.128, 0.0, 0.0], [0.0, -0.128, 0.064]]] * 2)], dim=1)
    R = torch.tensor(viewpoint_to_rotation(rng.normal(size=(42, 3)), rng.uniform(0, np.pi, 42)),
                     dtype=torch.float32).expand(2, 42, 3, 3)
    mask = torch.tensor(rng.uniform(size=(2, 3000)) < 0.8)
    monkeypatch.setattr(grouping, "_BLOCKED_MIN_PAIRS", 1 << 62)
    dense = cylinder_group(points, centers, R, 8, cyl, selection, point_mask=mask)
    every = cylinder_group(points, centers, R, 3000, cyl, selection, point_mask=mask)
    monkeypatch.setattr(grouping, "_BLOCKED_MIN_PAIRS", 0)
    monkeypatch.setattr(grouping, "_SEEDS_PER_BLOCK", 4)  # 3 strips of 4 blocks
    blocked = cylinder_group(points, centers, R, 8, cyl, selection, point_mask=mask)
    assert torch.equal(blocked.index, dense.index) and torch.equal(blocked.valid, dense.valid)
    assert 0.1 < dense.valid.float().mean() < 1.0  # full, partial and empty cylinders
    for b, m in ((0, 3), (1, 40), (1, 41)):  # every point inside, and only those, in the masked cloud
        inside = _inside_numpy(points[b].double().numpy(), centers[b, m].double().numpy(), R[b, m].double().numpy(),
                               cyl) & set(np.flatnonzero(mask[b].numpy()).tolist())
        assert set(every.index[b, m][every.valid[b, m]].tolist()) == inside


def test_grouping_selection_nearest_vs_index_order_and_padding():
    cyl = CylinderConfig()
    # along the approach (x) axis; points 0..4 inside at x = 0.03, 0.01, 0.02, 0.035, -0.01; point 5 outside
    points = torch.tensor([[[0.03, 0, 0], [0.01, 0, 0], [0.02, 0, 0], [0.035, 0, 0], [-0.01, 0, 0], [0.2, 0, 0]]])
    center = torch.zeros(1, 1, 3)
    R = torch.eye(3).expand(1, 1, 3, 3)
    nearest = cylinder_group(points, center, R, 3, cyl, "nearest")
    assert nearest.index[0, 0].tolist() == [1, 4, 2]
    ordered = cylinder_group(points, center, R, 3, cyl, "index_order")
    assert ordered.index[0, 0].tolist() == [0, 1, 2]
    padded = cylinder_group(points, center, R, 8, cyl, "index_order")
    assert padded.valid[0, 0].tolist() == [True] * 5 + [False] * 3
    assert padded.index[0, 0, 5:].tolist() == [0, 0, 0]  # empty slots repeat the first hit


def test_grouping_random_selection_spreads_the_tokens_over_the_cylinder():
    rng = np.random.default_rng(5)
    cyl = CylinderConfig()
    points = torch.tensor(rng.uniform(-0.06, 0.06, size=(1, 4000, 3)), dtype=torch.float32)
    centers = torch.zeros(1, 1, 3)
    R = torch.eye(3).expand(1, 1, 3, 3)
    gen = torch.Generator().manual_seed(1)
    group = cylinder_group(points, centers, R, 8, cyl, "random", generator=gen)
    near = cylinder_group(points, centers, R, 8, cyl, "nearest")
    assert group.valid.all()
    inside = _inside_numpy(points[0].double().numpy(), np.zeros(3), np.eye(3), cyl)
    assert set(group.index[0, 0].tolist()) <= inside and len(inside) > 200
    dist_random = group.local.norm(dim=-1).median()
    dist_near = near.local.norm(dim=-1).median()
    assert dist_near < 0.01 and dist_random > 0.025  # uniform in the cylinder: a median of about 3.5 cm
    again = cylinder_group(points, centers, R, 8, cyl, "random", generator=torch.Generator().manual_seed(1))
    other = cylinder_group(points, centers, R, 8, cyl, "random", generator=torch.Generator().manual_seed(2))
    assert torch.equal(again.index, group.index) and not torch.equal(other.index, group.index)
    default = cylinder_group(points, centers, R, 8, cyl, "random")
    assert torch.equal(default.index, cylinder_group(points, centers, R, 8, cyl, "random").index)


def test_alignment_gate_keeps_only_near_mutual_matches():
    ref = torch.tensor([[[[0.0, 0, 0], [0.004, 0, 0], [0.0, 0.03, 0]]]])
    aux = torch.tensor([[[[0.002, 0, 0], [0.0, -0.03, 0], [0.0, 0.0, 0.04]]]])
    feats = torch.ones(1, 1, 3, 4)
    valid = torch.ones(1, 1, 3, dtype=torch.bool)
    loose = similarity_align(ref, feats, valid, aux, feats, valid, 1.0, 0.05)
    assert loose.valid.all()  # the ungated argmax pairs every point with something
    gated = similarity_align(ref, feats, valid, aux, feats, valid, 1.0, 0.05, max_distance_m=0.015)
    assert gated.valid[0, 0].tolist() == [True, True, False]  # (0, 0.03, 0) has no aux point within 1.5 cm
    mutual = similarity_align(ref, feats, valid, aux, feats, valid, 1.0, 0.05, max_distance_m=0.015, mutual=True)
    # both near reference points pick aux slot 0, whose own best match is one of them only
    assert mutual.match[0, 0, :2].tolist() == [0, 0] and mutual.valid[0, 0].tolist().count(True) == 1


def test_cloud_crop_shapes():
    crop = CloudCrop(8, 16, (12, 10), CylinderConfig())
    xyz = torch.rand(2, 20, 3) * 0.05
    out = crop(xyz, torch.randn(2, 20, 8), torch.eye(3).expand(2, 20, 3, 3))
    assert out.shape == (2, 20, 10) and crop.mlp.layers[0]["linear"].in_features == 3 + 8


# -- alignment, embedding, attention ----------------------------------------------------


def test_alignment_recovers_correspondences_of_noise_free_copies():
    rng = np.random.default_rng(0)
    B, M, K, C = 2, 6, 8, 16
    ref_local = torch.tensor(rng.uniform(-0.04, 0.04, (B, M, K, 3)), dtype=torch.float32)
    ref_feat = torch.tensor(rng.normal(size=(B, M, K, C)), dtype=torch.float32)
    perm = torch.stack([torch.stack([torch.randperm(K) for _ in range(M)]) for _ in range(B)])
    aux_local = torch.gather(ref_local, 2, perm[..., None].expand(-1, -1, -1, 3))
    aux_feat = torch.gather(ref_feat, 2, perm[..., None].expand(-1, -1, -1, C))
    valid = torch.ones(B, M, K, dtype=torch.bool)
    out = similarity_align(ref_local, ref_feat, valid, aux_local, aux_feat, valid, 1.0, 0.05)
    # aux slot perm^-1(i) holds reference point i
    assert torch.equal(perm.gather(2, out.match), torch.arange(K).expand(B, M, K))
    torch.testing.assert_close(out.local, ref_local)
    torch.testing.assert_close(out.features, ref_feat)
    assert out.valid.all()


def test_alignment_averages_projected_values_like_the_projection_of_averaged_features():
    rng = np.random.default_rng(1)
    B, M, K, C = 1, 4, 8, 16
    local = [torch.tensor(rng.uniform(-0.04, 0.04, (B, M, K, 3)), dtype=torch.float64) for _ in range(2)]
    feats = [torch.tensor(rng.normal(size=(B, M, K, C)), dtype=torch.float64) for _ in range(2)]
    valid = torch.ones(B, M, K, dtype=torch.bool)
    proj = torch.nn.Linear(C, 5).double()
    plain = similarity_align(local[0], feats[0], valid, local[1], feats[1], valid, 1.0, 0.05)
    projected = similarity_align(local[0], feats[0], valid, local[1], feats[1], valid, 1.0, 0.05,
                                 ref_values=proj(feats[0]), aux_values=proj(feats[1]))
    assert torch.equal(projected.match, plain.match) and projected.features.shape == (B, M, K, 5)
    torch.testing.assert_close(projected.features.detach(), proj(plain.features).detach())
    with pytest.raises(ValueError, match="both"):
        similarity_align(local[0], feats[0], valid, local[1], feats[1], valid, 1.0, 0.05, ref_values=feats[0])


def test_alignment_ignores_invalid_aux_slots_and_empty_aux_groups():
    ref = torch.zeros(1, 1, 2, 3)
    aux = torch.tensor([[[[0.0, 0, 0], [0.001, 0, 0]]]])
    feats = torch.ones(1, 1, 2, 4)
    aux_valid = torch.tensor([[[False, True]]])
    out = similarity_align(ref, feats, torch.ones(1, 1, 2, dtype=torch.bool), aux, feats, aux_valid, 1.0, 0.05)
    assert out.match.tolist() == [[[1, 1]]]  # the exact copy in slot 0 is masked
    empty = similarity_align(ref, feats, torch.ones(1, 1, 2, dtype=torch.bool), aux, feats,
                             torch.zeros(1, 1, 2, dtype=torch.bool), 1.0, 0.05)
    assert not empty.valid.any()


def test_cylindrical_coordinates():
    local = torch.tensor([[0.02, 0.0, 0.05], [-0.01, -0.03, 0.0]])
    got = cylindrical_coordinates(local, 0.05)
    expected = torch.tensor([[0.5, 1.0, 0.4], [1.0, 0.6, -0.2]])  # theta = atan2(z, y) / pi, r / R, d / R
    torch.testing.assert_close(got, expected)
    emb = PositionalEmbedding(8, 4, 0.05, cylindrical=True)
    assert emb(torch.rand(2, 3, 5, 3)).shape == (2, 3, 5, 8)


def test_alternating_attention_respects_masks_and_pooling_shapes():
    torch.manual_seed(0)
    att = AlternatingAttention(8, 2, 2, 3, 2.0).eval()
    seed = torch.randn(2, 4, 8)
    tokens = torch.randn(2, 4, 3, 5, 8)
    mask = torch.rand(2, 4, 3, 5) > 0.3
    mask[..., 1, 0] = True
    mask[0, 0, 2] = False  # an empty group
    out = att(seed, tokens, mask)
    assert out.shape == (2, 4, 8) and torch.isfinite(out).all()
    changed = tokens.clone()
    changed[~mask] = 1e3  # masked tokens must not matter
    torch.testing.assert_close(att(seed, changed, mask), out)
    pooled = PooledFusion(8, 2.0)(seed, tokens, mask)
    assert pooled.shape == (2, 4, 8)
    torch.testing.assert_close(PooledFusion(8, 2.0)(seed, changed, mask).shape, pooled.shape)


def test_alternating_attention_in_seed_chunks_equals_one_pass(monkeypatch):
    import estimator.model.attention as attention

    torch.manual_seed(1)
    att = AlternatingAttention(8, 2, 2, 3, 2.0).eval()
    seed, tokens = torch.randn(2, 7, 8), torch.randn(2, 7, 3, 5, 8)
    mask = torch.rand(2, 7, 3, 5) > 0.3
    one_pass = att(seed, tokens, mask)
    monkeypatch.setattr(attention, "_TOKENS_PER_CHUNK", 2 * 3 * 5)  # two seeds a chunk: 7 chunks over 14 seeds
    torch.testing.assert_close(att(seed, tokens, mask), one_pass)


# -- whole network ----------------------------------------------------------------------


def _scene(rng, n=512):
    ref = lattice_cloud(rng, n)
    aux = lattice_cloud(rng, n, origin_voxels=(3, -2, 118))
    T = make_transform(rot_x(0.3) @ rot_z(0.2), [0.01, -0.02, 0.015])
    return ref, aux, T


def _grasps(rng, ref, num_objects=2, P=40, V=300):
    objects = []
    for i in range(num_objects):
        pose = make_transform(rot_z(0.7 * i), ref[rng.integers(len(ref))])
        objects.append(GraspTargets(
            points=rng.uniform(-0.03, 0.03, (P, 3)),
            scores=rng.choice([-1.0, 0.0, 0.1, 0.3, 0.6, 0.9], size=(P, V, 12, 4)),
            widths=rng.uniform(0.0, 0.12, (P, V, 12, 4)),
            pose=pose,
            collision=rng.random((P, V, 12, 4)) < 0.2,
        ))
    return objects


def _train_step(cfg: EstimatorConfig, rng) -> tuple[CrossViewGraspNet, NetworkOutput, SeedLabels]:
    torch.manual_seed(0)
    net = CrossViewGraspNet(cfg.model).train()
    ref, aux, T = _scene(rng)
    refs = torch.tensor(np.stack([ref, ref[::-1].copy()]), dtype=torch.float32)
    auxs = torch.tensor(np.stack([aux, aux]), dtype=torch.float32)
    gen = torch.Generator().manual_seed(0)
    stage = net.seed_stage(refs, auxs, torch.tensor(T), generator=gen)
    seed_labels = assign_seed_labels(stage.seed_xyz, stage.view_index, [_grasps(rng, ref), _grasps(rng, ref, 1)],
                                     cfg.model.grid, cfg.loss.view_mu_threshold)
    out = net.grasp_stage(stage, seed_labels.rotation, generator=gen)
    Np = out.points.shape[1]
    labels = GraspLabels(objectness=torch.tensor(rng.integers(0, 2, (2, Np))), graspness=torch.rand(2, Np),
                         seeds=seed_labels)
    idx = torch.tensor(rng.integers(0, 512, (40, 2)))
    pairs = ViewPairs(matches=torch.cat([torch.zeros(40, 1, dtype=torch.long), idx], 1),
                      non_matches=torch.cat([torch.ones(40, 1, dtype=torch.long), idx.flip(1)], 1),
                      non_match_angle_rad=torch.full((40,), 2.0))
    loss = compute_loss(out, labels, cfg.loss, pairs)
    assert torch.isfinite(loss.total)
    loss.total.backward()
    return net, out, seed_labels


def test_output_shapes_of_the_full_network():
    cfg = tiny_config()
    net, out, seed_labels = _train_step(cfg, np.random.default_rng(1))
    M, C, V = cfg.model.seeds.num_seeds, cfg.model.backbone.feature_dim, cfg.model.grid.num_views
    assert out.points.shape == (2, 512, 3) and out.objectness.shape == (2, 512, 2) and out.graspness.shape == (2, 512)
    assert out.ref_features.shape == out.aux_features.shape == (2, 512, C)
    assert out.seed_xyz.shape == (2, M, 3) and out.seed_index.shape == out.seed_valid.shape == (2, M)
    assert out.view_score.shape == (2, M, V) and out.rotation.shape == (2, M, 3, 3)
    assert out.grasp_score.shape == out.grasp_width.shape == (2, M, 12, 4)
    assert seed_labels.score.shape == (2, M, 12, 4)
    torch.testing.assert_close(out.rotation, seed_labels.rotation)  # training crops with label rotations
    torch.testing.assert_close(out.seed_xyz, torch.gather(out.points, 1, out.seed_index[..., None].expand(-1, -1, 3)))


def test_gradients_reach_every_parameter_with_all_switches_on():
    cfg = tiny_config()
    assert cfg.model.fusion == "post" and cfg.loss.spacon and cfg.loss.dirdis
    net, _, _ = _train_step(cfg, np.random.default_rng(2))
    no_grad = [n for n, p in net.named_parameters() if p.grad is None or not bool(p.grad.abs().sum() > 0)]
    assert no_grad == []
    assert all(torch.isfinite(p.grad).all() for p in net.parameters())


@pytest.mark.parametrize("change", [
    {"simali": False}, {"cylreg": False}, {"altatt": False}, {"aux_view": False},
    {"simali": False, "cylreg": False, "altatt": False, "aux_view": False},
    {"fusion": "pre"}, {"fusion": "none"},
])
def test_each_ablation_trains_and_predicts(change):
    cfg = tiny_config(**change)
    net, out, _ = _train_step(cfg, np.random.default_rng(4))
    assert all(p.grad is not None for p in net.parameters())
    if change.get("fusion") == "pre":
        assert out.points.shape[1] == 1024  # reference points, then aux points in the reference frame
    ref, aux, T = _scene(np.random.default_rng(5))
    net.eval()
    with torch.inference_mode():
        out = net(torch.tensor(ref, dtype=torch.float32)[None], torch.tensor(aux, dtype=torch.float32)[None],
                  torch.tensor(T))
    assert out.grasp_score.shape[-2:] == (12, 4) and torch.isfinite(out.grasp_score).all()


def test_self_supervised_switches_off_zero_their_terms():
    cfg = tiny_config()
    cfg = dataclasses.replace(cfg, loss=dataclasses.replace(cfg.loss, spacon=False, dirdis=False))
    net, _, _ = _train_step(cfg, np.random.default_rng(6))
    assert all(p.grad is not None for p in net.parameters())


def _predict(net, cfg, ref, aux, T):
    with torch.inference_mode():
        out = net(torch.tensor(ref, dtype=torch.float32)[None], torch.tensor(aux, dtype=torch.float32)[None],
                  torch.tensor(T, dtype=torch.float32))
    return out, decode_grasps(out, cfg.model, cfg.inference)[0]


def test_translating_both_views_moves_the_predictions_rigidly():
    """Both clouds translated in their own frames, T_ref_aux updated to match: the
    reference-frame predictions move with the reference translation and nothing else changes.
    The translations are multiples of 16 voxels (the backbone's coarsest stride), for which
    the sparse U-Net is exactly translation-equivariant."""
    cfg = tiny_config()
    torch.manual_seed(0)
    net = CrossViewGraspNet(cfg.model).eval()
    make_all_graspable(net)
    rng = np.random.default_rng(7)
    ref, aux, T = _scene(rng)
    t_ref = np.array([16, -32, 16]) * VOXEL
    t_aux = np.array([-16, 16, 32]) * VOXEL
    T_moved = make_transform(t=t_ref) @ T @ make_transform(t=-t_aux)
    out0, g0 = _predict(net, cfg, ref, aux, T)
    out1, g1 = _predict(net, cfg, ref + t_ref, aux + t_aux, T_moved)
    assert len(g0) == cfg.model.seeds.num_seeds  # every seed valid
    assert torch.equal(out0.seed_index, out1.seed_index)
    np.testing.assert_allclose(g1.translation, g0.translation + t_ref, atol=1e-5)
    np.testing.assert_allclose(g1.rotation, g0.rotation, atol=1e-5)
    np.testing.assert_allclose(g1.score, g0.score, atol=1e-4)
    np.testing.assert_allclose(g1.width, g0.width, atol=1e-4)
    # and the aux view matters: moving it without updating T_ref_aux changes the scores
    _, g2 = _predict(net, cfg, ref, aux + t_aux, T)
    assert np.abs(g2.score - g0.score).max() > 1e-3


def test_no_graspable_point_gives_no_grasp():
    cfg = tiny_config()
    net = CrossViewGraspNet(cfg.model).eval()
    with torch.no_grad():
        net.graspable.conv.weight.zero_()
        net.graspable.conv.bias.copy_(torch.tensor([5.0, -5.0, -5.0]))  # background everywhere
    ref, aux, T = _scene(np.random.default_rng(8))
    out, grasps = _predict(net, cfg, ref, aux, T)
    assert not out.seed_valid.any() and len(grasps) == 0


def test_decode_follows_gsnet_pred_decode():
    cfg = tiny_config()
    B, M = 1, 2
    score = torch.zeros(B, M, 12, 4)
    score[0, 0, 3, 2] = 0.9  # angle 3 * 15 deg, depth 0.03
    score[0, 1, 11, 0] = 0.4
    width = torch.full((B, M, 12, 4), 0.5)
    width[0, 0, 3, 2] = 0.6  # -> 1.2 * 0.6 / 10 = 0.072 m
    width[0, 1, 11, 0] = 2.0  # -> clamped to 0.1 m
    rotation = torch.tensor(viewpoint_to_rotation(np.array([[0.0, 0, 1], [1.0, 0, 0]]), 0.0), dtype=torch.float32)
    out = NetworkOutput(
        points=torch.zeros(B, 3, 3), objectness=torch.zeros(B, 3, 2), graspness=torch.zeros(B, 3),
        ref_features=torch.zeros(B, 3, 4), aux_features=None, seed_index=torch.zeros(B, M, dtype=torch.long),
        seed_valid=torch.tensor([[True, True]]), seed_xyz=torch.tensor([[[0.1, 0.2, 0.5], [0.0, 0.0, 0.6]]]),
        view_score=torch.zeros(B, M, 300), view_index=torch.zeros(B, M, dtype=torch.long), rotation=rotation[None],
        grasp_score=score, grasp_width=width,
    )
    g = decode_grasps(out, cfg.model, cfg.inference)[0]
    np.testing.assert_allclose(g.score, [0.9, 0.4], atol=1e-6)
    np.testing.assert_allclose(g.width, [0.072, 0.1], atol=1e-6)
    np.testing.assert_allclose(g.depth, [0.03, 0.01], atol=1e-7)
    np.testing.assert_allclose(g.height, [0.02, 0.02])
    expected = viewpoint_to_rotation(np.array([[0.0, 0, 1], [1.0, 0, 0]]), np.array([3, 11]) * np.pi / 12)
    np.testing.assert_allclose(g.rotation, expected, atol=1e-6)
    np.testing.assert_allclose(g.translation, [[0.1, 0.2, 0.5], [0.0, 0.0, 0.6]], atol=1e-7)
    assert g.object_id.tolist() == [-1, -1]
