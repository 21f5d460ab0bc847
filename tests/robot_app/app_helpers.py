"""Shared set-up for the app-level tests: a one-cube table, a scripted estimator, configs."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import yaml

from estimator.geometry import make_transform, viewpoint_to_rotation
from estimator.grasp import GraspSet
from robot_app.app_config import AppConfig, load_app_config
from sim.scenes import Scene

REPO = Path(__file__).resolve().parents[2]
DEMO = REPO / "configs" / "app" / "mock_demo.yaml"
ROBOT = REPO / "configs" / "robot" / "cr5.yaml"
CELL = REPO / "configs" / "cell" / "cr5_table.yaml"
CUBE_ID = 102  # cube_50: 5 cm
CUBE_HALF_M = 0.025


def demo_data() -> dict:
    """configs/app/mock_demo.yaml as a dict with absolute paths, to be written anywhere."""
    data = yaml.safe_load(DEMO.read_text())
    data["robot_config"] = str(ROBOT)
    if data["estimator"].get("checkpoint"):
        data["estimator"]["checkpoint"] = str((DEMO.parent / data["estimator"]["checkpoint"]).resolve())
    if data["selection"].get("ranker"):
        data["selection"]["ranker"] = str((DEMO.parent / data["selection"]["ranker"]).resolve())
    return data


def robot_with_cell(tmp_path: Path, **cell_changes) -> Path:
    """A copy of the lab robot YAML whose cell is the lab cell with ``cell_changes``; returns its path."""
    cell = yaml.safe_load(CELL.read_text()) | cell_changes
    (tmp_path / "cell.yaml").write_text(yaml.safe_dump(cell))
    robot = yaml.safe_load(ROBOT.read_text())
    for key in ("urdf", "gripper", "hand_eye_file"):
        robot[key] = str((ROBOT.parent / robot[key]).resolve())
    robot["cell"] = str(tmp_path / "cell.yaml")
    path = tmp_path / "robot.yaml"
    path.write_text(yaml.safe_dump(robot))
    return path


def ball_scene(path: Path) -> Path:
    """A scene file with one 8 cm ball at the table centre: the top camera sees its sides down to the
    equator, where the fingertips of a 9 cm top-down grasp close on opposing observed normals."""
    pose = make_transform(np.eye(3), [0.0, 0.0, 0.0405])
    Scene(seed=-1, layout="test", object_ids=np.array([106]), poses=pose[None]).save(path)
    return path


def cube_scene(path: Path, xy_m: tuple[float, float] = (0.0, 0.0)) -> Path:
    """A scene file with one 5 cm cube standing at ``xy_m`` (table frame), axis-aligned."""
    pose = make_transform(np.eye(3), [xy_m[0], xy_m[1], CUBE_HALF_M + 0.0005])
    Scene(seed=-1, layout="test", object_ids=np.array([CUBE_ID]), poses=pose[None]).save(path)
    return path


def app_config(tmp_path: Path, *, scene_file: Path | None = None, faults: list[dict] | None = None,
               noise: bool = False, mount_error: bool = False, **overrides) -> AppConfig:
    """The demo config with a test scene, optional faults, and noise/mount error off by default."""
    cfg = load_app_config(DEMO)
    mock = dict(cfg.mock)
    mock["mount_error_m"] = mock.get("mount_error_m", 0.002) if mount_error else 0.0
    mock["mount_error_deg"] = mock.get("mount_error_deg", 0.5) if mount_error else 0.0
    if not noise:
        mock["depth_noise"] = None
    if scene_file is not None:
        mock["scene_file"] = str(scene_file)
    mock["faults"] = faults or []
    return dataclasses.replace(cfg, mock=mock, run_root=tmp_path / "runs", **overrides)


def unranked(cfg: AppConfig, **selection_changes) -> AppConfig:
    """``cfg`` without the grasp ranker and its probability floors, with ``selection_changes``."""
    return dataclasses.replace(cfg, selection=dataclasses.replace(
        cfg.selection.without_probability_floors(), ranker=None, **selection_changes))


class TopObjectEstimator:
    """A scripted estimator: one top-down grasp at the centroid of the points highest above the table.

    The reference camera looks straight down, so "highest" is the smallest camera z; the grasp
    approaches along +z of the camera and closes along its y axis.  Optional ``extra`` grasps (in
    the reference frame) are returned first, with higher scores.
    """

    name = "scripted_top_object"

    def __init__(self, width_m: float = 0.08, extra: GraspSet | None = None) -> None:
        self.width_m = width_m
        self.extra = extra
        self.calls = 0

    def predict(self, ref, aux=None, T_ref_aux=None) -> GraspSet:
        self.calls += 1
        z_min = ref[:, 2].min()
        top = ref[ref[:, 2] < z_min + 0.01]
        centre = top.mean(axis=0) + [0.0, 0.0, 0.02]  # 2 cm below the top face
        R = viewpoint_to_rotation([[0.0, 0.0, 1.0]], [0.0])
        grasp = GraspSet.create(score=[0.5], width=self.width_m, rotation=R, translation=centre[None], depth=0.02)
        return grasp if self.extra is None else GraspSet.concatenate([self.extra, grasp])


class EmptySpaceFirst(TopObjectEstimator):
    """The scripted top grasp, after a higher-scored copy 10 cm beside it (in empty space)."""

    def predict(self, ref, aux=None, T_ref_aux=None):
        on_object = super().predict(ref, aux, T_ref_aux)
        beside = on_object.transformed(make_transform(np.eye(3), [0.1, 0.0, 0.0]))
        return GraspSet.concatenate([dataclasses.replace(beside, score=np.array([0.9])), on_object])
