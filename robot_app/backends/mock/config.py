"""Settings of the mock backend: the simulated table, camera, mount error, friction and faults."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal

from estimator.config import check
from sim.noise import DepthNoiseConfig
from sim.scenes import SceneConfig

__all__ = ["MockBoardConfig", "MockConfig", "MockFault"]


@dataclass(frozen=True)
class MockFault:
    """A fault injected into the mock devices.

    Attributes:
        kind: ``alarm``, ``estop``, ``collision`` or ``disconnect`` (robot, raised during the
            ``at_call``-th ``execute``), or ``camera_timeout`` (raised by the ``at_call``-th ``read``).
        at_call: 1-based index of the call that fails.
        at_fraction: how far through the trajectory the arm gets before the fault (robot faults).
    """

    kind: Literal["alarm", "estop", "collision", "disconnect", "camera_timeout"]
    at_call: int
    at_fraction: float = 0.5

    def __post_init__(self) -> None:
        check(self.at_call >= 1, "at_call", f"must be >= 1, got {self.at_call}")
        check(0.0 <= self.at_fraction <= 1.0, "at_fraction", f"must be in [0, 1], got {self.at_fraction}")


@dataclass(frozen=True)
class MockBoardConfig:
    """A printed calibration board lying in the mock world (hand-eye calibration dry runs).

    Attributes:
        image: path of the board image (PNG) to texture the plane with.
        size_m: printed size (width, height) [m].
        pose_in_table_xyz_m, pose_in_table_rpy_rad: the board frame in the table frame (the printed
            side faces the board's -z, so rpy (pi, 0, 0) lays it face up on the table).
    """

    image: str
    size_m: tuple[float, float]
    pose_in_table_xyz_m: tuple[float, float, float] = (0.0, 0.0, 0.001)
    pose_in_table_rpy_rad: tuple[float, float, float] = (3.141592653589793, 0.0, 0.0)


@dataclass(frozen=True)
class MockConfig:
    """The simulated world behind MockRobot, MockCamera and MockGripper.

    Attributes:
        seed: seeds the scene, the depth noise and the mount error.
        scene: how the objects are laid out (``sim.scenes.SceneConfig``); the table
            frame is the cell's (origin at the workspace centre) and so is the workspace size.
        scene_file: a saved scene (JSON) to use instead of generating one.
        image_size: mock camera resolution (a D435 colour stream).
        depth_noise: RealSense-like depth noise; null = exact depth.
        mount_error_m, mount_error_deg: the *true* camera mount differs from the configured
            ``T_flange_camera`` by a random rigid motion of this size (calibration error).
        friction_mu: a grasp holds when its force-closure mu is at most this.
        grasp_depth_m: fingertip-to-contact-line distance used when the mock gripper closes [m].
        time_scale: 0 runs motions instantly; 1 sleeps for their real duration.
        position_tolerance_rad: the mock controller rejects samples this far outside the limits.
        faults: injected faults.
        board: an optional calibration board on the table.
        physics: ``none`` (default): the fast analytic mock: a grasp is decided by the grasp analysis
            at the pose the arm reached and the object is glued to the TCP; nothing else moves.
            ``mujoco``: the robot drives a simulated hand through a MuJoCo world built from the
            same scene (``robot_app.backends.mock.physics``): the approach may push objects, the
            gripper closes under its force limit, a grasp holds by VGN's rule (fingers touch an
            object, opening above 10 % of the maximum), a released object falls, and objects
            outside the workspace after a release leave the world; ``friction_mu`` and
            ``grasp_depth_m`` are then unused (friction comes from the physics config).
        physics_config: the physics settings (``sim.physics.PhysicsConfig``) for ``mujoco``;
            null = the repository's ``configs/world/physics.yaml``; a relative path is resolved
            against the app config's folder, like ``scene_file``.
    """

    seed: int = 0
    scene: SceneConfig = field(default_factory=SceneConfig)
    scene_file: str | None = None
    image_size: Literal["640x480", "1280x720"] = "640x480"
    depth_noise: DepthNoiseConfig | None = field(default_factory=DepthNoiseConfig)
    mount_error_m: float = 0.002
    mount_error_deg: float = 0.5
    friction_mu: float = 0.5
    grasp_depth_m: float = 0.015
    time_scale: float = 0.0
    position_tolerance_rad: float = 1e-6
    faults: list[MockFault] = field(default_factory=list)
    board: MockBoardConfig | None = None
    physics: Literal["none", "mujoco"] = "none"
    physics_config: str | None = None

    def __post_init__(self) -> None:
        check(self.seed >= 0, "seed", f"must be >= 0, got {self.seed}")
        check(self.mount_error_m >= 0, "mount_error_m", "must be >= 0")
        check(self.mount_error_deg >= 0, "mount_error_deg", "must be >= 0")
        check(0 < self.friction_mu <= 2.0, "friction_mu", f"must be in (0, 2], got {self.friction_mu}")
        check(self.grasp_depth_m >= 0, "grasp_depth_m", "must be >= 0")
        check(self.time_scale >= 0, "time_scale", "must be >= 0")
