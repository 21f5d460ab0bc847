"""Build the estimator named by the app config (learned checkpoint or model-free sampler)."""

from __future__ import annotations

from estimator.gripper import GripperConfig
from robot_app.app_config import EstimatorSpec
from robot_app.clutter import GraspPredictor

__all__ = ["make_estimator"]


def make_estimator(spec: EstimatorSpec, gripper: GripperConfig) -> GraspPredictor:
    """The estimator of ``spec``; torch is imported only for ``learned``."""
    if spec.type == "model_free":
        from estimator.model_free import ModelFreeConfig, ModelFreeEstimator

        return ModelFreeEstimator(gripper, ModelFreeConfig(max_grasps=spec.max_grasps, seed=spec.seed))
    import estimator

    if not spec.checkpoint.exists():
        raise FileNotFoundError(f"estimator checkpoint not found: {spec.checkpoint}")
    return estimator.load(spec.checkpoint, device=spec.device)
