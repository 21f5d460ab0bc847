"""Mock robot, camera and gripper sharing one simulated world (``sim``).

* ``MockRobot`` holds the joint state and executes trajectories like a strict controller: it
  rejects (``RobotCommandError``) a trajectory that does not start at the current joints or has a
  sample outside the position/velocity/acceleration limits, runs instantly or at ``time_scale``,
  and raises the injected faults part-way through a motion (the arm stops where it got to and
  refuses further motion until ``clear_errors``).
* ``MockCamera`` renders the world from ``T_base_flange(q) @ T_flange_camera_true``, where the
  *true* mount differs from the configured one by the configured error, with RealSense-like depth
  noise, and composites an optional calibration board.
* ``MockGripper`` on ``close`` runs the shared grasp analysis at the TCP pose the arm actually
  reached: the grasp holds when the open gripper does not collide, the fingers touch one object
  and its force-closure mu is at most ``friction_mu``.  A held object moves with the TCP and
  leaves the world when released outside the workspace (the drop zone); released inside, it falls
  back to where it was picked.

With ``mock.physics: mujoco`` the robot, the gripper and the camera act on a MuJoCo world instead
(``robot_app.backends.mock.physics``): the hand follows the executed trajectories, grasps are
decided by contact, and the camera renders the physics' current object poses.

Everything is seeded by ``MockConfig.seed``.
"""

from __future__ import annotations

import dataclasses
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING

import cv2
import numpy as np
from numpy.typing import NDArray
from scipy.spatial.transform import Rotation

from estimator.analysis import GraspAnalysis, analyze
from estimator.cell import Box
from estimator.config import resolve_path
from estimator.geometry import PinholeCamera, invert, make_transform
from robot_app.backends.base import (
    Camera,
    CameraTimeout,
    DeviceNotConnectedError,
    GraspResult,
    Gripper,
    RGBDFrame,
    Robot,
    RobotAlarm,
    RobotCollision,
    RobotCommandError,
    RobotConnectionError,
    RobotError,
    RobotEStop,
    RobotState,
)
from robot_app.backends.mock.config import MockConfig, MockFault
from robot_app.kinematics import RobotModel
from robot_app.planning import LIMIT_TOLERANCE, check_limits
from robot_app.trajectory import Trajectory
from sim.board_render import render_plane_texture
from sim.objects import ObjectLibrary
from sim.scenes import Scene, generate_scene
from sim.world import World

if TYPE_CHECKING:
    from robot_app.backends.mock.physics import MockPhysics

__all__ = ["MockCamera", "MockGripper", "MockRobot", "MockWorld", "make_mock_devices"]

MODE_IDLE, MODE_ERROR, MODE_COLLISION = 5, 9, 11
_FAULT_ERRORS: dict[str, type[RobotError]] = {
    "alarm": RobotAlarm, "estop": RobotEStop, "collision": RobotCollision, "disconnect": RobotConnectionError,
}


def perturbation(rng: np.random.Generator, translation_m: float, rotation_deg: float) -> NDArray[np.float64]:
    """A rigid motion with a random direction, ``translation_m`` long and ``rotation_deg`` about a random axis."""
    axis = rng.normal(size=3)
    direction = rng.normal(size=3)
    R = Rotation.from_rotvec(np.deg2rad(rotation_deg) * axis / np.linalg.norm(axis)).as_matrix()
    return make_transform(R, translation_m * direction / np.linalg.norm(direction))


