"""World rendering: z-depth, OpenCV projection, ids, normals, noise, world edits and errors."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from estimator.analysis import analyze
from estimator.config import ConfigError
from estimator.gripper import load_gripper
from sim import (
    BACKGROUND_ID,
    TABLE_ID,
    CameraInsideObjectError,
    DepthNoiseConfig,
    ObjectLibrary,
    PinholeCamera,
    World,
    apply_depth_noise,
    depth_to_points,
    load_noise_config,
    look_at,
)
from sim.view import main as mock_view

WORLD_CONFIGS = Path(__file__).resolve().parents[2] / "configs" / "world"
CUBE = 102  # procedural cube, 5 cm
BOX = 100  # procedural box 0.04 x 0.06 x 0.08 m
SMALL = PinholeCamera(160, 120, 100.0, 100.0, 80.0, 60.0)


def down_camera(height: float, x: float = 0.0, y: float = 0.0) -> np.ndarray:
    """Camera at (x, y, height) looking straight down; image x = table +x, image y = table -y."""
    return look_at((x, y, height), (x, y, 0.0), up=(0.0, 1.0, 0.0))


def resting(obj_height: float, x: float = 0.0, y: float = 0.0) -> np.ndarray:
    T = np.eye(4)
    T[:3, 3] = (x, y, obj_height / 2)
    return T


@pytest.fixture(scope="module")
def library() -> ObjectLibrary:
    return ObjectLibrary()


def test_look_at_is_opencv(library):
    T = down_camera(0.5)
    np.testing.assert_allclose(T[:3, 2], [0, 0, -1], atol=1e-12)  # z forward (down)
    np.testing.assert_allclose(T[:3, 0], [1, 0, 0], atol=1e-12)  # x right = table +x
    np.testing.assert_allclose(T[:3, 1], [0, -1, 0], atol=1e-12)  # y down = table -y


def test_table_depth_is_z_depth_not_range(library):
    frame = World(library).render(down_camera(0.5), SMALL)
    assert (frame.object_id == TABLE_ID).all()
    # every pixel, including the corners where the ray is longest, sees the plane at z-depth 0.5
    np.testing.assert_allclose(frame.depth_m, 0.5, atol=1e-6)
    assert frame.depth_mm.dtype == np.uint16 and (frame.depth_mm == 500).all()
    np.testing.assert_allclose(frame.normals.reshape(-1, 3), [[0, 0, -1]] * SMALL.width * SMALL.height, atol=1e-6)


def test_object_projects_with_the_pinhole_model(library):
    world = World(library)
    world.add_object(CUBE, resting(0.05, x=0.1, y=0.05))
    frame = world.render(down_camera(0.6), SMALL)
    # cube top centre (0.1, 0.05, 0.05) is at camera (x=0.1, y=-0.05, z=0.55)
    u = SMALL.fx * 0.1 / 0.55 + SMALL.cx
    v = SMALL.fy * -0.05 / 0.55 + SMALL.cy
    ui, vi = int(round(u)), int(round(v))
    assert frame.object_id[vi, ui] == CUBE
    assert frame.depth_m[vi, ui] == pytest.approx(0.55, abs=1e-5)
    mask = frame.object_id == CUBE
    # top-face pixels: 5 cm at 0.55 m covers about 100 * 0.05 / 0.55 = 9.1 px per side
    assert 9.1**2 * 0.8 < mask.sum() < 9.1**2 * 1.6 + 4 * 9.1
    assert frame.object_id[int(SMALL.cy), int(SMALL.cx)] == TABLE_ID
    back = depth_to_points(frame.depth_m, SMALL)[vi, ui]
    np.testing.assert_array_equal(frame.points_camera()[vi, ui], back)
    np.testing.assert_allclose(world.posed_mesh(CUBE).bounds, [[0.075, 0.025, 0.0], [0.125, 0.075, 0.05]], atol=1e-9)
    p_table = frame.T_table_camera[:3, :3] @ back + frame.T_table_camera[:3, 3]
    np.testing.assert_allclose(p_table, [0.1, 0.05, 0.05], atol=0.004)  # within a pixel footprint


def test_pixel_centres_follow_opencv(library):
    # A 5 cm cube's top face seen from above, its edges 0.75 px outside pixel centres u0-1 / u0+10 (and rows
    # likewise): with OpenCV centres at integer pixels it covers exactly columns u0..u0+10 and rows
    # v0..v0+10; a half-pixel convention error (Open3D's u + 0.5) would shift one edge by a column.
    depth = 5.0 / 11.5  # the cube spans 11.5 px at fx = fy = 100
    u0, v0 = 90, 40
    xc = (u0 - SMALL.cx - 0.75) * depth / SMALL.fx + 0.025
    yc = (SMALL.cy - v0 + 0.75) * depth / SMALL.fy - 0.025  # image v grows toward table -y
    world = World(library)
    world.add_object(CUBE, resting(0.05, x=xc, y=yc))
    frame = world.render(down_camera(depth + 0.05), SMALL)
    mask = (frame.object_id == CUBE) & (np.abs(frame.depth_m - depth) < 1e-5)  # the top face (sides show too)
    cols, rows = np.nonzero(mask.any(axis=0))[0], np.nonzero(mask.any(axis=1))[0]
    assert (cols.min(), cols.max()) == (u0, u0 + 10)
    assert (rows.min(), rows.max()) == (v0, v0 + 10)


def test_background_label_and_graspnet_label(library):
    world = World(library)
    world.add_object(CUBE, resting(0.05))
    # looking level over the table: the upper half of the image sees nothing
    frame = world.render(look_at((0.0, -0.4, 0.03), (0.0, 0.0, 0.03)), SMALL)
    assert (frame.object_id[0] == BACKGROUND_ID).all()
    assert (frame.depth_m[frame.object_id == BACKGROUND_ID] == 0).all()
    assert (frame.normals[frame.object_id == BACKGROUND_ID] == 0).all()
    label = frame.graspnet_label()
    assert label.dtype == np.uint8
    assert set(np.unique(label)) == {0, CUBE + 1}
    # normals are unit and face the camera (against the pixel ray) wherever something is hit
    hit = frame.object_id != BACKGROUND_ID
    np.testing.assert_allclose(np.linalg.norm(frame.normals[hit], axis=1), 1.0, atol=1e-5)
    assert (np.einsum("nk,nk->n", frame.normals[hit], SMALL.ray_directions()[hit]) < 0).all()


def test_color_shading_and_ids(library):
    world = World(library)
    world.add_object(BOX, resting(0.08, x=-0.05))
    world.add_object(CUBE, resting(0.05, x=0.08))
    frame = world.render(look_at((0.2, -0.4, 0.4), (0.0, 0.0, 0.03)), PinholeCamera.d435_640x480())
    assert frame.color.shape == (480, 640, 3) and frame.color.dtype == np.uint8
    ids = set(np.unique(frame.object_id).tolist())
    assert ids == {TABLE_ID, BACKGROUND_ID, BOX, CUBE} or ids == {TABLE_ID, BOX, CUBE}
    mean = [frame.color[frame.object_id == i].mean(axis=0) for i in (BOX, CUBE)]
    assert np.abs(mean[0] - mean[1]).max() > 20  # objects get distinct colours


def test_remove_and_move_objects(library):
    world = World(library)
    world.add_object(CUBE, resting(0.05))
    T_view = down_camera(0.5)
    assert (world.render(T_view, SMALL).object_id == CUBE).any()
    world.move_object(CUBE, resting(0.05, x=0.15))
    moved = world.render(T_view, SMALL)
    cols = np.nonzero((moved.object_id == CUBE).any(axis=0))[0]
    assert cols.min() > SMALL.cx + 100 * 0.1 / 0.45  # now right of image centre by > 0.1 m
    np.testing.assert_allclose(world.pose(CUBE), resting(0.05, x=0.15))
    T_old = world.remove_object(CUBE)
    np.testing.assert_allclose(T_old, resting(0.05, x=0.15))
    assert CUBE not in world and len(world) == 0
    assert (world.render(T_view, SMALL).object_id == TABLE_ID).all()
    with pytest.raises(KeyError, match="not in the world"):
        world.pose(CUBE)


def test_world_errors(library):
    world = World(library)
    with pytest.raises(KeyError, match="unknown object id 999"):
        world.add_object(999, np.eye(4))
    world.add_object(CUBE, resting(0.05))
    with pytest.raises(ValueError, match="already in the world"):
        world.add_object(CUBE, np.eye(4))
    with pytest.raises(ValueError, match="not a rigid transform"):
        world.move_object(CUBE, np.diag([2.0, 1.0, 1.0, 1.0]))
    with pytest.raises(CameraInsideObjectError):
        world.render(look_at((0.0, 0.0, 0.025), (0.0, 0.1, 0.0)), SMALL)  # camera inside the cube
    with pytest.raises(CameraInsideObjectError):
        world.render(look_at((0.3, 0.0, -0.01), (0.0, 0.0, 0.0)), SMALL)  # inside the table top
    with pytest.raises(ValueError, match="needs rng"):
        world.render(down_camera(0.5), SMALL, noise=DepthNoiseConfig())
    with pytest.raises(ValueError, match="no objects"):
        World(library).analysis_scene()


@pytest.mark.parametrize("kwargs", [{"fx": 0.0}, {"cx": 200.0}, {"width": 0}, {"fy": float("nan")}])
def test_degenerate_intrinsics_are_rejected(kwargs):
    params = {"width": 160, "height": 120, "fx": 100.0, "fy": 100.0, "cx": 80.0, "cy": 60.0} | kwargs
    with pytest.raises(ConfigError):
        PinholeCamera(**params)


def test_d435_intrinsics():
    hd, vga = PinholeCamera.d435_1280x720(), PinholeCamera.d435_640x480()
    assert (hd.width, hd.height, hd.fx) == (1280, 720, 927.17)
    # VGA = centre 960x720 crop scaled by 2/3: the same field of view per pixel ratio
    assert vga.fx == pytest.approx(927.17 * 2 / 3) and vga.cx == pytest.approx((651.32 - 160) * 2 / 3)
    np.testing.assert_allclose(PinholeCamera.from_matrix(vga.K, 640, 480).K, vga.K)


def test_world_analysis_matches_its_objects(library):
    world = World(library)
    world.add_object(BOX, resting(0.08))  # box 0.04 (x) x 0.06 (y) x 0.08 (z)
    R = np.array([[[0, 1, 0], [0, 0, -1], [-1, 0, 0]]], dtype=float)  # approach -z, close along x
    gripper = load_gripper(Path(__file__).resolve().parents[2] / "configs" / "gripper" / "graspnet_eval.yaml")
    a = analyze(world.analysis_scene(), R, [[0.0, 0.0, 0.08]], 0.08, 0.02, gripper)
    assert a.object_id.tolist() == [BOX] and a.mu.tolist() == [0.1] and not a.collision[0]
    world.move_object(BOX, resting(0.08, x=0.3))  # the cached analysis scene must follow
    assert analyze(world.analysis_scene(), R, [[0.0, 0.0, 0.08]], 0.08, 0.02, gripper).empty.tolist() == [True]
    assert world.occupied([[0.3, 0.0, 0.04], [0.0, 0.0, 0.04], [0.0, 0.0, -0.01]]).tolist() == [True, False, True]


# --------------------------------------------------------------------------- noise


def flat(depth: float = 0.6, shape=(120, 160)) -> np.ndarray:
    return np.full(shape, depth, dtype=np.float32)


def test_noise_is_seeded_and_keeps_holes():
    z = flat()
    z[:10] = 0.0
    cfg = DepthNoiseConfig()
    a = apply_depth_noise(z, cfg, np.random.default_rng(1))
    b = apply_depth_noise(z, cfg, np.random.default_rng(1))
    c = apply_depth_noise(z, cfg, np.random.default_rng(2))
    assert np.array_equal(a, b) and not np.array_equal(a, c)
    assert (a[:10] == 0).all()
    # quantised to whole millimetres
    np.testing.assert_allclose(a * 1000, np.round(a * 1000), atol=1e-3)


def test_stereo_noise_follows_the_z_squared_law():
    cfg = DepthNoiseConfig(gamma_shape=None, gp_sigma_m=0.0, edge_dropout_probability=0.0, quantization_m=0.0)
    for depth in (0.4, 1.2):
        z = flat(depth, (200, 200))
        noisy = apply_depth_noise(z, cfg, np.random.default_rng(0))
        expected = depth**2 * 0.08 / (430.0 * 0.05)  # z^2 subpixel / (f B)
        assert noisy.std() == pytest.approx(expected, rel=0.05)
        assert noisy.mean() == pytest.approx(depth, abs=3 * expected / 200)


def test_gamma_scale_and_smooth_noise():
    z = flat(0.5, (240, 320))
    scale_only = DepthNoiseConfig(gamma_shape=100.0, gp_sigma_m=0.0, subpixel_rms=0.0,
                                  edge_dropout_probability=0.0, quantization_m=0.0)
    scales = [apply_depth_noise(z, scale_only, np.random.default_rng(s))[0, 0] / 0.5 for s in range(300)]
    assert np.std(scales) == pytest.approx(0.1, rel=0.15)  # Gamma(k, 1/k): std 1/sqrt(k)
    smooth = DepthNoiseConfig(gamma_shape=None, gp_sigma_m=0.005, gp_probability=1.0, subpixel_rms=0.0,
                              edge_dropout_probability=0.0, quantization_m=0.0)
    e = apply_depth_noise(z, smooth, np.random.default_rng(0)) - 0.5
    assert 0.002 < e.std() < 0.006
    neighbour_corr = np.corrcoef(e[:, :-1].ravel(), e[:, 1:].ravel())[0, 1]
    assert neighbour_corr > 0.9  # low-resolution noise upsampled: smooth


def test_edge_dropout_hits_only_edges_and_range_limits():
    z = flat(0.8, (100, 100))
    z[30:70, 30:70] = 0.6  # a step of 0.2 m
    cfg = DepthNoiseConfig(gamma_shape=None, gp_sigma_m=0.0, subpixel_rms=0.0, edge_dropout_probability=1.0,
                           edge_width_px=1)
    out = apply_depth_noise(z, cfg, np.random.default_rng(0))
    dropped = (out == 0) & (z > 0)
    edge = np.zeros_like(dropped)
    edge[29:31, 29:71] = edge[69:71, 29:71] = edge[29:71, 29:31] = edge[29:71, 69:71] = True
    assert dropped.any() and not (dropped & ~edge).any()
    near = DepthNoiseConfig(min_range_m=0.7, edge_dropout_probability=0.0)
    assert (apply_depth_noise(z, near, np.random.default_rng(0))[40:60, 40:60] == 0).all()


def test_noise_configs_load():
    d435 = load_noise_config(WORLD_CONFIGS / "noise_d435.yaml")
    dex = load_noise_config(WORLD_CONFIGS / "noise_dex.yaml")
    assert d435.stereo_sigma_m(0.5) == pytest.approx(0.25 * 0.08 / 21.5)
    assert dex.gamma_shape == 1000.0 and dex.gp_sigma_m == 0.005 and dex.subpixel_rms == 0.0
    with pytest.raises(ConfigError, match="gp_probability"):
        DepthNoiseConfig(gp_probability=1.5)


def test_noisy_render_is_deterministic(library):
    world = World(library)
    world.add_object(CUBE, resting(0.05))
    cfg = load_noise_config(WORLD_CONFIGS / "noise_d435.yaml")
    a = world.render(down_camera(0.5), SMALL, noise=cfg, rng=7)
    b = world.render(down_camera(0.5), SMALL, noise=cfg, rng=7)
    assert np.array_equal(a.depth_mm, b.depth_mm)
    np.testing.assert_allclose(a.depth_true_m[a.depth_m > 0], a.depth_m[a.depth_m > 0], atol=0.01)
    assert (a.depth_mm == np.round(a.depth_m * 1000)).all()


def test_mock_view_writes_pngs(tmp_path, capsys):
    assert mock_view(["--out", str(tmp_path), "--seed", "1", "--num-objects", "2", "--split", "all",
                      "--noise", str(WORLD_CONFIGS / "noise_d435.yaml")]) == 0
    names = sorted(p.name for p in tmp_path.iterdir())
    assert names == ["scene.json"] + [f"view{k}_{kind}.png" for k in (0, 1) for kind in ("color", "depth", "objects")]
    assert "2 objects" in capsys.readouterr().out
