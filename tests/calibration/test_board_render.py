"""sim.board_render: geometry of the rendered plane (colour placement, depth, visibility)."""

from __future__ import annotations

import numpy as np
import pytest

from estimator.geometry import make_transform, rot_x, rot_y
from sim.board_render import render_plane_texture

K = np.array([[500.0, 0.0, 160.0], [0.0, 500.0, 120.0], [0.0, 0.0, 1.0]])
SIZE = (320, 240)
BACK_TO_CAMERA = rot_x(np.pi)  # plane z towards the camera: its blank back side is what the camera sees


def _project(T: np.ndarray, p_plane: np.ndarray) -> np.ndarray:
    p = T[:3, :3] @ p_plane + T[:3, 3]
    return np.array([K[0, 0] * p[0] / p[2] + K[0, 2], K[1, 1] * p[1] / p[2] + K[1, 2]])


def _spot_texture() -> tuple[np.ndarray, tuple[float, float], np.ndarray]:
    """A black 200 x 100 mm texture with one white 10 x 10 mm square centred at (150, 30) mm."""
    tex = np.zeros((100, 200), np.uint8)  # 1 mm per pixel
    tex[25:35, 145:155] = 255
    return tex, (0.2, 0.1), np.array([0.150, 0.030, 0.0])


def test_front_facing_plane_depth_and_coverage():
    # Plane frame z pointing away from the camera (the printed side faces it), 0.5 m in front.
    T = make_transform(np.eye(3), (-0.1, -0.05, 0.5))
    tex = np.full((50, 100), 200, np.uint8)
    r = render_plane_texture(tex, (0.2, 0.1), T, K, SIZE)
    # The plane spans x in [-0.1, 0.1], y in [-0.05, 0.05] at z = 0.5: pixels 60..260 x 70..170.
    assert r.depth_m[120, 160] == pytest.approx(0.5, abs=1e-6)
    assert r.coverage[120, 160] == pytest.approx(1.0, abs=1e-6)
    assert r.coverage[120, 40] == 0.0 and r.depth_m[120, 40] == 0.0
    assert r.color[120, 160].tolist() == [200, 200, 200]
    assert r.color[5, 5].tolist() == [128, 128, 128]  # default background
    covered = r.coverage.sum()
    assert covered == pytest.approx(200 * 100, rel=0.01)


def test_spot_lands_where_the_pinhole_model_puts_it():
    tex, size, spot = _spot_texture()
    R = rot_x(np.radians(20.0)) @ rot_y(np.radians(-15.0))
    T = make_transform(R, np.array([0.0, 0.0, 0.45]) - R @ np.array([0.1, 0.05, 0.0]))
    black = np.zeros((SIZE[1], SIZE[0], 3), np.uint8)
    r = render_plane_texture(tex, size, T, K, SIZE, background_color=black, supersample=4)
    grey = r.color[..., 0].astype(np.float64)
    v, u = np.mgrid[0 : SIZE[1], 0 : SIZE[0]]
    centroid = np.array([(grey * u).sum(), (grey * v).sum()]) / grey.sum()
    # A small square's image centroid is its centre's projection up to perspective (well below 0.1 px here).
    assert np.linalg.norm(centroid - _project(T, spot)) < 0.1


def test_tilted_plane_depth_is_the_ray_intersection():
    R = rot_x(np.radians(30.0))
    T = make_transform(R, (-0.1, -0.05, 0.6))
    r = render_plane_texture(np.full((50, 100), 255, np.uint8), (0.2, 0.1), T, K, SIZE)
    n, d = R[:, 2], R[:, 2] @ T[:3, 3]
    for u, v in [(160, 120), (200, 140), (120, 110)]:
        ray = np.array([(u - K[0, 2]) / K[0, 0], (v - K[1, 2]) / K[1, 1], 1.0])
        if r.coverage[v, u] == 1.0:
            assert r.depth_m[v, u] == pytest.approx(d / (n @ ray), abs=1e-6)
    assert (r.coverage == 1.0).sum() > 1000


