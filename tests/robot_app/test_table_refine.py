"""Refining a capture on the table plane: tilt and depth scale corrected, the rest left, limits kept."""

from __future__ import annotations

import dataclasses
import logging

import numpy as np
import pytest

from estimator.config import ConfigError
from estimator.geometry import invert, make_transform, rot_x, rot_y, rot_z, transform_points
from robot_app.app_config import ObservationConfig
from robot_app.runlog import read_events
from robot_app.session import open_session
from robot_app.table_refine import refine_on_table
from tests.robot_app.app_helpers import TopObjectEstimator, app_config, cube_scene

TABLE_Z_M = 0.1
# A camera 0.6 m above the table looking straight down (camera z = base -z).
T_BASE_TRUE = make_transform(np.array([[1.0, 0, 0], [0, -1, 0], [0, 0, -1]]), [0.5, 0.0, TABLE_Z_M + 0.6])


def grid(half_m: float, z_m: float, step_m: float = 0.005, centre=(0.5, 0.0)) -> np.ndarray:
    s = np.arange(-half_m, half_m + 1e-9, step_m)
    x, y = np.meshgrid(centre[0] + s, centre[1] + s)
    return np.stack([x.ravel(), y.ravel(), np.full(x.size, z_m)], axis=1)


def table_and_box(box_half_m: float = 0.05) -> np.ndarray:
    """Base-frame points: the table (30 x 30 cm, minus what the box top hides) and a box top 5 cm up."""
    table = grid(0.15, TABLE_Z_M)
    hidden = np.all(np.abs(table[:, :2] - [0.5, 0.0]) < box_half_m, axis=1)
    return np.concatenate([table[~hidden], grid(box_half_m, TABLE_Z_M + 0.05)])


def observe(points_base: np.ndarray, depth_scale: float, noise_m: float = 0.0005) -> np.ndarray:
    """What the true camera sees: its-frame points, every depth scaled (rays through the centre), noise."""
    p = transform_points(invert(T_BASE_TRUE), points_base) * depth_scale
    return p + np.random.default_rng(0).normal(0.0, noise_m, p.shape)


def refine(points_cam, T_kinematic, **limits):
    return refine_on_table(points_cam, T_kinematic, TABLE_Z_M, **({"max_tilt_deg": 2.0, "max_scale_error": 0.03}
                                                                    | limits))


def error_mm(T_base_camera, points_cam, depth_scale, points_base) -> np.ndarray:
    return 1e3 * np.linalg.norm(transform_points(T_base_camera, points_cam / depth_scale) - points_base, axis=1)


def test_a_tilted_calibration_and_a_depth_scale_error_are_both_corrected():
    points = table_and_box()
    seen = observe(points, 1.012)
    # The calibration is 0.5 deg off about an axis in the table plane.
    T_kin = T_BASE_TRUE @ make_transform(rot_x(np.radians(0.4)) @ rot_y(np.radians(-0.3)))
    clean = observe(points, 1.012, noise_m=0.0)
    before = error_mm(T_kin, clean, 1.0, points)
    fix = refine(seen, T_kin)
    after = error_mm(fix.T_base_camera, clean, fix.depth_scale, points)
    assert fix.applied and fix.tilt_deg == pytest.approx(0.5, abs=0.02)
    assert fix.scale_error == pytest.approx(0.012, abs=0.001) and fix.depth_scale == pytest.approx(1.012, abs=0.001)
    assert np.median(before) > 5.0  # millimetres off everywhere, the box top included
    assert after.max() < 0.5
    assert fix.inliers > 2500  # the table, not the box top


def test_a_turn_about_the_table_normal_is_not_observable_and_is_left():
    points = table_and_box()
    T_kin = T_BASE_TRUE @ make_transform(rot_z(np.radians(0.5)))
    fix = refine(observe(points, 1.0), T_kin)
    assert fix.applied and fix.tilt_deg < 0.02 and abs(fix.scale_error) < 0.001
    np.testing.assert_allclose(fix.T_base_camera, T_kin, atol=5e-4)


