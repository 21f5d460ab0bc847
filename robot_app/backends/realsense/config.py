"""Typed config of the Intel RealSense D435 backend (streams, post-processing, timeouts, reconnects).

Example YAML (every key optional; the values shown are the defaults)::

    serial: null            # first device found
    width: 640              # colour stream [px]
    height: 480
    fps: 30                 # both streams
    depth_width: 848        # Intel's optimal D435 depth resolution
    depth_height: 480
    align_to_color: true
    filters:
      decimation: {enabled: true, magnitude: 2}
      spatial: {enabled: true, magnitude: 2, smooth_alpha: 0.5, smooth_delta: 20, holes_fill: 0}
      temporal: {enabled: false, smooth_alpha: 0.4, smooth_delta: 20, persistency: 3}
      hole_filling: {enabled: false, mode: farthest_from_around}
    warmup_frames: 15
    frame_timeout_s: 5.0
    reconnect_attempts: 3
    reconnect_backoff_s: 0.5

Load it with ``load_config(path, RealSenseConfig)`` (``estimator.config``).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal

from estimator.config import check

__all__ = [
    "COLOR_MODES",
    "DEPTH_MODES",
    "DecimationFilterConfig",
    "FilterChainConfig",
    "HoleFillingFilterConfig",
    "RealSenseConfig",
    "SpatialFilterConfig",
    "TemporalFilterConfig",
]

# The D435's main stream modes, (width, height) -> frame rates [Hz], from the D400-series datasheet.
# librealsense still checks the exact mode against the device at connect().
_FAST = (6, 15, 30, 60, 90)
DEPTH_MODES: dict[tuple[int, int], tuple[int, ...]] = {
    (1280, 720): (6, 15, 30),
    (848, 480): _FAST,
    (640, 480): _FAST,
    (640, 360): _FAST,
    (480, 270): _FAST,
    (424, 240): _FAST,
}
COLOR_MODES: dict[tuple[int, int], tuple[int, ...]] = {
    (1920, 1080): (6, 15, 30),
    (1280, 720): (6, 15, 30),
    (960, 540): (6, 15, 30, 60),
    (848, 480): (6, 15, 30, 60),
    (640, 480): (6, 15, 30, 60),
    (640, 360): (6, 15, 30, 60),
    (424, 240): (6, 15, 30, 60),
}


def _check_mode(modes: dict[tuple[int, int], tuple[int, ...]], size: tuple[int, int], fps: int, key: str) -> None:
    sizes = ", ".join(f"{w}x{h}" for w, h in modes)
    check(size in modes, key, f"unsupported size {size[0]}x{size[1]} (D435 supports {sizes})")
    rates = modes[size]
    check(fps in rates, "fps", f"{fps} Hz is not offered at {size[0]}x{size[1]} (choose one of {list(rates)})")


# Parameter ranges below are librealsense 2.59's option ranges (get_option_range); the defaults are
# those of librealsense's post-processing-filters documentation.
@dataclass(frozen=True)
class DecimationFilterConfig:
    """Sub-samples depth by ``magnitude`` (1..8) in each direction: faster, and fills small holes."""

    enabled: bool = True
    magnitude: int = 2

    def __post_init__(self) -> None:
        check(1 <= self.magnitude <= 8, "magnitude", f"must be in 1..8, got {self.magnitude}")


@dataclass(frozen=True)
class SpatialFilterConfig:
    """Edge-preserving smoothing.

    Attributes:
        magnitude: filter iterations, 1..5.
        smooth_alpha: weight of the current pixel, 0.25..1 (1 = no smoothing).
        smooth_delta: step size (in disparity units) above which an edge is kept, 1..50.
        holes_fill: in-filter hole filling radius code, 0 (off), 1..4 (2, 4, 8, 16 px), 5 (unlimited).
    """

    enabled: bool = True
    magnitude: int = 2
    smooth_alpha: float = 0.5
    smooth_delta: int = 20
    holes_fill: int = 0

    def __post_init__(self) -> None:
        check(1 <= self.magnitude <= 5, "magnitude", f"must be in 1..5, got {self.magnitude}")
        check(0.25 <= self.smooth_alpha <= 1.0, "smooth_alpha", f"must be in [0.25, 1], got {self.smooth_alpha}")
        check(1 <= self.smooth_delta <= 50, "smooth_delta", f"must be in 1..50, got {self.smooth_delta}")
        check(0 <= self.holes_fill <= 5, "holes_fill", f"must be in 0..5, got {self.holes_fill}")


@dataclass(frozen=True)
class TemporalFilterConfig:
    """Smoothing over the frames the camera has processed before.

    Off by default: the filter only sees the frames ``read()`` processes, so on a wrist camera the
    previous frame may come from another pose and would be smeared into this one.

    Attributes:
        smooth_alpha: weight of the current frame, 0..1.
        smooth_delta: step size (in disparity units) above which a pixel is not smoothed, 1..100.
        persistency: librealsense persistency code 0..8 (3 = valid in 2 of the last 4 frames).
    """

    enabled: bool = False
    smooth_alpha: float = 0.4
    smooth_delta: int = 20
    persistency: int = 3

    def __post_init__(self) -> None:
        check(0.0 <= self.smooth_alpha <= 1.0, "smooth_alpha", f"must be in [0, 1], got {self.smooth_alpha}")
        check(1 <= self.smooth_delta <= 100, "smooth_delta", f"must be in 1..100, got {self.smooth_delta}")
        check(0 <= self.persistency <= 8, "persistency", f"must be in 0..8, got {self.persistency}")


@dataclass(frozen=True)
class HoleFillingFilterConfig:
    """Fills invalid pixels from a neighbour.  Off by default: it invents surfaces a grasp could land on."""

    enabled: bool = False
    mode: Literal["fill_from_left", "farthest_from_around", "nearest_from_around"] = "farthest_from_around"


@dataclass(frozen=True)
class FilterChainConfig:
    """The depth post-processing chain, always run in librealsense's documented order.

    decimation -> to disparity -> spatial -> temporal -> to depth -> hole filling; the disparity
    transforms are inserted only when spatial or temporal filtering is on.
    """

    decimation: DecimationFilterConfig = field(default_factory=DecimationFilterConfig)
    spatial: SpatialFilterConfig = field(default_factory=SpatialFilterConfig)
    temporal: TemporalFilterConfig = field(default_factory=TemporalFilterConfig)
    hole_filling: HoleFillingFilterConfig = field(default_factory=HoleFillingFilterConfig)

    @classmethod
    def disabled(cls) -> FilterChainConfig:
        """A chain that leaves depth untouched."""
        return cls(
            DecimationFilterConfig(enabled=False),
            SpatialFilterConfig(enabled=False),
            TemporalFilterConfig(enabled=False),
            HoleFillingFilterConfig(enabled=False),
        )


@dataclass(frozen=True)
class RealSenseConfig:
    """One RealSense D435: device, streams, post-processing, timeouts and reconnect policy.

    Attributes:
        serial: device serial number; None opens the first device found.
        width, height: colour stream size [px].
        fps: frame rate of both streams [Hz].
        depth_width, depth_height: depth stream size [px].
        align_to_color: True aligns depth to the colour image (frames then have the colour
            intrinsics); False aligns colour to the (post-processed) depth image instead.
        filters: depth post-processing chain.
        warmup_frames: frames read and dropped by ``connect()`` (auto-exposure settling; >= 1, since
            connect() also proves with them that frames arrive).
        frame_timeout_s: wait for one frame during warm-up, and ``read()``'s default [s].
        reconnect_attempts: extra tries after a failed open (connect, reconnect); 0 = none.
        reconnect_backoff_s: wait before the first retry [s]; doubles on each further retry.
    """

    serial: str | None = None
    width: int = 640
    height: int = 480
    fps: int = 30
    depth_width: int = 848
    depth_height: int = 480
    align_to_color: bool = True
    filters: FilterChainConfig = field(default_factory=FilterChainConfig)
    warmup_frames: int = 15
    frame_timeout_s: float = 5.0
    reconnect_attempts: int = 3
    reconnect_backoff_s: float = 0.5

    def __post_init__(self) -> None:
        check(self.serial is None or self.serial.strip() != "", "serial", "must be null or a serial number")
        _check_mode(COLOR_MODES, (self.width, self.height), self.fps, "width")
        _check_mode(DEPTH_MODES, (self.depth_width, self.depth_height), self.fps, "depth_width")
        check(1 <= self.warmup_frames <= 300, "warmup_frames", f"must be in 1..300, got {self.warmup_frames}")
        check(0 < self.frame_timeout_s <= 60, "frame_timeout_s", f"must be in (0, 60], got {self.frame_timeout_s}")
        check(
            0 <= self.reconnect_attempts <= 10,
            "reconnect_attempts",
            f"must be in 0..10, got {self.reconnect_attempts}",
        )
        check(
            0 <= self.reconnect_backoff_s <= 10,
            "reconnect_backoff_s",
            f"must be in [0, 10], got {self.reconnect_backoff_s}",
        )
