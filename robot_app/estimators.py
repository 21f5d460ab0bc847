"""Build the estimator named by the app config (learned checkpoint, model-free sampler, or both)."""

from __future__ import annotations

from concurrent.futures import ThreadPoolExecutor

from numpy.typing import NDArray
from threadpoolctl import threadpool_limits

from estimator.grasp import GraspSet
from estimator.gripper import GripperConfig
from robot_app.app_config import EstimatorSpec
from robot_app.clutter import GraspPredictor

__all__ = ["HybridEstimator", "SingleThreaded", "make_estimator"]


class HybridEstimator:
    """The grasps of two estimators in one list, each keeping its own score (``estimator.type: hybrid``).

    The learned network and the model-free sampler propose grasps on different objects: planning only
    what the mock would hold, ``cpu_small_topdown.pt`` reaches 61 % of the objects of seeds 10-29 and
    the sampler 62 %, both together 71 %.  Both run at once, in two threads (torch and most of the
    sampler's numpy work release the GIL), each with one thread in the native pools below it (OpenBLAS,
    and the OpenMP that torch runs on): nested pools oversubscribe the cores and spin.  On 17 recorded mock
    cycles on 2 cores each part takes about 0.28 s alone on one core and the hybrid 0.41-0.42 s per call;
    the sampler in a worker process instead (its own GIL) took 0.47-0.49 s: the two cores do not run two
    such jobs at twice the speed, and the clouds cost a copy each way.
    """

    def __init__(self, first: GraspPredictor, second: GraspPredictor) -> None:
        self.parts = (first, second)
        self.name = f"{first.name}+{second.name}"

    def predict(self, ref: NDArray, aux: NDArray | None = None, T_ref_aux: NDArray | None = None) -> GraspSet:
        # OpenBLAS's thread count is one per process, so it is set here, around both parts; OpenMP's is
        # per thread, so each worker sets its own.  The workers live for one call (starting two
        # threads costs well under a millisecond), so no pool outlives the estimator.
        with threadpool_limits(1, user_api="blas"), ThreadPoolExecutor(2, thread_name_prefix="estimate") as pool:
            jobs = [pool.submit(_one_openmp_thread, p, ref, aux, T_ref_aux) for p in self.parts]
            return GraspSet.concatenate([job.result() for job in jobs])


class SingleThreaded:
    """An estimator whose calls run with one thread in each native pool (OpenBLAS, torch's OpenMP):
    how ``estimator.type: learned`` runs the network.

    The cpu_small networks gain nothing from a second thread, and a spare one spin-waits on a core
    that another process needs.  On 2 cores, ``python benchmarks/app.py --seeds 30-33 --checkpoint
    checkpoints/cpu_small_crossview.pt`` estimated in 0.365 and 0.364 s per cycle with torch's
    default 2 threads and 0.328 and 0.381 s with one, taking turns (2026-12-24, the same runs seed
    for seed); with a second such benchmark on the cores, 5.5-6.3 s with 2 threads and 0.51 s with one.
    """

    def __init__(self, inner: GraspPredictor) -> None:
        self.inner = inner
        self.name = inner.name

    def predict(self, ref: NDArray, aux: NDArray | None = None, T_ref_aux: NDArray | None = None) -> GraspSet:
        with threadpool_limits(1):
            return self.inner.predict(ref, aux, T_ref_aux)


def _one_openmp_thread(part: GraspPredictor, ref: NDArray, aux: NDArray | None, T_ref_aux: NDArray | None) -> GraspSet:
    with threadpool_limits(1, user_api="openmp"):
        return part.predict(ref, aux, T_ref_aux)


def _model_free(spec: EstimatorSpec, gripper: GripperConfig) -> GraspPredictor:
    from estimator.model_free import ModelFreeConfig, ModelFreeEstimator

    return ModelFreeEstimator(gripper, ModelFreeConfig(max_grasps=spec.max_grasps, seed=spec.seed))


def make_estimator(spec: EstimatorSpec, gripper: GripperConfig) -> GraspPredictor:
    """The estimator of ``spec``; torch is imported only for ``learned`` and ``hybrid``."""
    if spec.type == "model_free":
        return _model_free(spec, gripper)
    import estimator

    if not spec.checkpoint.exists():
        raise FileNotFoundError(f"estimator checkpoint not found: {spec.checkpoint}")
    learned = estimator.load(spec.checkpoint, device=spec.device)
    return SingleThreaded(learned) if spec.type == "learned" else HybridEstimator(learned, _model_free(spec, gripper))
