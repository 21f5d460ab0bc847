"""Intel RealSense D435 backend: ``RealSenseConfig`` and ``RealSenseCamera`` (pyrealsense2 is imported lazily)."""

from robot_app.backends.realsense.camera import RealSenseCamera, RealSenseDeviceInfo, find_cameras
from robot_app.backends.realsense.config import (
    DecimationFilterConfig,
    FilterChainConfig,
    HoleFillingFilterConfig,
    RealSenseConfig,
    SpatialFilterConfig,
    TemporalFilterConfig,
)

__all__ = [
    "DecimationFilterConfig",
    "FilterChainConfig",
    "HoleFillingFilterConfig",
    "RealSenseCamera",
    "RealSenseConfig",
    "RealSenseDeviceInfo",
    "SpatialFilterConfig",
    "TemporalFilterConfig",
    "find_cameras",
]
