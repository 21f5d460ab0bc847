"""robot_app.estimators: the hybrid estimator's merged proposals and its config, and the learned one's threads."""

from __future__ import annotations

import threading

import numpy as np
import pytest
import torch
from threadpoolctl import threadpool_info

from estimator.config import ConfigError
from estimator.geometry import viewpoint_to_rotation
from estimator.grasp import GraspSet
from robot_app.app_config import EstimatorSpec
from robot_app.estimators import HybridEstimator, SingleThreaded


class Fixed:
    """An estimator that returns ``n`` grasps with score ``score`` and records the thread it ran on."""

    def __init__(self, name: str, n: int, score: float) -> None:
        self.name, self.n, self.score, self.threads, self.seen = name, n, score, [], []

    def predict(self, ref, aux=None, T_ref_aux=None):
        self.threads.append(threading.get_ident())
        self.pools = _pool_threads()
        self.seen.append((ref, aux, T_ref_aux))
        R = viewpoint_to_rotation(np.tile([[0.0, 0.0, 1.0]], (self.n, 1)), np.zeros(self.n))
        return GraspSet.create(score=np.full(self.n, self.score), width=0.05, rotation=R,
                               translation=np.zeros((self.n, 3)), depth=0.02)


def _pool_threads() -> dict[str, set[int]]:
    """Thread counts of the native pools loaded (OpenBLAS, OpenMP), by kind."""
    out: dict[str, set[int]] = {}
    for pool in threadpool_info():
        out.setdefault(pool["user_api"], set()).add(pool["num_threads"])
    return out


def test_the_hybrid_runs_its_parts_with_single_threaded_native_pools_and_restores_them():
    torch.ones(1)  # torch's OpenMP is loaded
    before = _pool_threads()
    net, sampler = Fixed("net", 1, 0.4), Fixed("sampler", 1, 1.5)
    HybridEstimator(net, sampler).predict(np.zeros((10, 3)))
    for part in (net, sampler):
        assert part.pools == {"blas": {1}, "openmp": {1}}
    assert _pool_threads() == before


def test_a_single_threaded_estimator_runs_with_single_threaded_native_pools_and_restores_them():
    torch.ones(1)  # torch's OpenMP is loaded
    before = _pool_threads()
    net = Fixed("net", 2, 0.4)
    alone = SingleThreaded(net)
    ref, aux, T = np.zeros((10, 3)), np.ones((5, 3)), np.eye(4)
    np.testing.assert_array_equal(alone.predict(ref, aux, T).score, [0.4, 0.4])
    assert net.pools == {"blas": {1}, "openmp": {1}} and alone.name == "net"
    assert net.seen[0][0] is ref and net.seen[0][1] is aux and net.seen[0][2] is T
    assert _pool_threads() == before


def test_the_hybrid_returns_both_estimators_grasps_with_their_own_scores():
    net, sampler = Fixed("net", 2, 0.4), Fixed("sampler", 3, 1.5)
    hybrid = HybridEstimator(net, sampler)
    ref, aux, T = np.zeros((10, 3)), np.ones((5, 3)), np.eye(4)
    grasps = hybrid.predict(ref, aux, T)
    np.testing.assert_array_equal(grasps.score, [0.4, 0.4, 1.5, 1.5, 1.5])
    assert hybrid.name == "net+sampler"
    for part in (net, sampler):  # both got the same inputs, each on a worker thread
        assert part.seen[0][0] is ref and part.seen[0][1] is aux and part.seen[0][2] is T
        assert part.threads[0] != threading.get_ident()


def test_a_hybrid_estimator_needs_a_checkpoint():
    with pytest.raises(ConfigError, match="checkpoint: required when type is hybrid"):
        EstimatorSpec(type="hybrid")
