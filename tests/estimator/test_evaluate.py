"""GraspNet AP maths and the evaluator on synthetic frames."""

import numpy as np

from estimator.evaluate import EvalConfig, FrameResult, SplitResult, frame_precision, table_points


def test_precision_at_k_uses_denominator_k():
    mu = np.array([0.2, -1.0, 0.6, 1.2])  # sorted by predicted score
    acc = frame_precision(mu, top_k=5, frictions=(0.2, 0.6, 1.2))
    expected = np.array([
        [1 / 1, 1 / 1, 1 / 1],
        [1 / 2, 1 / 2, 1 / 2],
        [1 / 3, 2 / 3, 2 / 3],
        [1 / 4, 2 / 4, 3 / 4],
        [1 / 5, 2 / 5, 3 / 5],
    ])
    np.testing.assert_allclose(acc, expected)


def test_empty_frame_scores_zero():
    assert not frame_precision(np.zeros(0), 50, (0.2, 0.4)).any()


def test_ap_columns():
    acc = np.zeros((50, 6))
    acc[:, 3] = 1.0  # only mu = 0.8 succeeds
    split = SplitResult("s", [FrameResult(0, 0, acc, np.zeros(0), 0, 0, 0, 0)])
    assert split.ap == 1 / 6
    assert split.ap_at(0.8) == 1.0
    assert split.ap_at(0.4) == 0.0


def test_table_grid_matches_graspnet():
    pts = table_points(EvalConfig())
    assert pts.shape == (125 * 125 * 6, 3)
    np.testing.assert_allclose(pts.min(axis=0), [-0.5, -0.5, -0.05])
    np.testing.assert_allclose(pts.max(axis=0), [0.5, 0.5, 0.0], atol=1e-12)
