"""benchmarks/mock_ceiling.py's grasp grid and verdicts, on the one-cube mock world."""

from __future__ import annotations

import importlib

import numpy as np
import pytest

from estimator.geometry import generate_views
from robot_app.backends.mock import MockConfig, make_mock_devices
from robot_app.kinematics import RobotModel
from tests.robot_app.app_helpers import CUBE_HALF_M, CUBE_ID, REPO, ROBOT, cube_scene


@pytest.fixture
def ceiling(monkeypatch):
    monkeypatch.syspath_prepend(str(REPO / "benchmarks"))  # the script imports its neighbours
    return importlib.import_module("mock_ceiling")


def test_the_grid_keeps_the_tilt_bound_and_puts_the_tips_past_the_surface(ceiling):
    top = np.array([[0.1, -0.05, 0.05]])
    T = ceiling.grasp_grid(top, max_tilt_deg=30.0)
    views_within = int(np.count_nonzero(generate_views()[:, 2] >= np.cos(np.deg2rad(30.0))))
    assert len(T) == views_within * len(ceiling.ANGLES_RAD) * len(ceiling.TIP_PAST_SURFACE_M)
    approach = T[:, :3, 0]
    assert np.all(-approach[:, 2] >= np.cos(np.deg2rad(30.0)) - 1e-12)
    past = np.einsum("ni,ni->n", T[:, :3, 3] - top, approach)
    assert sorted(set(np.round(past, 9))) == list(ceiling.TIP_PAST_SURFACE_M)
    assert np.allclose(np.linalg.norm(np.cross(T[:, :3, 3] - top, approach), axis=1), 0.0, atol=1e-12)


def test_grasps_on_the_cube_top_hold_only_where_the_opening_clears_it(ceiling, tmp_path):
    cfg = MockConfig(scene_file=str(cube_scene(tmp_path / "scene.json")), depth_noise=None)
    shared = make_mock_devices(cfg, RobotModel.from_config(ROBOT))[0]
    top = shared.world.pose(CUBE_ID)[:3, 3] + [0.0, 0.0, CUBE_HALF_M]
    T = ceiling.grasp_grid(top[None], max_tilt_deg=20.0)
    fraction = ceiling.held_fraction(shared, CUBE_ID, T, (0.07,))
    assert 0.0 < fraction < 1.0  # the face-aligned angles hold; the 5 cm cube's 7 cm diagonal does not fit
    assert ceiling.held_fraction(shared, CUBE_ID, T, (0.04,)) == 0.0  # narrower than the cube
    assert ceiling.held_fraction(shared, CUBE_ID + 1, T, (0.07,)) == 0.0  # only the named object counts