@dataclass
class MockWorld:
    """State shared by the three mock devices.

    Attributes:
        config: the mock settings.
        model: the robot model (limits, FK, configured mount).
        world: the objects on the table.
        T_flange_camera_true: the camera mount the renderer uses (configured mount x error).
        camera: mock camera intrinsics.
        q: current joint positions [rad].
        held: id of the object in the gripper, or None.
        opening_m: current gripper opening [m].
        executed: every trajectory the robot accepted (for tests: nothing moves after a fault).
        stops: how many times ``stop`` was called.
        removed: the objects that left the world, in order (dropped outside the workspace).
        physics: the MuJoCo world of ``mock.physics: mujoco`` (None: the analytic mock).
    """

    config: MockConfig
    model: RobotModel
    world: World
    T_flange_camera_true: NDArray[np.float64]
    camera: PinholeCamera
    q: NDArray[np.float64]
    held: int | None = None
    T_tcp_held: NDArray[np.float64] | None = None
    T_table_held_origin: NDArray[np.float64] | None = None
    opening_m: float = 0.0
    fault: RobotError | None = None
    executed: list[Trajectory] = field(default_factory=list)
    stops: int = 0
    execute_calls: int = 0
    read_calls: int = 0
    removed: list[int] = field(default_factory=list)
    physics: MockPhysics | None = None

    @classmethod
    def create(cls, config: MockConfig, model: RobotModel, library: ObjectLibrary | None = None,
               base_dir: Path | None = None) -> MockWorld:
        """Build the world from the config: generated (or loaded) scene on the cell's workspace, true
        mount, home pose."""
        rng = np.random.default_rng(config.seed)
        library = library or ObjectLibrary()
        if config.scene_file is not None:
            scene = Scene.load(resolve_path(config.scene_file, base_dir))
        else:
            scene_config = dataclasses.replace(config.scene, workspace_size_m=model.cell.workspace_size_m)
            scene = generate_scene(library, scene_config, seed=config.seed)
        camera = PinholeCamera.d435_640x480() if config.image_size == "640x480" else PinholeCamera.d435_1280x720()
        mount_error = perturbation(rng, config.mount_error_m, config.mount_error_deg)
        shared = cls(config=config, model=model, world=World.from_scene(scene, library),
                     T_flange_camera_true=model.T_flange_camera @ mount_error, camera=camera,
                     q=model.home_q.copy(), opening_m=model.gripper.max_width_m)
        if config.physics == "mujoco":
            from robot_app.backends.mock.physics import MockPhysics  # MuJoCo only when asked for

            shared.physics = MockPhysics.create(config, scene, library, shared.world, model, shared.q,
                                                shared.footprint, base_dir)
        return shared

    @property
    def T_base_table(self) -> NDArray[np.float64]:
        """(4, 4) the table frame in the robot base: the cell's."""
        return self.model.cell.T_base_table

    @property
    def footprint(self) -> Box:
        """The workspace area in the table frame, unbounded in z (where a released object falls back)."""
        return self.model.cell.workspace_table().grown(below_m=np.inf, above_m=np.inf)

    def fault_for(self, kind_calls: tuple[str, ...], call: int) -> MockFault | None:
        for fault in self.config.faults:
            if fault.kind in kind_calls and fault.at_call == call:
                return fault
        return None

    def T_table_tcp(self) -> NDArray[np.float64]:
        return invert(self.T_base_table) @ self.model.fk(self.q, "tcp")

    def T_table_camera(self) -> NDArray[np.float64]:
        return invert(self.T_base_table) @ self.model.fk(self.q, "flange") @ self.T_flange_camera_true

    def analytic_grasp(self, T_table_tip: NDArray[np.float64], opening_m: float) -> tuple[bool, GraspAnalysis]:
        """The analytic mock's verdict on closing the gripper with its fingertip line at ``T_table_tip``.

        ``T_table_tip`` (4, 4) is the grasp frame (x = approach, y = closing) at the fingertips in the
        table frame, the fingers opened to ``opening_m`` [m].  Returns (holds, the analysis of that
        one grasp); :meth:`analytic_grasps` says when a grasp holds.
        """
        holds, result = self.analytic_grasps(T_table_tip[None], opening_m)
        return bool(holds[0]), result

    def analytic_grasps(self, T_table_tip: NDArray[np.float64], opening_m: NDArray[np.float64] | float,
                        ) -> tuple[NDArray[np.bool_], GraspAnalysis]:
        """:meth:`analytic_grasp` for (N, 4, 4) fingertip poses and (N,) or one opening [m].

        A grasp holds when the gripper boxes are collision-free, the fingers close on one object and
        its force-closure mu is at most ``friction_mu``.  Returns ((N,) holds, their analysis).
        """
        R = T_table_tip[:, :3, :3]
        t = T_table_tip[:, :3, 3] - self.config.grasp_depth_m * R[:, :, 0]
        result = analyze(self.world.analysis_scene(), R, t, opening_m, self.config.grasp_depth_m, self.model.gripper)
        holds = (~result.collision & (result.object_id >= 0)
                 & (result.mu > 0) & (result.mu <= self.config.friction_mu + 1e-9))
        return holds, result

    def candidates_held(self, ranked: list[tuple[int, NDArray[np.float64]]],
                        width_m: NDArray[np.float64]) -> NDArray[np.bool_]:
        """(K,) :meth:`analytic_grasps` of selection's ranked candidates [(index, T_base_grasp at the
        fingertips)], each opened as the gripper opens for ``width_m[index]``."""
        if not ranked:
            return np.zeros(0, dtype=bool)
        T_table_base = invert(self.T_base_table)
        holds, _ = self.analytic_grasps(np.array([T_table_base @ T for _, T in ranked]),
                                        np.array([self.model.gripper.opening_for(width_m[i]) for i, _ in ranked]))
        return holds

    def carry_held(self) -> None:
        if self.held is not None:
            self.world.move_object(self.held, self.T_table_tcp() @ self.T_tcp_held)

    def count_objects(self) -> int:
        """Objects still on the table (held objects count until they are dropped)."""
        return len(self.world)


