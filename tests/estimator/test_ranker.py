"""The learned grasp ranker: its features, symmetry copies, checkpoints and training."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from estimator.config import ConfigError
from estimator.grasp import GraspSet
from estimator.model.checkpoint import CheckpointError
from estimator.observed import ObservedSurface
from estimator.ranker import (
    GraspRanker,
    RankerConfig,
    candidate_features,
    load_ranker,
    ranking_summary,
    symmetric_views,
    top1_rate,
    train_ranker,
)
from tests.estimator.test_observed import _down_grasp, _face, _top

SMALL = RankerConfig(voxel_m=0.01, width=4)  # a 9 x 12 x 6 grid: fast to train


def _block_surface(rng: np.random.Generator) -> ObservedSurface:
    views = [(_face(0.02, rng), np.array([0.5, 0.0, 0.3])), (_face(-0.02, rng), np.array([-0.5, 0.0, 0.3])),
             (_top(rng), np.array([0.0, 0.0, 0.5]))]
    return ObservedSurface.from_views(views)


def test_points_land_in_the_fingertip_frame_cell_with_their_normals():
    # _down_grasp: approach -z, closing +x, fingertips 2 cm below the centre (0, 0, 0.04): the tip line
    # is at z = 0.02.  A point 1.25 cm above it (toward the palm), 3.25 cm along the closing axis,
    # 2.5 mm along the finger height (z of the grasp = -y of the world).
    cfg = RankerConfig()
    grasp = _down_grasp()
    surface = ObservedSurface(np.array([[0.0325, -0.0025, 0.0325], [0.0, 0.0, 0.5]]), np.array([[1.0, 0.0, 0.0]] * 2))
    f = candidate_features(surface, grasp, cfg)
    assert f.grid.shape == (1, 4, *cfg.shape) == (1, 4, 18, 24, 12)
    occupied = np.argwhere(f.grid[0, 0] > 0)
    # x = -0.0125 -> cell (0.07 - 0.0125) / 0.005 = 11.5 -> 11; y = 0.0325 -> 18.5; z = 0.0025 -> 6.5; the
    # far point is outside the grid
    np.testing.assert_array_equal(occupied, [[11, 18, 6]])
    assert f.grid[0, 0, 11, 18, 6] == pytest.approx(np.log(2.0))
    np.testing.assert_allclose(f.grid[0, 1:, 11, 18, 6], [0.0, 1.0, 0.0], atol=1e-6)  # normal +x = closing axis
    np.testing.assert_allclose(f.scalars[0, :2], [0.07, 0.02], atol=1e-7)
    assert f.scalars[0, 2] == -1.0  # one point: no observed contact pair


def test_the_observed_contacts_friction_is_a_feature():
    f = candidate_features(_block_surface(np.random.default_rng(1)), _down_grasp(), RankerConfig())
    assert f.scalars[0, 2] == pytest.approx(0.1)
    # the side faces at +-2 cm along the closing axis have normals pointing out of the block (+-y);
    # the top's face the palm (-x)
    normal_y = f.grid[0, 2]
    assert normal_y[:, 12:].sum() > 1.0 and normal_y[:, :12].sum() < -1.0
    assert f.grid[0, 1].sum() < -1.0


def test_a_half_turn_about_the_approach_is_one_of_the_symmetry_copies():
    rng = np.random.default_rng(2)
    surface = ObservedSurface(rng.uniform(-0.05, 0.05, (3000, 3)) + [0, 0, 0.04], _unit(rng.normal(size=(3000, 3))))
    grasp = _down_grasp()
    turned = GraspSet.create(score=[1.0], width=[0.07], rotation=(grasp.rotation[0] @ np.diag([1.0, -1.0, -1.0]))[None],
                             translation=grasp.translation, depth=0.02)
    cfg = RankerConfig()
    copies = symmetric_views(candidate_features(surface, grasp, cfg))
    expected = candidate_features(surface, turned, cfg)
    assert len(copies) == 4
    np.testing.assert_allclose(copies[3].grid, expected.grid, atol=1e-6)
    np.testing.assert_allclose(copies[0].grid, candidate_features(surface, grasp, cfg).grid)
    assert not np.allclose(copies[1].grid, copies[0].grid)


def test_no_grasps_and_no_points_give_empty_or_blank_features():
    cfg = RankerConfig()
    assert len(candidate_features(_block_surface(np.random.default_rng(3)), GraspSet.empty(), cfg)) == 0
    blank = candidate_features(ObservedSurface(np.zeros((0, 3)), np.zeros((0, 3))), _down_grasp(), cfg)
    assert not blank.grid.any() and blank.scalars[0, 2] == -1.0


def test_top1_rate_takes_each_groups_most_probable_candidate():
    p = np.array([0.9, 0.1, 0.2, 0.8, 0.5])
    held = np.array([False, True, True, False, True])
    group = np.array([0, 0, 1, 1, 2])
    assert top1_rate(p, held, group) == pytest.approx(1 / 3)
    assert top1_rate(-p, held, group) == pytest.approx(1.0)


def test_ranking_summary_counts_first_choices_thresholds_and_calibration_bins():
    p = np.array([0.95, 0.2, 0.4, 0.7, 0.5, 0.85])
    held = np.array([True, False, False, True, False, True])
    group = np.array([0, 0, 1, 1, 2, 2])  # first choices: 0.95 (holds), 0.7 (holds), 0.85 (holds)
    s = ranking_summary(p, held, group, thresholds=(0.8, 0.9))
    assert s["cycles"] == 3 and s["top1"] == 1.0 and s["first_held"].tolist() == [True, True, True]
    assert s["thresholds"] == [{"t": 0.8, "share": pytest.approx(2 / 3), "held": 1.0},
                               {"t": 0.9, "share": pytest.approx(1 / 3), "held": 1.0}]
    expected_loss = -np.mean(np.log(np.where(held, p, 1 - p) + 1e-6))
    assert s["log_loss"] == pytest.approx(expected_loss)
    bins = {(row["low"], row["high"]): (row["candidates"], row["held"]) for row in s["calibration"]}
    assert bins[(0.0, 0.3)] == (1, 0.0) and bins[(0.3, 0.5)] == (1, 0.0)
    assert bins[(0.5, 0.8)] == (2, 0.5) and bins[(0.8, 0.9)] == (1, 1.0) and bins[(0.9, 1.0)] == (1, 1.0)
    assert ranking_summary(np.array([1.0]), np.array([True]), np.array([0]))["calibration"][-1]["candidates"] == 1


def test_the_symmetric_probability_is_the_same_for_every_copy():
    rng = np.random.default_rng(5)
    surface = _block_surface(rng)
    grasps = GraspSet.concatenate([_down_grasp(w) for w in (0.04, 0.06, 0.08)])
    ranker = GraspRanker.create(SMALL, seed=1)
    copies = symmetric_views(candidate_features(surface, grasps, SMALL))
    plain = [ranker.probability_of(c) for c in copies]
    assert not np.allclose(plain[0], plain[1])  # a random net is not symmetric by itself
    averaged = [ranker.probability_of(c, symmetric=True) for c in copies]
    for a in averaged[1:]:
        np.testing.assert_allclose(a, averaged[0], atol=1e-6)
    np.testing.assert_allclose(averaged[0], np.mean(plain, axis=0), atol=1e-12)


def test_a_ranker_learns_which_candidates_hold_and_round_trips(tmp_path):
    # Held = the block's side faces lie between the fingers (the wide opening), not the narrow one.
    rng = np.random.default_rng(4)
    surface = _block_surface(rng)
    feats, held, group = [], [], []
    for g in range(40):
        width = rng.uniform(0.03, 0.08, 6)
        grasps = GraspSet.concatenate([_down_grasp(w) for w in width])
        feats.append(candidate_features(surface, grasps, SMALL))
        held.append(width > 0.05)
        group.append(np.full(6, g))
    from estimator.ranker import RankerFeatures

    features = RankerFeatures.concatenate(feats, SMALL)
    held, group = np.concatenate(held), np.concatenate(group)
    result = train_ranker(features, held, group, config=SMALL, val_groups=np.arange(30, 40), epochs=15, seed=0)
    assert [r["epoch"] for r in result.history] == list(range(1, 16))
    assert result.history[-1]["train_loss"] < result.history[0]["train_loss"]
    p = result.ranker.probability_of(features)
    assert top1_rate(p, held, group) == 1.0
    path = result.ranker.save(tmp_path / "ranker.pt")
    loaded = load_ranker(path)
    assert loaded.config == SMALL
    np.testing.assert_allclose(loaded.probability_of(features), p, atol=1e-6)

    # Fine-tuning starts from the given weights (epoch 0 is the start as it is), leaves it unchanged,
    # and keeps the start when no epoch beats it.
    start = {k: v.clone() for k, v in loaded.net.state_dict().items()}
    tuned = train_ranker(features, ~held, group, config=SMALL, val_groups=np.arange(30, 40), epochs=1, lr=1e-4,
                         init=loaded)
    assert [r["epoch"] for r in tuned.history] == [0, 1] and "train_loss" not in tuned.history[0]
    assert tuned.history[0]["val_top1"] == 0.0  # the flipped labels: the start picks the wrong one everywhere
    assert all(torch.equal(v, start[k]) for k, v in loaded.net.state_dict().items())
    assert tuned.history[1]["val_top1"] == 0.0  # one slow epoch does not undo it, so the start is kept
    np.testing.assert_allclose(tuned.ranker.probability_of(features), p, atol=1e-6)
    with pytest.raises(ConfigError, match="init"):
        train_ranker(features, held, group, config=RankerConfig(voxel_m=0.01, width=8),
                     val_groups=np.arange(30, 40), epochs=1, init=loaded)


def test_bad_ranker_files_are_refused(tmp_path):
    with pytest.raises(FileNotFoundError, match="no checkpoint at"):
        load_ranker(tmp_path / "missing.pt")
    (tmp_path / "junk.pt").write_bytes(b"not a checkpoint")
    with pytest.raises(CheckpointError, match="cannot read"):
        load_ranker(tmp_path / "junk.pt")
    torch.save({"format": "something-else"}, tmp_path / "foreign.pt")
    with pytest.raises(CheckpointError, match="not a crossgrasp-ranker-1"):
        load_ranker(tmp_path / "foreign.pt")
    ranker = GraspRanker.create(SMALL)
    with torch.no_grad():
        next(ranker.net.parameters()).fill_(float("nan"))
    with pytest.raises(CheckpointError, match="NaN or inf"):
        ranker.save(tmp_path / "nan.pt")
    assert not (tmp_path / "nan.pt").exists()


def test_a_grid_too_small_is_a_config_error():
    from estimator.config import ConfigError

    with pytest.raises(ConfigError, match="voxel_m"):
        RankerConfig(voxel_m=0.02)


def _unit(v: np.ndarray) -> np.ndarray:
    return v / np.linalg.norm(v, axis=1, keepdims=True)