def test_a_box_top_larger_than_the_visible_table_is_not_taken_for_it():
    points = table_and_box(box_half_m=0.12)  # the box top has more points than the table around it
    assert np.sum(points[:, 2] > TABLE_Z_M) > np.sum(points[:, 2] == TABLE_Z_M)
    seen = observe(points, 0.99)
    fix = refine(seen, T_BASE_TRUE @ make_transform(rot_x(np.radians(0.3))))
    assert fix.applied and fix.scale_error == pytest.approx(-0.01, abs=0.001)
    assert error_mm(fix.T_base_camera, observe(points, 0.99, noise_m=0.0), fix.depth_scale, points).max() < 0.5


@pytest.mark.parametrize("tilt_deg, scale, limits", [(3.0, 1.0, {}), (0.3, 1.05, {}),
                                                     (0.3, 1.02, {"max_scale_error": 0.01})])
def test_a_correction_beyond_the_limits_is_measured_but_not_applied(tilt_deg, scale, limits):
    T_kin = T_BASE_TRUE @ make_transform(rot_x(np.radians(tilt_deg)))
    fix = refine(observe(table_and_box(), scale), T_kin, **limits)
    assert not fix.applied and fix.depth_scale == 1.0 and np.array_equal(fix.T_base_camera, T_kin)
    assert fix.tilt_deg == pytest.approx(tilt_deg, abs=0.05) and fix.scale_error == pytest.approx(scale - 1, abs=0.002)


@pytest.mark.parametrize("scale", [1.0, 0.95])  # a box top only; a table nearer than the scale limit
def test_no_table_in_view_leaves_the_pose_as_it_is(scale):
    points = grid(0.05, TABLE_Z_M + 0.1) if scale == 1.0 else table_and_box()
    fix = refine(observe(points, scale), T_BASE_TRUE)
    assert (fix.applied, fix.inliers, fix.depth_scale) == (False, 0, 1.0) and np.isnan(fix.tilt_deg)


@pytest.mark.parametrize("key, value", [("table_refine_max_tilt_deg", 0.0), ("table_refine_max_tilt_deg", 20.0),
                                        ("table_refine_max_scale_error", -0.01),
                                        ("table_refine_max_scale_error", 0.5)])
def test_config_limits_out_of_range_are_errors_naming_the_key(key, value):
    with pytest.raises(ConfigError, match=key):
        ObservationConfig(**{key: value})


def run_cube(tmp_path, mount_error_deg: float):
    cfg = app_config(tmp_path, scene_file=cube_scene(tmp_path / "scene.json"), noise=True, mount_error=True)
    cfg = dataclasses.replace(cfg, mock={**cfg.mock, "mount_error_deg": mount_error_deg})
    with open_session(cfg, run_dir=tmp_path / "run", estimator=TopObjectEstimator(), report=False) as session:
        summary = session.run()
    return summary, [e for e in read_events(tmp_path / "run" / "events.jsonl") if e["kind"] == "table_refine"]


def test_the_app_refines_every_capture_of_the_mock(tmp_path):
    summary, refined = run_cube(tmp_path, 0.5)
    assert summary.successes == 1
    assert [e["view"] for e in refined] == ["ref", "aux"] * summary.cycles
    assert all(e["applied"] and e["tilt_deg"] < 1.0 and abs(e["scale_error"]) < 0.03 for e in refined)


def test_a_calibration_far_off_the_table_is_warned_about_and_not_corrected(tmp_path, caplog):
    with caplog.at_level(logging.WARNING, logger="robot_app.clutter"):
        summary, refined = run_cube(tmp_path, 4.0)
    assert refined and not any(e["applied"] for e in refined)
    assert all(e["tilt_deg"] > 2.0 for e in refined)
    assert "recalibrate the camera" in caplog.text and "table_refine_max_tilt_deg" in caplog.text