class _MockDevice:
    def __init__(self, shared: MockWorld) -> None:
        self.shared = shared
        self._connected = False

    @property
    def is_connected(self) -> bool:
        return self._connected

    def connect(self) -> None:
        if self._connected:
            raise DeviceNotConnectedError(f"{type(self).__name__} is already connected")
        self._connected = True

    def disconnect(self) -> None:
        self._connected = False


class MockRobot(_MockDevice, Robot):
    """The simulated CR5 (module docstring)."""

    def _require_link(self) -> None:
        self._require_connected()
        if isinstance(self.shared.fault, RobotConnectionError):
            raise RobotConnectionError("mock controller connection dropped")

    def joint_positions(self) -> NDArray[np.float64]:
        self._require_link()
        return self.shared.q.copy()

    def state(self) -> RobotState:
        self._require_link()
        fault = self.shared.fault
        mode = MODE_COLLISION if isinstance(fault, RobotCollision) else MODE_ERROR if fault else MODE_IDLE
        return RobotState(self.shared.q.copy(), mode, enabled=fault is None, error=fault is not None)

    def execute(self, trajectory: Trajectory, timeout_s: float | None = None) -> None:
        self._require_link()
        s = self.shared
        if s.fault is not None:
            raise type(s.fault)(f"mock controller refuses motion after a fault: {s.fault}")
        gap = float(np.max(np.abs(trajectory.q[0] - s.q)))
        if gap > 1e-3:
            raise RobotCommandError("execute", -1, f"trajectory starts {gap:.4f} rad from the current joints")
        report = check_limits(trajectory, s.model)
        worst = max(report.position, report.velocity, report.acceleration)
        if worst > 1.0 + LIMIT_TOLERANCE + s.config.position_tolerance_rad:
            raise RobotCommandError("execute", -40001, f"sample outside the joint limits ({worst:.4f} x limit)")
        s.execute_calls += 1
        fault = s.fault_for(tuple(_FAULT_ERRORS), s.execute_calls)
        end = len(trajectory) - 1 if fault is None else int(round(fault.at_fraction * (len(trajectory) - 1)))
        if s.config.time_scale > 0:
            time.sleep(s.config.time_scale * end * trajectory.period_s)
        s.executed.append(trajectory)
        s.q = trajectory.q[end].copy()
        if s.physics is not None:
            s.physics.follow(trajectory.q[: end + 1], trajectory.period_s)
        else:
            s.carry_held()
        if fault is not None:
            s.fault = _FAULT_ERRORS[fault.kind](f"injected {fault.kind} during motion {s.execute_calls}")
            raise s.fault

    def stop(self) -> None:
        self.shared.stops += 1

    def clear_errors(self) -> None:
        self._require_connected()
        if not isinstance(self.shared.fault, RobotConnectionError):
            self.shared.fault = None


