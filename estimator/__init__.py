"""crossgrasp estimator: cross-view 6-DoF grasp estimation.

The public surface is small and imported lazily, so ``import estimator`` (and
``estimator.geometry`` etc., which the robot app uses) does not import torch::

    import estimator

    est = estimator.load("runs/cpu_small/best.pt", device="cpu")  # a GraspEstimator
    grasps = est.predict(ref_points, aux_points, T_ref_aux)        # GraspSet, ref camera frame

    cfg = estimator.load_estimator_config("configs/estimator/cpu_small.yaml")
    est = estimator.GraspEstimator.from_config(cfg, seed=0)       # random weights
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from estimator.inference import GraspEstimator, load, load_estimator
    from estimator.model.config import EstimatorConfig, load_estimator_config

__all__ = ["EstimatorConfig", "GraspEstimator", "load", "load_estimator", "load_estimator_config"]

_LAZY = {
    "EstimatorConfig": "estimator.model.config",
    "load_estimator_config": "estimator.model.config",
    "GraspEstimator": "estimator.inference",
    "load": "estimator.inference",
    "load_estimator": "estimator.inference",
}


def __getattr__(name: str) -> Any:
    if name in _LAZY:
        return getattr(importlib.import_module(_LAZY[name]), name)
    raise AttributeError(f"module 'estimator' has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(__all__))
