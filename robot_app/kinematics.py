"""CR5 kinematic model: config, forward kinematics, Jacobian, inverse kinematics, camera poses.

Frames (DESIGN.md): ``base`` (= URDF ``base_link``), ``flange`` (= ``Link6``), ``tcp`` (z along
the flange z, ``gripper.flange_to_tcp_m`` in front of the flange), ``camera`` (``T_flange_camera``:
the hand-eye result when its file exists, else the nominal mount).  Units: m, rad, s.

Single configurations go through Pinocchio; batches of configurations (planning checks) use a
vectorized numpy chain built from the same Pinocchio model, so both always agree.

Example:
    >>> model = RobotModel.from_config("configs/robot/cr5.yaml")  # doctest: +SKIP
    >>> T_base_tcp = model.fk(model.home_q, "tcp")  # doctest: +SKIP
    >>> result = model.ik(T_base_tcp, model.home_q)  # doctest: +SKIP
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import NoReturn

import numpy as np
import pinocchio as pin
from numpy.typing import ArrayLike, NDArray
from scipy.spatial.transform import Rotation

from estimator.cell import CellConfig, load_cell
from estimator.config import ConfigError, check, load_config, load_yaml
from estimator.geometry import make_transform
from estimator.gripper import GripperConfig, load_gripper

__all__ = ["CameraMount", "IKResult", "RobotConfig", "RobotModel", "read_T_flange_camera"]

DOF = 6
Vec6 = tuple[float, float, float, float, float, float]
FLANGE_LINK = "Link6"
_TWO_PI = 2.0 * math.pi
# IK gives up on a seed when the error has not dropped by 10 % in this many iterations.
_STALL_ITERATIONS = 20
# Damped least squares: J^T (J J^T + damping) ^-1 e; tiny, it only guards exact singularities.
_DAMPING = 1e-6 * np.eye(DOF)


def _check_vec(values: Sequence[float], key: str, low: float, high: float, unit: str) -> None:
    for i, v in enumerate(values):
        check(math.isfinite(v) and low < v <= high, f"{key}[{i}]", f"must be in ({low}, {high}] {unit}, got {v}")


@dataclass(frozen=True)
class CameraMount:
    """Nominal camera pose on the flange, ``T_flange_camera``.

    Attributes:
        translation_m: camera origin in the flange frame [m].
        rpy_rad: camera orientation in the flange frame, fixed-axis XYZ roll-pitch-yaw [rad]
            (zeros: the optical axis z looks along the flange z).
    """

    translation_m: tuple[float, float, float]
    rpy_rad: tuple[float, float, float] = (0.0, 0.0, 0.0)

    def __post_init__(self) -> None:
        for i, v in enumerate(self.translation_m):
            check(math.isfinite(v) and abs(v) < 0.5, f"translation_m[{i}]",
                  f"must be within 0.5 m of the flange, got {v}")
        for i, v in enumerate(self.rpy_rad):
            check(math.isfinite(v) and abs(v) <= 2 * math.pi, f"rpy_rad[{i}]", f"must be in [-2pi, 2pi], got {v}")

    @property
    def T_flange_camera(self) -> NDArray[np.float64]:
        """(4, 4) camera pose in the flange frame."""
        return make_transform(Rotation.from_euler("xyz", self.rpy_rad).as_matrix(), self.translation_m)


@dataclass(frozen=True)
class RobotConfig:
    """Robot description (``configs/robot/*.yaml``); relative paths are relative to that file.

    Attributes:
        urdf: the kinematic chain (base_link .. Link6).
        home_q_rad: home configuration [rad].
        camera_mount: nominal ``T_flange_camera``.
        gripper: gripper YAML (``GripperConfig``).
        max_velocity_rad_s / max_acceleration_rad_s2 / max_jerk_rad_s3: per-joint planning limits.
        min_position_rad / max_position_rad: optional position limits tighter than the URDF's [rad].
        hand_eye_file: calibration result; when the file exists its ``T_flange_camera`` overrides
            ``camera_mount``.
        cell: the work-cell YAML (``estimator.cell.CellConfig``): table plane, workspace,
            clearances, controller period, speed factor.
    """

    urdf: Path
    home_q_rad: Vec6
    camera_mount: CameraMount
    gripper: Path = Path("../gripper/ag95.yaml")
    max_velocity_rad_s: Vec6 = (1.5,) * DOF
    max_acceleration_rad_s2: Vec6 = (4.0,) * DOF
    max_jerk_rad_s3: Vec6 = (40.0,) * DOF
    min_position_rad: Vec6 | None = None
    max_position_rad: Vec6 | None = None
    hand_eye_file: Path | None = None
    cell: Path = Path("../cell/cr5_table.yaml")

    def __post_init__(self) -> None:
        _check_vec(self.max_velocity_rad_s, "max_velocity_rad_s", 0.0, 4.0, "rad/s")
        _check_vec(self.max_acceleration_rad_s2, "max_acceleration_rad_s2", 0.0, 50.0, "rad/s^2")
        _check_vec(self.max_jerk_rad_s3, "max_jerk_rad_s3", 0.0, 2000.0, "rad/s^3")
        for i, v in enumerate(self.home_q_rad):
            check(math.isfinite(v), f"home_q_rad[{i}]", f"must be finite, got {v}")
        if self.min_position_rad is not None and self.max_position_rad is not None:
            for i, (lo, hi) in enumerate(zip(self.min_position_rad, self.max_position_rad)):
                check(lo < hi, f"max_position_rad[{i}]", f"must be > min_position_rad[{i}] = {lo}, got {hi}")


def read_T_flange_camera(path: str | Path) -> NDArray[np.float64]:
    """Read ``T_flange_camera`` (4x4 list, other keys ignored) from a hand-eye result YAML.

    Raises:
        ConfigError: unreadable file, missing key, not 4x4, or not a rigid transform.
    """
    data = load_yaml(path)
    source = str(path)
    if not isinstance(data, dict) or "T_flange_camera" not in data:
        raise ConfigError("missing required key", source=source, key="T_flange_camera")
    try:
        T = np.asarray(data["T_flange_camera"], dtype=np.float64)
    except (TypeError, ValueError):
        raise ConfigError("expected a 4x4 list of numbers", source=source, key="T_flange_camera") from None
    if T.shape != (4, 4) or not np.all(np.isfinite(T)):
        raise ConfigError(f"expected a finite 4x4 matrix, got shape {T.shape}", source=source, key="T_flange_camera")
    R = T[:3, :3]
    if not (np.allclose(R @ R.T, np.eye(3), atol=1e-6) and np.linalg.det(R) > 0 and np.allclose(T[3], [0, 0, 0, 1])):
        raise ConfigError("not a rigid transform (rotation must be orthonormal, last row 0 0 0 1)",
                          source=source, key="T_flange_camera")
    return T


@dataclass(frozen=True)
class IKResult:
    """Outcome of :meth:`RobotModel.ik`.

    Attributes:
        success: both errors are within tolerance.
        q: (6,) solution [rad] (the best attempt when ``success`` is False), inside the joint limits.
        pos_err_m: position error of ``q`` [m].
        rot_err_rad: orientation error (geodesic angle) of ``q`` [rad].
        iterations: iterations spent over all seeds.
    """

    success: bool
    q: NDArray[np.float64]
    pos_err_m: float
    rot_err_rad: float
    iterations: int


class RobotModel:
    """The CR5 with its gripper and wrist camera: limits, FK, Jacobian, IK.

    Attributes:
        config: the :class:`RobotConfig` it was built from.
        gripper: the :class:`GripperConfig`.
        lower_limits, upper_limits: (6,) effective position limits [rad] (URDF, tightened by config).
        max_velocity, max_acceleration, max_jerk: (6,) planning limits [rad/s, rad/s^2, rad/s^3].
        T_flange_tcp, T_flange_camera: (4, 4) tool transforms.
        camera_from_hand_eye: True when ``T_flange_camera`` came from the hand-eye file.
        home_q: (6,) home configuration [rad].
        cell: the :class:`~estimator.cell.CellConfig` the robot works in.
        table_z_m, table_clearance_m, controller_period_s: the cell's table plane in the base frame,
            body clearance and controller period (derived, for planning).
        link_names: URDF links in chain order (base_link first).

    Single-configuration calls share one Pinocchio data object: use one model per thread.
    """

    def __init__(self, config: RobotConfig, base_dir: str | Path = ".", *, source: str | None = None) -> None:
        """Build from a config whose relative paths are relative to ``base_dir``; errors name ``source``."""
        base_dir = Path(base_dir)
        self.config = config
        urdf = base_dir / config.urdf
        if not urdf.is_file():
            raise ConfigError(f"URDF not found: {urdf}", source=source, key="urdf")
        self.pin_model = pin.buildModelFromUrdf(str(urdf))
        if self.pin_model.nq != DOF or any(j.shortname() != "JointModelRZ" for j in self.pin_model.joints[1:]):
            raise ConfigError("expected a chain of 6 revolute joints about their z axes", source=source, key="urdf")
        gripper = base_dir / config.gripper
        if not gripper.is_file():
            raise ConfigError(f"gripper config not found: {gripper}", source=source, key="gripper")
        self.gripper: GripperConfig = load_gripper(str(gripper))

        self.lower_limits = np.array(self.pin_model.lowerPositionLimit, dtype=np.float64)
        self.upper_limits = np.array(self.pin_model.upperPositionLimit, dtype=np.float64)
        for key, values, pick in (("min_position_rad", config.min_position_rad, np.maximum),
                                  ("max_position_rad", config.max_position_rad, np.minimum)):
            if values is None:
                continue
            for i, v in enumerate(values):
                if not self.lower_limits[i] <= v <= self.upper_limits[i]:
                    raise ConfigError(f"must be within the URDF limits [{self.lower_limits[i]}, "
                                      f"{self.upper_limits[i]}], got {v}", source=source, key=f"{key}[{i}]")
            target = self.lower_limits if pick is np.maximum else self.upper_limits
            target[:] = pick(target, values)
        if np.any(self.lower_limits >= self.upper_limits):
            raise ConfigError("min_position_rad must be below max_position_rad", source=source, key="min_position_rad")
        self.home_q = np.array(config.home_q_rad, dtype=np.float64)
        for i, v in enumerate(self.home_q):
            if not self.lower_limits[i] <= v <= self.upper_limits[i]:
                raise ConfigError(f"outside the joint limits [{self.lower_limits[i]}, {self.upper_limits[i]}], "
                                  f"got {v}", source=source, key=f"home_q_rad[{i}]")
        self.max_velocity = np.array(config.max_velocity_rad_s, dtype=np.float64)
        self.max_acceleration = np.array(config.max_acceleration_rad_s2, dtype=np.float64)
        self.max_jerk = np.array(config.max_jerk_rad_s3, dtype=np.float64)
        cell = base_dir / config.cell
        if not cell.is_file():
            raise ConfigError(f"cell config not found: {cell}", source=source, key="cell")
        self.cell: CellConfig = load_cell(cell)
        self.table_z_m = self.cell.table_z_base_m
        self.table_clearance_m = self.cell.body_clearance_m
        self.controller_period_s = self.cell.controller_period_s

        self.T_flange_tcp = make_transform(None, (0.0, 0.0, self.gripper.flange_to_tcp_m))
        hand_eye = base_dir / config.hand_eye_file if config.hand_eye_file is not None else None
        self.camera_from_hand_eye = hand_eye is not None and hand_eye.is_file()
        self.T_flange_camera = (read_T_flange_camera(hand_eye) if self.camera_from_hand_eye
                                else config.camera_mount.T_flange_camera)

        flange_id = self.pin_model.getFrameId(FLANGE_LINK)
        if flange_id >= len(self.pin_model.frames):
            raise ConfigError(f"the URDF has no link {FLANGE_LINK!r}", source=source, key="urdf")
        joint6 = self.pin_model.frames[flange_id].parentJoint
        flange_placement = self.pin_model.frames[flange_id].placement
        for name, T in (("tcp", self.T_flange_tcp), ("camera", self.T_flange_camera)):
            self.pin_model.addFrame(pin.Frame(name, joint6, flange_id, flange_placement * pin.SE3(T),
                                              pin.FrameType.OP_FRAME))
        self.pin_data = self.pin_model.createData()
        self.link_names = [f.name for f in self.pin_model.frames if f.type == pin.FrameType.BODY]
        self._frame_ids = {name: self.pin_model.getFrameId(name) for name in [*self.link_names, "tcp", "camera"]}
        self._frame_ids["flange"] = flange_id
        # numpy chain for batches: joint placements in their parent joint, and each frame's joint + placement
        self._joint_placements = np.stack([self.pin_model.jointPlacements[i].homogeneous for i in range(1, DOF + 1)])
        self._frame_in_joint = {name: (self.pin_model.frames[fid].parentJoint, self.pin_model.frames[fid].placement
                                       .homogeneous) for name, fid in self._frame_ids.items()}
        self._wide = (self.upper_limits - self.lower_limits) > _TWO_PI

    @classmethod
    def from_config(cls, path: str | Path) -> RobotModel:
        """Load ``configs/robot/*.yaml``; config errors name the file and key."""
        path = Path(path)
        return cls(load_config(path, RobotConfig), path.parent, source=str(path))

    # --- frames -----------------------------------------------------------------------------
    @property
    def frame_names(self) -> list[str]:
        """Frames accepted by fk/jacobian/ik: "flange", "tcp", "camera" and every URDF link."""
        return sorted(self._frame_ids)

    def _frame_id(self, frame: str) -> int:
        return self._frame_ids[frame] if frame in self._frame_ids else self._unknown_frame(frame)

    def _unknown_frame(self, frame: str) -> NoReturn:
        raise ValueError(f"unknown frame {frame!r}; known: {', '.join(self.frame_names)}")

    def _q(self, q: ArrayLike) -> NDArray[np.float64]:
        q = np.asarray(q, dtype=np.float64)
        if q.shape != (DOF,) or not np.all(np.isfinite(q)):
            raise ValueError(f"q must be 6 finite joint angles [rad], got {q!r}")
        return q

    def fk(self, q: ArrayLike, frame: str = "flange") -> NDArray[np.float64]:
        """(4, 4) pose ``T_base_frame`` at configuration q (6,) [rad]."""
        fid = self._frame_id(frame)
        pin.forwardKinematics(self.pin_model, self.pin_data, self._q(q))
        return pin.updateFramePlacement(self.pin_model, self.pin_data, fid).homogeneous.copy()

    def fk_batch(self, Q: ArrayLike, frames: Sequence[str]) -> NDArray[np.float64]:
        """Poses ``T_base_frame`` (N, F, 4, 4) of ``frames`` at configurations Q (N, 6), vectorized."""
        Q = np.asarray(Q, dtype=np.float64)
        if Q.ndim != 2 or Q.shape[1] != DOF:
            raise ValueError(f"Q must be (N, 6) joint angles, got shape {Q.shape}")
        placements = [self._frame_in_joint[f] if f in self._frame_in_joint else self._unknown_frame(f) for f in frames]
        c, s = np.cos(Q), np.sin(Q)
        joints = np.empty((DOF + 1, len(Q), 4, 4))
        joints[0] = np.eye(4)
        T = np.broadcast_to(np.eye(4), (len(Q), 4, 4))
        for i in range(DOF):
            M = self._joint_placements[i]
            # M @ Rz(q): only the first two columns of M rotate
            Ti = np.empty((len(Q), 4, 4))
            Ti[:, :, 0] = c[:, i, None] * M[:, 0] + s[:, i, None] * M[:, 1]
            Ti[:, :, 1] = -s[:, i, None] * M[:, 0] + c[:, i, None] * M[:, 1]
            Ti[:, :, 2:] = M[:, 2:]
            T = T @ Ti
            joints[i + 1] = T
        return np.stack([joints[j] @ P for j, P in placements], axis=1)

    def jacobian(self, q: ArrayLike, frame: str = "tcp") -> NDArray[np.float64]:
        """(6, 6) geometric Jacobian of ``frame`` at q, LOCAL_WORLD_ALIGNED, rows [v; w].

        ``v`` is the velocity of the frame origin and ``w`` the angular velocity, both expressed
        in base axes: ``[v; w] = J @ qd``.
        """
        fid = self._frame_id(frame)
        return pin.computeFrameJacobian(self.pin_model, self.pin_data, self._q(q), fid,
                                        pin.ReferenceFrame.LOCAL_WORLD_ALIGNED).copy()

    # --- inverse kinematics -------------------------------------------------------------------
    def ik(
        self,
        T_base_target: ArrayLike,
        q_seed: ArrayLike,
        frame: str = "tcp",
        *,
        pos_tol_m: float = 1e-5,
        rot_tol_rad: float = 1e-4,
        max_iterations: int = 60,
        num_attempts: int = 8,
        seed: int | np.random.Generator = 0,
    ) -> IKResult:
        """Damped least-squares IK for ``frame`` to reach ``T_base_target`` (4, 4).

        Each attempt runs CLIK with the world-aligned error [p_des - p; log3(R_des R^T)] and a
        clipped step, keeping q inside the joint limits.  Attempt 0 starts at ``q_seed``; the
        others at ``q_seed`` plus N(0, 0.4 rad) noise and at uniform samples within pi of the seed
        (alternating).  Joints with more than 2pi of range are unwrapped toward the seed.  Never
        raises for an unreachable pose: returns ``success=False`` with the best attempt.  A seed
        is abandoned early when its error stalls.
        Defaults are 0.01 mm and 0.006 deg, ten times tighter than 0.1 mm / 0.05 deg.
        """
        T_target = np.asarray(T_base_target, dtype=np.float64)
        if T_target.shape != (4, 4) or not np.all(np.isfinite(T_target)):
            raise ValueError(f"T_base_target must be a finite (4, 4) transform, got shape {T_target.shape}")
        fid = self._frame_id(frame)
        q_seed = np.clip(self._q(q_seed), self.lower_limits, self.upper_limits)
        rng = None  # made on the first retry: most solves succeed from the seed
        p_des, R_des = T_target[:3, 3], T_target[:3, :3]
        lo, hi = self.lower_limits, self.upper_limits
        model, data = self.pin_model, self.pin_data
        lwa = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED
        best = (math.inf, q_seed, math.inf, math.inf)
        total = 0
        for attempt in range(num_attempts):
            if attempt == 1:
                rng = seed if isinstance(seed, np.random.Generator) else np.random.default_rng(seed)
            if attempt == 0:
                q = q_seed.copy()
            elif attempt % 2:
                q = np.clip(q_seed + rng.normal(0.0, 0.4, DOF), lo, hi)
            else:
                q = rng.uniform(np.maximum(lo, q_seed - math.pi), np.minimum(hi, q_seed + math.pi))
            attempt_best, last_gain = math.inf, 0
            for it in range(max_iterations):
                total += 1
                J = pin.computeFrameJacobian(model, data, q, fid, lwa)
                M = data.oMf[fid]
                dp = p_des - M.translation
                dw = pin.log3(R_des @ M.rotation.T)
                pos_err, rot_err = float(np.linalg.norm(dp)), float(np.linalg.norm(dw))
                cost = pos_err + 0.1 * rot_err
                if cost < best[0]:
                    best = (cost, q.copy(), pos_err, rot_err)
                if pos_err <= pos_tol_m and rot_err <= rot_tol_rad:
                    return IKResult(True, self._unwrap_toward(q, q_seed), pos_err, rot_err, total)
                if cost < 0.9 * attempt_best:
                    attempt_best, last_gain = cost, it
                elif it - last_gain >= _STALL_ITERATIONS:  # stuck (unreachable, or at a limit): next seed
                    break
                dq = J.T @ np.linalg.solve(J @ J.T + _DAMPING, np.concatenate((dp, dw)))
                step = np.max(np.abs(dq))
                if step > 0.5:  # far from the goal or near a singularity: keep the linearization valid
                    dq *= 0.5 / step
                q = np.clip(q + dq, lo, hi)
        _, q, pos_err, rot_err = best
        return IKResult(False, q, pos_err, rot_err, total)

    def _unwrap_toward(self, q: NDArray[np.float64], q_ref: NDArray[np.float64]) -> NDArray[np.float64]:
        """Shift joints with > 2pi range by multiples of 2pi toward q_ref, staying inside the limits."""
        out = q.copy()
        for i in np.flatnonzero(self._wide):
            for k in (-2, -1, 1, 2):
                cand = q[i] + k * _TWO_PI
                inside = self.lower_limits[i] <= cand <= self.upper_limits[i]
                if inside and abs(cand - q_ref[i]) < abs(out[i] - q_ref[i]):
                    out[i] = cand
        return out

    # --- tool and camera ------------------------------------------------------------------------
    def grasp_to_tcp(self, T_base_grasp: ArrayLike) -> NDArray[np.float64]:
        """GraspNet gripper-frame pose(s) (..., 4, 4) (x = approach) -> TCP pose(s) (z = approach)."""
        return self.gripper.tcp_poses(T_base_grasp)
