"""Render a planar texture (e.g. a ChArUco board image) into a pinhole camera, with its depth.

The plane frame: the texture lies in z = 0, texture pixel (u, v) (column, row) covers plane coordinates
[u, u+1) * pitch_x by [v, v+1) * pitch_y with pitch = size_m / texture size, and the visible (printed)
side faces -z.  This is the OpenCV ChArUco board frame when the texture is the board image without margin.
Camera: OpenCV convention (x right, y down, z forward), pixel centres at integer coordinates.

Colour goes through one homography (``cv2.warpPerspective``) on a supersampled grid, averaged down, so
edges are anti-aliased; depth is the exact ray-plane intersection.  The result is composited by depth onto
an optional background (the mock camera passes its scene render), then blurred and given pixel noise.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = ["PlaneRender", "render_plane_texture"]

_NEAR_M = 1e-3
# Texture pixels per supersampled image pixel above which the texture is area-downsampled first, so that
# bilinear sampling does not alias fine marker cells.
_MAX_MINIFICATION = 1.5


@dataclass(frozen=True)
class PlaneRender:
    """A rendered frame.

    Attributes:
        color: (H, W, 3) uint8 RGB, composited onto the background, blurred and noised.
        depth_m: (H, W) float32 z-depth [m] of the composite; 0 where nothing was hit.
        coverage: (H, W) float32 in [0, 1], the fraction of each pixel covered by the visible plane.
    """

    color: NDArray[np.uint8]
    depth_m: NDArray[np.float32]
    coverage: NDArray[np.float32]


def _texture_to_plane(shape: tuple[int, int], size_m: tuple[float, float]) -> NDArray[np.float64]:
    """(3, 3) map from texture pixel coordinates (centres at integers) to plane (x, y, 1) [m]."""
    h, w = shape
    px, py = size_m[0] / w, size_m[1] / h
    return np.array([[px, 0.0, 0.5 * px], [0.0, py, 0.5 * py], [0.0, 0.0, 1.0]])


def render_plane_texture(
    texture: ArrayLike,
    size_m: tuple[float, float],
    T_camera_plane: ArrayLike,
    K: ArrayLike,
    image_size: tuple[int, int],
    *,
    background_color: ArrayLike | None = None,
    background_depth_m: ArrayLike | None = None,
    occlusion_margin_m: float = 0.03,
    blur_sigma_px: float = 0.0,
    noise_std: float = 0.0,
    supersample: int = 2,
    rng: np.random.Generator | None = None,
) -> PlaneRender:
    """Render ``texture`` on its plane at ``T_camera_plane`` into the camera ``K`` of ``image_size``.

    Args:
        texture: (h, w) or (h, w, 3) uint8 image covering the plane rectangle ``size_m`` (width, height) [m].
        T_camera_plane: (4, 4) pose of the plane frame in the camera frame.
        K: (3, 3) camera matrix [px].
        image_size: (width, height) [px].
        background_color: (H, W, 3) uint8 RGB behind the plane; mid grey when None.
        background_depth_m: (H, W) depth of the background [m], 0 = nothing (infinitely far); None = all 0.
        occlusion_margin_m: the background hides the plane only where it is nearer by more than this [m], so
            the depth noise of a background render does not punch holes into a board lying on its table (a
            D435-like per-frame depth scale error alone reaches 1.5 cm at 0.5 m).  Pass the noise-free
            background depth for an exact test.
        blur_sigma_px: Gaussian blur of the final colour image (defocus / optics) [px]; 0 = none.
        noise_std: standard deviation of additive Gaussian colour noise [grey levels]; needs ``rng`` when > 0.
        supersample: colour samples per pixel along each axis (anti-aliasing), >= 1.

    Raises:
        ValueError: malformed texture, size, pose, camera or background, or noise without a generator.
    """
    tex = _rgb_texture(texture)
    if len(size_m) != 2 or not all(s > 0 for s in size_m):
        raise ValueError(f"render_plane_texture: size_m must be two positive lengths [m], got {size_m}")
    T = np.asarray(T_camera_plane, dtype=np.float64)
    if T.shape != (4, 4) or not np.allclose(T[:3, :3] @ T[:3, :3].T, np.eye(3), atol=1e-6):
        raise ValueError("render_plane_texture: T_camera_plane must be a (4, 4) rigid transform")
    K = np.asarray(K, dtype=np.float64)
    if K.shape != (3, 3) or not (K[0, 0] > 0 and K[1, 1] > 0):
        raise ValueError(f"render_plane_texture: K must be a (3, 3) camera matrix with fx, fy > 0, got {K.tolist()}")
    width, height = (int(v) for v in image_size)
    if width <= 0 or height <= 0:
        raise ValueError(f"render_plane_texture: image_size must be positive, got {image_size}")
    if supersample < 1:
        raise ValueError(f"render_plane_texture: supersample must be >= 1, got {supersample}")
    if blur_sigma_px < 0 or noise_std < 0 or occlusion_margin_m < 0:
        raise ValueError(f"render_plane_texture: blur_sigma_px ({blur_sigma_px}), noise_std ({noise_std}) and "
                         f"occlusion_margin_m ({occlusion_margin_m}) must be >= 0")
    if noise_std > 0 and rng is None:
        raise ValueError("render_plane_texture: noise_std > 0 needs a numpy Generator (rng)")
    bg_color, bg_depth = _background(background_color, background_depth_m, width, height)

    R, t = T[:3, :3], T[:3, 3]
    normal = R[:, 2]
    # The printed side faces the plane's -z: it is visible when the camera centre lies at z < 0 of the plane.
    front_facing = float(normal @ t) > 0.0

    # Exact z-depth of the ray through each pixel centre: ray d = K^-1 (u, v, 1) has d_z = 1.
    u, v = np.meshgrid(np.arange(width, dtype=np.float64), np.arange(height, dtype=np.float64))
    rays = np.stack([(u - K[0, 2]) / K[0, 0], (v - K[1, 2]) / K[1, 1], np.ones_like(u)], axis=-1)
    denom = rays @ normal
    with np.errstate(divide="ignore", invalid="ignore"):
        plane_depth = np.where(np.abs(denom) > 1e-12, (normal @ t) / denom, -1.0)

    coverage = np.zeros((height, width), np.float32)
    plane_color = np.zeros((height, width, 3), np.float32)
    if front_facing:
        s = int(supersample)
        # Supersampled pixel k covers original pixel centre s*u + (s-1)/2.
        S = np.array([[s, 0.0, (s - 1) / 2.0], [0.0, s, (s - 1) / 2.0], [0.0, 0.0, 1.0]])
        H_img_plane = S @ K @ np.column_stack([R[:, 0], R[:, 1], t])
        H_img_tex = H_img_plane @ _texture_to_plane(tex.shape[:2], size_m)
        # Minification at the plane centre (texture px per image px); area-downsample the texture if large.
        centre = np.array([tex.shape[1] / 2.0, tex.shape[0] / 2.0, 1.0])
        J = _homography_jacobian(H_img_tex, centre)
        minification = 1.0 / np.sqrt(max(abs(np.linalg.det(J)), 1e-12))
        if minification > _MAX_MINIFICATION:
            f = minification / _MAX_MINIFICATION * 0.999
            small = (max(2, int(tex.shape[1] / f)), max(2, int(tex.shape[0] / f)))
            tex = cv2.resize(tex, small, interpolation=cv2.INTER_AREA)
            H_img_tex = H_img_plane @ _texture_to_plane(tex.shape[:2], size_m)
        ss_size = (width * s, height * s)
        warped = cv2.warpPerspective(tex.astype(np.float32), H_img_tex, ss_size, flags=cv2.INTER_LINEAR,
                                     borderMode=cv2.BORDER_CONSTANT, borderValue=(0, 0, 0))
        # The plane's own footprint, anti-aliased the same way: a constant image warped with zero border.
        ones = np.ones(tex.shape[:2], np.float32)
        mask = cv2.warpPerspective(ones, H_img_tex, ss_size, flags=cv2.INTER_LINEAR,
                                   borderMode=cv2.BORDER_CONSTANT, borderValue=0)
        if s > 1:
            warped = cv2.resize(warped, (width, height), interpolation=cv2.INTER_AREA)
            mask = cv2.resize(mask, (width, height), interpolation=cv2.INTER_AREA)
        # Rays that meet the plane behind the camera also map inside the texture under a homography.
        in_front = plane_depth > _NEAR_M
        occluded = (bg_depth > 0) & (bg_depth < plane_depth - occlusion_margin_m)
        coverage = np.where(in_front & ~occluded, np.clip(mask, 0.0, 1.0), 0.0).astype(np.float32)
        with np.errstate(divide="ignore", invalid="ignore"):
            plane_color = np.where(mask[..., None] > 1e-6, warped / np.maximum(mask[..., None], 1e-6), 0.0)

    alpha = coverage[..., None]
    color = alpha * plane_color + (1.0 - alpha) * bg_color.astype(np.float32)
    depth = np.where(coverage >= 0.5, plane_depth, bg_depth).astype(np.float32)
    if blur_sigma_px > 0:
        color = cv2.GaussianBlur(color, (0, 0), blur_sigma_px)
    if noise_std > 0:
        color = color + rng.normal(0.0, noise_std, color.shape)
    color = np.clip(np.rint(color), 0, 255).astype(np.uint8)
    return PlaneRender(color=color, depth_m=depth, coverage=coverage)


def _homography_jacobian(H: NDArray[np.float64], p: NDArray[np.float64]) -> NDArray[np.float64]:
    """(2, 2) derivative of the homography ``H`` at homogeneous point ``p`` (w = 1)."""
    q = H @ p
    return (H[:2, :2] * q[2] - np.outer(q[:2], H[2, :2])) / (q[2] * q[2])


def _rgb_texture(texture: ArrayLike) -> NDArray[np.uint8]:
    """(h, w) or (h, w, 3) uint8 -> (h, w, 3) uint8, or a ValueError."""
    tex = np.asarray(texture)
    if tex.dtype != np.uint8 or tex.ndim not in (2, 3) or (tex.ndim == 3 and tex.shape[2] != 3):
        raise ValueError(f"render_plane_texture: texture must be (h, w) or (h, w, 3) uint8, got {tex.dtype} "
                         f"{tex.shape}")
    if min(tex.shape[:2]) < 2:
        raise ValueError(f"render_plane_texture: texture must be at least 2 x 2 pixels, got {tex.shape}")
    return np.repeat(tex[:, :, None], 3, axis=2) if tex.ndim == 2 else tex


def _background(
    color: ArrayLike | None, depth_m: ArrayLike | None, width: int, height: int
) -> tuple[NDArray[np.uint8], NDArray[np.float32]]:
    """Checked background colour (H, W, 3) uint8 (mid grey by default) and depth (H, W) float32 (0 by default)."""
    if color is None:
        bg_color = np.full((height, width, 3), 128, np.uint8)
    else:
        bg_color = np.asarray(color)
        if bg_color.shape != (height, width, 3) or bg_color.dtype != np.uint8:
            raise ValueError(f"render_plane_texture: background_color must be ({height}, {width}, 3) uint8, got "
                             f"{bg_color.dtype} {bg_color.shape}")
    if depth_m is None:
        return bg_color, np.zeros((height, width), np.float32)
    bg_depth = np.asarray(depth_m, dtype=np.float32)
    if bg_depth.shape != (height, width):
        raise ValueError(f"render_plane_texture: background_depth_m must be ({height}, {width}), got {bg_depth.shape}")
    return bg_color, bg_depth
