"""The mock backend's physics mode (``mock.physics: mujoco``, issue 17): grasps decided by contact.

:class:`MockPhysics` wraps a :class:`sim.physics.PhysicsWorld` built from the mock's scene and keeps
the renderer's :class:`sim.world.World` in step with it, so the mock camera renders the current
physics state with the usual noise model.  The mock devices call it instead of the analytic path:

* ``MockRobot.execute`` -> :meth:`MockPhysics.follow`: the hand is driven along the TCP of the
  executed joint samples (below);
* ``MockGripper.close`` -> :meth:`MockPhysics.close`: the fingers close under the force limit; an
  object is detected by VGN's rule (:meth:`sim.physics.PhysicsWorld.grip_status`: a finger touches
  an object and the opening is above ``grasp.min_opening_fraction`` of the maximum), also when
  the fingers hold two objects;
* ``MockGripper.open`` -> :meth:`MockPhysics.open`: the fingers open, the physics settles, and
  every object that ended outside the cell's workspace footprint leaves the world (the drop at the
  place pose, and VGN's pruning of objects pushed off the workspace);
* ``MockGripper.width`` -> :meth:`MockPhysics.opening_m`: the finger opening now (so the app's
  VERIFY after the lift sees a grasp that slipped as a closed gripper).

How the hand follows the arm: the TCP of every executed sample (``model.fk_batch(q, ["tcp"])``,
moved into the table frame with ``invert(T_base_table)``) is thinned to waypoints at most
:data:`MAX_STEP_M` (2 cm) apart in position and :data:`MAX_STEP_RAD` (0.1 rad) in rotation, plus
the last sample.  The hand's mocap target then goes from waypoint to waypoint in the trajectory's
own time between them (:meth:`sim.physics.PhysicsWorld.move_tcp` interpolates every physics step),
so the hand moves at the arm's speed, never jumps, and its contacts push whatever it sweeps
through.  The thinning only replaces the TCP's arc by 2 cm chords (a few tenths of a millimetre
off the arc for the CR5's motions), and keeps a long motion to a few hundred target updates.

Example:
    >>> physics = MockPhysics.create(config, scene, library, world, model, base_dir)  # doctest: +SKIP
    >>> physics.follow(trajectory.q, trajectory.period_s)                             # doctest: +SKIP
    >>> physics.close().object_detected                                               # doctest: +SKIP
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.spatial.transform import Rotation

from estimator.cell import Box
from estimator.config import resolve_path
from estimator.geometry import invert
from robot_app.backends.base import GraspResult
from robot_app.backends.mock.config import MockConfig
from robot_app.kinematics import RobotModel
from sim.objects import ObjectLibrary
from sim.physics import DEFAULT_PHYSICS_CONFIG, GraspStatus, PhysicsWorld, load_physics_config
from sim.scenes import Scene
from sim.world import World

__all__ = ["MAX_STEP_M", "MAX_STEP_RAD", "MockPhysics", "tcp_waypoints"]

#: Waypoint spacing of the hand's path: position [m] and rotation [rad] (module docstring).
MAX_STEP_M = 0.02
MAX_STEP_RAD = 0.1
#: After a release: simulate until every object moves slower than this [m/s], or for at most this long [s].
SETTLE_SPEED_M_S = 0.01
SETTLE_MAX_S = 1.5


def tcp_waypoints(T_table_tcp: NDArray[np.float64], max_step_m: float = MAX_STEP_M,
                  max_step_rad: float = MAX_STEP_RAD) -> NDArray[np.int64]:
    """Indices of the samples kept as waypoints of a TCP path (module docstring).

    Args:
        T_table_tcp: (N, 4, 4) TCP poses, one per trajectory sample.

    Returns:
        Increasing indices into the samples: each kept sample is the first one at least
        ``max_step_m`` or ``max_step_rad`` from the previous kept one; the last sample is always
        kept and the first (the hand's current pose) never.
    """
    keep, last = [], 0
    rotations = Rotation.from_matrix(T_table_tcp[:, :3, :3])
    for k in range(1, len(T_table_tcp)):
        moved = np.linalg.norm(T_table_tcp[k, :3, 3] - T_table_tcp[last, :3, 3])
        turned = (rotations[k] * rotations[last].inv()).magnitude()
        if moved >= max_step_m or turned >= max_step_rad:
            keep.append(k)
            last = k
    if len(T_table_tcp) > 1 and (not keep or keep[-1] != len(T_table_tcp) - 1):
        keep.append(len(T_table_tcp) - 1)
    return np.array(keep, dtype=np.int64)


class MockPhysics:
    """The mock's physics world and its link to the renderer (module docstring).

    Args:
        physics: the MuJoCo world (objects at the scene's poses, hand at the robot's TCP).
        world: the renderer's world; its poses are overwritten from ``physics`` after every action.
        model: the robot (FK of the executed samples).
        footprint: the workspace in the table frame, unbounded in z: objects outside it after a
            release leave the world.
    """

    def __init__(self, physics: PhysicsWorld, world: World, model: RobotModel, footprint: Box) -> None:
        self.physics = physics
        self.world = world
        self.model = model
        self.footprint = footprint
        self._T_table_base = invert(model.cell.T_base_table)

    @classmethod
    def create(cls, config: MockConfig, scene: Scene, library: ObjectLibrary, world: World, model: RobotModel,
               q: ArrayLike, footprint: Box, base_dir: Path | None = None) -> MockPhysics:
        """The physics world of ``scene`` on ``world``'s table, settled, with the open hand at the TCP of ``q``.

        ``config.physics_config`` (null: :data:`sim.physics.DEFAULT_PHYSICS_CONFIG`) is resolved against
        ``base_dir`` like the mock's other paths; the friction draw is seeded by ``config.seed``.
        """
        path = resolve_path(config.physics_config, base_dir) if config.physics_config else DEFAULT_PHYSICS_CONFIG
        physics = PhysicsWorld.from_scene(scene, library, load_physics_config(path), model.gripper,
                                          seed=config.seed, table=world.table)
        self = cls(physics, world, model, footprint)
        physics.reset_hand(self._tcp_in_table(np.asarray(q, dtype=np.float64)[None])[0], model.gripper.max_width_m)
        physics.settle(SETTLE_MAX_S, SETTLE_SPEED_M_S)
        self.sync()
        return self

    def _tcp_in_table(self, Q: NDArray[np.float64]) -> NDArray[np.float64]:
        return self._T_table_base @ self.model.fk_batch(Q, ["tcp"])[:, 0]

    def sync(self) -> None:
        """Copy the physics' object poses into the renderer's world (dropping objects no longer in it)."""
        poses = self.physics.object_poses()
        for i in self.world.object_ids:
            if i not in poses:
                self.world.remove_object(i)
        for i, T in poses.items():
            self.world.move_object(i, T)

    def follow(self, q: ArrayLike, period_s: float) -> None:
        """Drive the hand along the TCP of joint samples ``q`` (T, 6), one every ``period_s`` [s]."""
        Q = np.asarray(q, dtype=np.float64)
        T_table_tcp = self._tcp_in_table(Q)
        previous = 0
        for k in tcp_waypoints(T_table_tcp):
            self.physics.move_tcp(T_table_tcp[k], (k - previous) * period_s)
            previous = int(k)
        self.sync()

    def close(self) -> GraspResult:
        """Close under the force limit; held by VGN's rule (module docstring)."""
        self.physics.close(self.physics.config.grasp.close_duration_s)
        self.sync()
        # A real gripper senses a stalled close, not how many objects stall it: two held objects
        # are a detection too (the app's VERIFY and the drop decide what the attempt achieved).
        status, _ = self.physics.grip_status()
        return GraspResult(self.physics.opening_m(), status in (GraspStatus.SUCCESS, GraspStatus.SEVERAL_OBJECTS))

    def open(self, width_m: float | None = None) -> list[int]:
        """Open to ``width_m`` (default the maximum), settle, and remove what lies outside the footprint.

        Returns:
            Ids of the objects removed (dropped or pushed off the workspace).
        """
        g = self.model.gripper
        self.physics.set_opening(g.max_width_m if width_m is None else width_m,
                                 self.physics.config.grasp.close_duration_s)
        self.physics.settle(SETTLE_MAX_S, SETTLE_SPEED_M_S)
        removed = self.physics.prune(self.footprint)
        self.sync()
        return removed

    def opening_m(self) -> float:
        """The finger opening now [m]."""
        return self.physics.opening_m()
