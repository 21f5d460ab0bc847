"""RealSense-like depth noise for rendered z-depth images.

The model, applied in this order to a clean z-depth image ``z`` [m] (0 = no return):

1. per-frame multiplicative scale ``z *= s``, ``s ~ Gamma(k, 1/k)`` (mean 1, std 1/sqrt(k)):
   Dex-Net 2.0 / GIGA's "dex" noise draws one scalar per image (a depth-scale error);
2. with probability ``gp_probability``, smooth Gaussian-process-like noise: i.i.d. N(0, gp_sigma)
   on a grid ``gp_downsample`` times coarser, bicubically upsampled, added to valid pixels (GIGA);
3. per-pixel stereo noise with the RealSense depth-error law sigma(z) = z^2 * subpixel / (f * B)
   (Intel: depth RMS error grows with z^2 over focal length times baseline);
4. edge dropout: pixels at depth discontinuities (a 4-neighbour differs by more than
   ``edge_threshold_m``, or is a no-return pixel) are zeroed with ``edge_dropout_probability``,
   after dilating the edge mask to ``edge_width_px``;
5. quantisation to ``quantization_m`` (1 mm, the uint16 millimetre output of a D435) and
   invalid range: depths outside [min_range_m, max_range_m] become 0.

Defaults model a D435 at VGA (baseline 50 mm, depth focal ~430 px at 848x480, subpixel RMS 0.08,
min-Z ~0.17 m); ``configs/world/noise_d435.yaml`` holds them and ``configs/world/noise_dex.yaml``
reproduces GIGA's "dex" setting (k = 1000, GP sigma 5 mm with probability 0.5, nothing else).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np
from numpy.typing import NDArray

from estimator.config import check, load_config

__all__ = ["DepthNoiseConfig", "apply_depth_noise", "load_noise_config"]


@dataclass(frozen=True)
class DepthNoiseConfig:
    """Parameters of the depth noise model (module docstring).

    Attributes:
        gamma_shape: shape k of the per-frame multiplicative Gamma(k, 1/k) scale; null = off.
        gp_sigma_m: std of the smooth noise [m]; 0 = off.
        gp_probability: probability that a frame gets the smooth noise.
        gp_downsample: the smooth noise grid is this many times coarser than the image.
        stereo_baseline_m: stereo baseline B [m].
        stereo_focal_px: focal length f of the depth imager [px].
        subpixel_rms: disparity RMS error [px]; 0 = no per-pixel noise.
        edge_threshold_m: depth jump to a neighbour that marks an edge pixel [m].
        edge_dropout_probability: probability that an edge pixel returns no depth.
        edge_width_px: edge mask width after dilation [px] (>= 1).
        min_range_m, max_range_m: valid depth range [m]; outside -> 0.
        quantization_m: output step [m] (D435: 1 mm); 0 = none.
    """

    gamma_shape: float | None = 10000.0
    gp_sigma_m: float = 0.001
    gp_probability: float = 1.0
    gp_downsample: int = 4
    stereo_baseline_m: float = 0.050
    stereo_focal_px: float = 430.0
    subpixel_rms: float = 0.08
    edge_threshold_m: float = 0.01
    edge_dropout_probability: float = 0.5
    edge_width_px: int = 1
    min_range_m: float = 0.17
    max_range_m: float = 4.0
    quantization_m: float = 0.001

    def __post_init__(self) -> None:
        check(self.gamma_shape is None or self.gamma_shape > 0, "gamma_shape",
              f"must be > 0 or null, got {self.gamma_shape}")
        check(self.gp_sigma_m >= 0, "gp_sigma_m", f"must be >= 0, got {self.gp_sigma_m}")
        check(0 <= self.gp_probability <= 1, "gp_probability", f"must be in [0, 1], got {self.gp_probability}")
        check(self.gp_downsample >= 1, "gp_downsample", f"must be >= 1, got {self.gp_downsample}")
        check(self.stereo_baseline_m > 0, "stereo_baseline_m", f"must be > 0, got {self.stereo_baseline_m}")
        check(self.stereo_focal_px > 0, "stereo_focal_px", f"must be > 0, got {self.stereo_focal_px}")
        check(self.subpixel_rms >= 0, "subpixel_rms", f"must be >= 0, got {self.subpixel_rms}")
        check(self.edge_threshold_m > 0, "edge_threshold_m", f"must be > 0, got {self.edge_threshold_m}")
        check(0 <= self.edge_dropout_probability <= 1, "edge_dropout_probability",
              f"must be in [0, 1], got {self.edge_dropout_probability}")
        check(self.edge_width_px >= 1, "edge_width_px", f"must be >= 1, got {self.edge_width_px}")
        check(0 <= self.min_range_m < self.max_range_m, "min_range_m",
              f"need 0 <= min_range_m < max_range_m, got {self.min_range_m}, {self.max_range_m}")
        check(0 <= self.quantization_m <= 0.01, "quantization_m", f"must be in [0, 0.01], got {self.quantization_m}")

    def stereo_sigma_m(self, depth_m: NDArray[np.floating] | float) -> NDArray[np.float64]:
        """Per-pixel depth noise std [m] at depth(s) ``depth_m``: z^2 * subpixel / (f * B)."""
        z = np.asarray(depth_m, dtype=np.float64)
        return z * z * self.subpixel_rms / (self.stereo_focal_px * self.stereo_baseline_m)


def load_noise_config(path: str | Path) -> DepthNoiseConfig:
    """Load a noise YAML (``configs/world/noise_*.yaml``)."""
    return load_config(path, DepthNoiseConfig)


def _edge_mask(depth: NDArray[np.float32], threshold: float, width_px: int) -> NDArray[np.bool_]:
    valid = depth > 0
    edge = np.zeros(depth.shape, dtype=bool)
    for axis in (0, 1):
        jump = np.abs(np.diff(depth, axis=axis)) > threshold
        jump |= np.diff(valid, axis=axis)  # a neighbour without return is an edge too
        lo = [slice(None)] * 2
        hi = [slice(None)] * 2
        lo[axis] = slice(None, -1)
        hi[axis] = slice(1, None)
        edge[tuple(lo)] |= jump
        edge[tuple(hi)] |= jump
    if width_px > 1:
        edge = cv2.dilate(edge.astype(np.uint8), np.ones((width_px, width_px), np.uint8)).astype(bool)
    return edge & valid


def apply_depth_noise(
    depth_m: NDArray[np.floating], config: DepthNoiseConfig, rng: np.random.Generator
) -> NDArray[np.float32]:
    """Noisy copy (H, W) float32 [m] of a clean z-depth image (0 = no return stays 0)."""
    if depth_m.ndim != 2:
        raise ValueError(f"depth image must be (H, W), got shape {depth_m.shape}")
    z = np.asarray(depth_m, dtype=np.float32)
    valid = z > 0
    out = z.copy()
    if config.gamma_shape is not None:
        out *= np.float32(rng.gamma(config.gamma_shape, 1.0 / config.gamma_shape))
    if config.gp_sigma_m > 0 and rng.random() < config.gp_probability:
        h, w = z.shape
        f = config.gp_downsample
        coarse = rng.normal(0.0, config.gp_sigma_m, size=(max(1, h // f), max(1, w // f))).astype(np.float32)
        out += cv2.resize(coarse, (w, h), interpolation=cv2.INTER_CUBIC)
    if config.subpixel_rms > 0:
        out += config.stereo_sigma_m(z).astype(np.float32) * rng.standard_normal(z.shape, dtype=np.float32)
    if config.edge_dropout_probability > 0:
        edge = _edge_mask(z, config.edge_threshold_m, config.edge_width_px)
        valid &= ~(edge & (rng.random(z.shape, dtype=np.float32) < config.edge_dropout_probability))
    if config.quantization_m > 0:
        out = np.round(out / config.quantization_m) * np.float32(config.quantization_m)
    valid &= (out >= config.min_range_m) & (out <= config.max_range_m)
    return np.where(valid, out, 0.0).astype(np.float32)