def test_back_side_and_plane_behind_camera_render_nothing():
    tex = np.full((50, 100), 255, np.uint8)
    back = make_transform(BACK_TO_CAMERA, (-0.1, 0.05, 0.5))
    behind = make_transform(np.eye(3), (-0.1, -0.05, -0.5))
    for T in (back, behind):
        r = render_plane_texture(tex, (0.2, 0.1), T, K, SIZE)
        assert r.coverage.max() == 0.0
        assert r.depth_m.max() == 0.0


def test_nearer_background_occludes_and_farther_is_covered():
    T = make_transform(np.eye(3), (-0.1, -0.05, 0.5))
    tex = np.full((50, 100), 255, np.uint8)
    bg_depth = np.full(SIZE[::-1], 0.8, np.float32)
    bg_depth[:, :160] = 0.3  # left half: an object in front of the plane
    bg = np.zeros((SIZE[1], SIZE[0], 3), np.uint8)
    r = render_plane_texture(tex, (0.2, 0.1), T, K, SIZE, background_color=bg, background_depth_m=bg_depth)
    assert r.depth_m[120, 100] == pytest.approx(0.3) and r.color[120, 100].tolist() == [0, 0, 0]
    assert r.depth_m[120, 200] == pytest.approx(0.5) and r.color[120, 200].tolist() == [255, 255, 255]
    assert r.depth_m[5, 200] == pytest.approx(0.8)


def test_noise_is_seeded_and_blur_spreads_edges():
    T = make_transform(np.eye(3), (-0.1, -0.05, 0.5))
    tex = np.full((50, 100), 255, np.uint8)
    a = render_plane_texture(tex, (0.2, 0.1), T, K, SIZE, noise_std=5.0, rng=np.random.default_rng(3))
    b = render_plane_texture(tex, (0.2, 0.1), T, K, SIZE, noise_std=5.0, rng=np.random.default_rng(3))
    assert np.array_equal(a.color, b.color)
    assert 3.0 < np.std(a.color[5:60, 5:50].astype(float)) < 7.0
    sharp = render_plane_texture(tex, (0.2, 0.1), T, K, SIZE)
    blurred = render_plane_texture(tex, (0.2, 0.1), T, K, SIZE, blur_sigma_px=2.0)
    # Just outside the plane's left edge (u = 60) the blur brings some white in.
    assert sharp.color[120, 57, 0] == 128 and blurred.color[120, 57, 0] > 135


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"texture": np.zeros((10, 10), np.float32)}, "uint8"),
        ({"size_m": (0.2, 0.0)}, "size_m"),
        ({"T_camera_plane": np.eye(3)}, "rigid"),
        ({"K": np.zeros((3, 3))}, "camera matrix"),
        ({"noise_std": 1.0}, "Generator"),
        ({"background_depth_m": np.zeros((5, 5))}, "background_depth_m"),
    ],
)
def test_bad_input_is_named(kwargs, match):
    args = {"texture": np.zeros((10, 10), np.uint8), "size_m": (0.2, 0.1), "T_camera_plane": np.eye(4), "K": K,
            "image_size": SIZE}
    args.update(kwargs)
    with pytest.raises(ValueError, match=match):
        render_plane_texture(**args)


def test_depth_noise_of_the_background_does_not_punch_holes():
    # A board lying on a table: the noisy table depth is up to 5 mm nearer than the board in places.
    T = make_transform(np.eye(3), (-0.1, -0.05, 0.5))
    tex = np.full((50, 100), 255, np.uint8)
    table = np.full(SIZE[::-1], 0.5, np.float32) - 0.005 * np.random.default_rng(0).random(SIZE[::-1], np.float32)
    kept = render_plane_texture(tex, (0.2, 0.1), T, K, SIZE, background_depth_m=table)
    assert kept.coverage[75:165, 65:255].min() == pytest.approx(1.0)
    holes = render_plane_texture(tex, (0.2, 0.1), T, K, SIZE, background_depth_m=table, occlusion_margin_m=0.0)
    assert holes.coverage[75:165, 65:255].mean() < 0.05