class MockCamera(_MockDevice, Camera):
    """The simulated wrist D435 (module docstring)."""

    def __init__(self, shared: MockWorld, base_dir: Path | None = None) -> None:
        super().__init__(shared)
        self._rng = np.random.default_rng(shared.config.seed + 1)
        self._intrinsics = shared.camera
        self._board = None
        board = shared.config.board
        if board is not None:
            path = resolve_path(board.image, base_dir)
            image = cv2.imread(str(path), cv2.IMREAD_GRAYSCALE)
            if image is None:
                raise FileNotFoundError(f"mock board image not found or unreadable: {path}")
            T = make_transform(Rotation.from_euler("xyz", board.pose_in_table_rpy_rad).as_matrix(),
                               board.pose_in_table_xyz_m)
            self._board = (image, tuple(board.size_m), T)

    @property
    def intrinsics(self) -> PinholeCamera:
        return self._intrinsics

    def read(self, timeout_s: float = 5.0) -> RGBDFrame:
        self._require_connected()
        s = self.shared
        s.read_calls += 1
        if s.fault_for(("camera_timeout",), s.read_calls) is not None:
            raise CameraTimeout(f"injected: no frame within {timeout_s} s (read {s.read_calls})")
        T_table_camera = s.T_table_camera()
        render = s.world.render(T_table_camera, s.camera, noise=s.config.depth_noise, rng=self._rng)
        color, depth = render.color, render.depth_m
        if self._board is not None:
            image, size_m, T_table_board = self._board
            plane = render_plane_texture(image, size_m, invert(T_table_camera) @ T_table_board, s.camera.K,
                                         (s.camera.width, s.camera.height), background_color=color,
                                         background_depth_m=depth, blur_sigma_px=0.7, noise_std=2.0, rng=self._rng)
            color, depth = plane.color, plane.depth_m
        return RGBDFrame(color=color, depth_m=depth.astype(np.float32), intrinsics=self._intrinsics,
                         stamp_s=time.monotonic())


class MockGripper(_MockDevice, Gripper):
    """The simulated gripper (module docstring)."""

    def open(self, width_m: float | None = None, timeout_s: float = 5.0) -> None:
        self._require_connected()
        s = self.shared
        if s.physics is not None:
            s.removed.extend(s.physics.open(width_m))
            s.opening_m = s.physics.opening_m()
            return
        if s.held is not None:
            p = s.world.pose(s.held)[:3, 3]
            if s.footprint.contains(p)[0]:  # released over the workspace: it falls back
                s.world.move_object(s.held, s.T_table_held_origin)
            else:
                s.world.remove_object(s.held)
                s.removed.append(s.held)
            s.held = s.T_tcp_held = s.T_table_held_origin = None
        s.opening_m = s.model.gripper.opening_for(width_m)

    def close(self, timeout_s: float = 5.0) -> GraspResult:
        self._require_connected()
        s = self.shared
        g = s.model.gripper
        if s.physics is not None:
            result = s.physics.close()
            s.opening_m = result.width_m
            return result
        if s.held is not None:
            return GraspResult(s.opening_m, True)
        if len(s.world) == 0:
            s.opening_m = g.min_width_m
            return GraspResult(s.opening_m, False)
        T_table_tcp = s.T_table_tcp()
        ok, result = s.analytic_grasp(T_table_tcp @ invert(g.T_grasp_tcp), s.opening_m)
        if not ok:
            s.opening_m = g.min_width_m
            return GraspResult(s.opening_m, False)
        s.held = int(result.object_id[0])
        s.T_table_held_origin = s.world.pose(s.held)
        s.T_tcp_held = invert(T_table_tcp) @ s.T_table_held_origin
        s.opening_m = float(result.contact_width[0])
        return GraspResult(s.opening_m, True)

    def width(self) -> float:
        self._require_connected()
        s = self.shared
        if s.physics is not None:
            s.opening_m = s.physics.opening_m()
        return s.opening_m


def make_mock_devices(config: MockConfig, model: RobotModel, base_dir: Path | None = None,
                      library: ObjectLibrary | None = None) -> tuple[MockWorld, MockRobot, MockCamera, MockGripper]:
    """The shared world and its three devices (not yet connected)."""
    shared = MockWorld.create(config, model, library=library, base_dir=base_dir)
    return shared, MockRobot(shared), MockCamera(shared, base_dir), MockGripper(shared)
