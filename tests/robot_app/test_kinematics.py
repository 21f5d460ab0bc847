"""CR5 model: FK against the published geometry and an independent DH chain, Jacobian, IK, config."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import yaml

from estimator.config import ConfigError
from estimator.geometry import make_transform, rot_x, rotation_angle
from robot_app.kinematics import RobotModel, read_T_flange_camera

ROOT = Path(__file__).resolve().parents[2]
CONFIG = ROOT / "configs" / "robot" / "cr5.yaml"


@pytest.fixture(scope="module")
def model() -> RobotModel:
    return RobotModel.from_config(CONFIG)


def dh_flange(q: np.ndarray) -> np.ndarray:
    """UR-style standard DH chain of the CR5 (written independently of the URDF)."""
    d = [0.147, 0.0, 0.0, 0.141, 0.116, 0.105]
    a = [0.0, -0.427, -0.357, 0.0, 0.0, 0.0]
    alpha = [np.pi / 2, 0.0, 0.0, np.pi / 2, -np.pi / 2, 0.0]
    offset = [0.0, -np.pi / 2, 0.0, -np.pi / 2, 0.0, 0.0]
    T = np.eye(4)
    for i in range(6):
        th = q[i] + offset[i]
        ct, st, ca, sa = np.cos(th), np.sin(th), np.cos(alpha[i]), np.sin(alpha[i])
        T = T @ np.array([[ct, -st * ca, st * sa, a[i] * ct],
                          [st, ct * ca, -ct * sa, a[i] * st],
                          [0.0, sa, ca, d[i]],
                          [0.0, 0.0, 0.0, 1.0]])
    return T


def random_q(model: RobotModel, rng: np.random.Generator, n: int) -> np.ndarray:
    return rng.uniform(model.lower_limits, model.upper_limits, size=(n, 6))


def test_fk_at_zero_puts_link6_at_published_position(model):
    expected = np.array([0.0, -0.246, 1.047])
    np.testing.assert_allclose(model.fk(np.zeros(6), "Link6")[:3, 3], expected, atol=1e-9)
    np.testing.assert_allclose(model.fk(np.zeros(6), "flange"), model.fk(np.zeros(6), "Link6"), atol=0)
    # q2 = -90 deg stretches the arm horizontally: reach 0.427 + 0.357 + 0.116 = 0.900 m
    np.testing.assert_allclose(model.fk([0, -np.pi / 2, 0, 0, 0, 0])[:3, 3], [0.9, -0.246, 0.147], atol=1e-9)


def test_fk_matches_independent_dh_chain(model):
    rng = np.random.default_rng(1)
    for q in random_q(model, rng, 200):
        T_urdf, T_dh = model.fk(q, "flange"), dh_flange(q)
        assert np.linalg.norm(T_urdf[:3, 3] - T_dh[:3, 3]) < 1e-5
        # the DH flange frame coincides with Link6 (the constant transform is the identity)
        assert rotation_angle(T_urdf[:3, :3], T_dh[:3, :3]) < 1e-6


def test_fk_batch_agrees_with_pinocchio_for_every_frame(model):
    rng = np.random.default_rng(2)
    Q = random_q(model, rng, 50)
    frames = model.frame_names
    batch = model.fk_batch(Q, frames)
    assert batch.shape == (50, len(frames), 4, 4)
    for n, q in enumerate(Q):
        for f, name in enumerate(frames):
            np.testing.assert_allclose(batch[n, f], model.fk(q, name), atol=1e-12)


def test_tool_frames_hang_off_the_flange(model):
    q = np.array([0.3, -0.4, 1.1, 0.2, -0.7, 0.9])
    T_flange = model.fk(q, "flange")
    T_tcp = model.fk(q, "tcp")
    # TCP: along the flange z by the gripper's flange_to_tcp_m, same orientation
    np.testing.assert_allclose(T_tcp[:3, 3], T_flange[:3, 3] + model.gripper.flange_to_tcp_m * T_flange[:3, 2],
                               atol=1e-12)
    np.testing.assert_allclose(T_tcp[:3, :3], T_flange[:3, :3], atol=1e-12)
    np.testing.assert_allclose(model.fk(q, "camera"), T_flange @ model.T_flange_camera, atol=1e-12)


def test_unknown_frame_is_a_clear_error(model):
    with pytest.raises(ValueError, match="unknown frame 'wrist'"):
        model.fk(np.zeros(6), "wrist")
    with pytest.raises(ValueError, match="6 finite joint angles"):
        model.fk(np.zeros(5))


@pytest.mark.parametrize("frame", ["tcp", "camera", "Link3"])
def test_jacobian_matches_finite_differences(model, frame):
    rng = np.random.default_rng(3)
    h = 1e-6
    for q in random_q(model, rng, 20):
        J = model.jacobian(q, frame)
        assert J.shape == (6, 6)
        T0 = model.fk(q, frame)
        for i in range(6):
            dq = np.zeros(6)
            dq[i] = h
            Tp, Tm = model.fk(q + dq, frame), model.fk(q - dq, frame)
            v = (Tp[:3, 3] - Tm[:3, 3]) / (2 * h)
            # angular velocity in base axes: skew(w) = dR/dq R^T
            W = (Tp[:3, :3] - Tm[:3, :3]) / (2 * h) @ T0[:3, :3].T
            w = np.array([W[2, 1], W[0, 2], W[1, 0]])
            np.testing.assert_allclose(J[:3, i], v, atol=1e-6)
            np.testing.assert_allclose(J[3:, i], w, atol=1e-6)


def test_ik_solves_random_reachable_poses(model):
    rng = np.random.default_rng(4)
    Q = random_q(model, rng, 500)
    solved = 0
    for q_true in Q:
        T_target = model.fk(q_true, "tcp")
        result = model.ik(T_target, q_true + rng.normal(0.0, 0.3, 6))
        assert np.all(result.q >= model.lower_limits) and np.all(result.q <= model.upper_limits)
        T = model.fk(result.q, "tcp")
        pos_err = np.linalg.norm(T[:3, 3] - T_target[:3, 3])
        rot_err = rotation_angle(T[:3, :3], T_target[:3, :3])
        if result.success:
            assert pos_err <= 1e-4 and rot_err <= np.radians(0.05)
            assert result.pos_err_m == pytest.approx(pos_err, abs=1e-9)
            solved += 1
    assert solved >= 495


def test_ik_unreachable_pose_fails_without_raising(model):
    T = make_transform(rot_x(np.pi), [1.5, 0.0, 0.3])  # beyond the 0.9 m reach
    result = model.ik(T, model.home_q)
    assert not result.success
    assert result.pos_err_m > 0.4
    assert np.all(result.q >= model.lower_limits) and np.all(result.q <= model.upper_limits)
    assert result.iterations > 0


def test_ik_result_is_deterministic_and_near_the_seed(model):
    T = model.fk(model.home_q, "tcp") @ make_transform(None, [0.02, -0.03, 0.05])
    a, b = model.ik(T, model.home_q), model.ik(T, model.home_q)
    assert a.success and b.success
    np.testing.assert_array_equal(a.q, b.q)
    assert np.max(np.abs(a.q - model.home_q)) < 0.5  # the seed's branch, no 2pi wraps


def test_straight_down_grasp_gives_tcp_z_down(model):
    # GraspNet gripper frame: x = approach (down), y = closing (base y), z = x cross y
    R_grasp = np.column_stack([[0.0, 0.0, -1.0], [0.0, 1.0, 0.0], [1.0, 0.0, 0.0]])
    T_tcp = model.grasp_to_tcp(make_transform(R_grasp, [0.45, 0.0, 0.05]))
    np.testing.assert_allclose(T_tcp[:3, 2], [0.0, 0.0, -1.0], atol=1e-12)
    np.testing.assert_allclose(T_tcp[:3, 1], [0.0, 1.0, 0.0], atol=1e-12)  # closing direction kept
    np.testing.assert_allclose(T_tcp[:3, 3], [0.45, 0.0, 0.05], atol=1e-12)


def test_config_values_reach_the_model(model):
    raw = yaml.safe_load(CONFIG.read_text())
    np.testing.assert_array_equal(model.max_velocity, raw["max_velocity_rad_s"])
    np.testing.assert_array_equal(model.max_jerk, raw["max_jerk_rad_s3"])
    np.testing.assert_array_equal(model.home_q, raw["home_q_rad"])
    # tighter config limits win over the URDF's +-6.28
    np.testing.assert_array_equal(model.lower_limits, raw["min_position_rad"])
    np.testing.assert_array_equal(model.upper_limits, raw["max_position_rad"])
    assert model.gripper.name == "DH AG-95"
    assert model.controller_period_s == 0.008


# --- config errors ----------------------------------------------------------------------------
def write_config(tmp_path: Path, **changes) -> Path:
    data = yaml.safe_load(CONFIG.read_text())
    data["urdf"] = str(CONFIG.parent / data["urdf"])
    data["gripper"] = str((CONFIG.parent / data["gripper"]).resolve())
    data["cell"] = str((CONFIG.parent / data["cell"]).resolve())
    data.update(changes)
    path = tmp_path / "robot.yaml"
    path.write_text(yaml.safe_dump(data))
    return path


@pytest.mark.parametrize(
    ("changes", "key"),
    [
        ({"max_velocity_rad_s": [1.5, 1.5, -1.0, 1.5, 1.5, 1.5]}, "max_velocity_rad_s[2]"),
        ({"max_jerk_rad_s3": [40.0] * 5}, "max_jerk_rad_s3"),
        ({"controller_period_s": 0.5}, "controller_period_s"),  # a fact of the cell: not a robot key
        ({"cell": "missing.yaml"}, "cell"),
        ({"camera_mount": {"translation_m": [0, 0, 2.0]}}, "camera_mount.translation_m[2]"),
        ({"speed": 3}, "speed"),
        ({"home_q_rad": [0.0, 0.0, 3.0, 0.0, 0.0, 0.0]}, "home_q_rad[2]"),
        ({"min_position_rad": [-7.0, -3, -2, -3, -3, -3]}, "min_position_rad[0]"),
        ({"urdf": "missing.urdf"}, "urdf"),
        ({"gripper": "missing.yaml"}, "gripper"),
    ],
)
def test_config_errors_name_file_and_key(tmp_path, changes, key):
    path = write_config(tmp_path, **changes)
    with pytest.raises(ConfigError) as info:
        RobotModel.from_config(path)
    assert str(path) in str(info.value)
    assert info.value.key == key


def test_hand_eye_file_overrides_nominal_mount(tmp_path):
    T = make_transform(rot_x(0.1), [0.01, -0.06, 0.04])
    (tmp_path / "he.yaml").write_text(yaml.safe_dump({"T_flange_camera": T.tolist(), "method": "park",
                                                      "residual_mm": 0.4}))
    model = RobotModel.from_config(write_config(tmp_path, hand_eye_file="he.yaml"))
    assert model.camera_from_hand_eye
    np.testing.assert_allclose(model.T_flange_camera, T, atol=1e-15)
    q = np.array([0.1, 0.2, -1.0, 0.3, 1.2, -0.4])
    np.testing.assert_allclose(model.fk(q, "camera"), model.fk(q, "flange") @ T, atol=1e-12)


def test_missing_hand_eye_file_keeps_nominal_mount(tmp_path):
    model = RobotModel.from_config(write_config(tmp_path, hand_eye_file="not_calibrated_yet.yaml"))
    assert not model.camera_from_hand_eye
    nominal = yaml.safe_load(CONFIG.read_text())["camera_mount"]["translation_m"]
    np.testing.assert_allclose(model.T_flange_camera[:3, 3], nominal)
    # the nominal camera looks along the flange z and sits a few cm off its axis
    np.testing.assert_allclose(model.T_flange_camera[:3, 2], [0.0, 0.0, 1.0], atol=1e-12)
    assert 0.02 < np.linalg.norm(model.T_flange_camera[:2, 3]) < 0.15


@pytest.mark.parametrize("value", [np.eye(3).tolist(), (2 * np.eye(4)).tolist(), "identity"])
def test_bad_hand_eye_file_names_file_and_key(tmp_path, value):
    path = tmp_path / "he.yaml"
    path.write_text(yaml.safe_dump({"T_flange_camera": value}))
    with pytest.raises(ConfigError) as info:
        read_T_flange_camera(path)
    assert str(path) in str(info.value) and info.value.key == "T_flange_camera"
