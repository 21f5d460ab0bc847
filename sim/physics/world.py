"""A MuJoCo world of library objects on the table, with a mocap-driven parallel-jaw gripper.

Frames: the table frame (z up, table top z = 0) is MuJoCo's world frame; object poses are
``T_table_object`` in the library's object frames; hand poses are given as ``T_table_tcp`` (the
gripper's TCP, z = approach) or, for :meth:`PhysicsWorld.execute_grasp`, as the grasp frame
``T_table_grasp`` (x = approach, y = closing) whose TCP is ``gripper.tcp_poses(T_table_grasp)``
(the pose the robot's TCP goes to, e.g. ``robot_app.selection.execution_pose``).  Model layout and
why the hand is a welded mocap body: :mod:`sim.physics.model`.

Every object of the world has a body from the start; :meth:`PhysicsWorld.remove_object` parks it
(collisions off, gravity compensated, far below the table) and :meth:`PhysicsWorld.place_object`
brings it back, so removing is cheap and never recompiles the model.

Example:
    >>> from sim.physics import PhysicsWorld
    >>> world = PhysicsWorld.from_scene(scene, library, seed=0)        # doctest: +SKIP
    >>> world.settle(max_time_s=2.0)                                   # doctest: +SKIP
    >>> outcome = world.execute_grasp(T_table_grasp, width_m=0.08)     # doctest: +SKIP
    >>> outcome.success, outcome.object_id, outcome.status             # doctest: +SKIP
"""

from __future__ import annotations

import enum
import time
from dataclasses import dataclass

import mujoco
import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.spatial.transform import Rotation, Slerp

from estimator.cell import Box
from estimator.geometry import invert, make_transform
from estimator.gripper import GripperConfig, gripper_path, load_gripper
from sim.objects import ObjectLibrary
from sim.physics.collision import convex_parts
from sim.physics.config import PhysicsConfig
from sim.physics.model import BoxWalls, build_mjcf
from sim.scenes import Scene
from sim.world import TableConfig

__all__ = ["DEFAULT_GRIPPER_PATH", "GraspOutcome", "GraspStatus", "PhysicsState", "PhysicsWorld", "StepStats"]

DEFAULT_GRIPPER_PATH = gripper_path("ag95")
#: The hand waits this high above the table centre, pointing down, when not in use [m].
PARK_HEIGHT_M = 0.5
_PARK_DEPTH_M = -5.0  # removed objects wait below the table, 0.5 m apart


class GraspStatus(str, enum.Enum):
    """Why :meth:`PhysicsWorld.execute_grasp` ended as it did."""

    SUCCESS = "success"
    PREGRASP_COLLISION = "pregrasp_collision"  # the hand touches something at the pre-grasp pose
    NOTHING_HELD = "nothing_held"              # no finger touches an object after the lift
    CLOSED = "closed"                          # an object touches, but the opening is at most 10 %
    SEVERAL_OBJECTS = "several_objects"        # the fingers touch more than one object


@dataclass(frozen=True)
class GraspOutcome:
    """Result of one simulated grasp (an expected outcome is a value, not an exception).

    Attributes:
        success: VGN's rule: the fingers touch exactly one object and the opening after the lift
            is above ``min_opening_fraction`` of the maximum.
        object_id: the held object (None unless ``success``).
        status: the reason.
        opening_m: finger opening after the lift [m].
        sim_time_s: simulated duration of the attempt [s].
        wall_time_s: wall-clock duration [s].
    """

    success: bool
    object_id: int | None
    status: GraspStatus
    opening_m: float
    sim_time_s: float
    wall_time_s: float


@dataclass(frozen=True, eq=False)
class PhysicsState:
    """A snapshot of a :class:`PhysicsWorld` (:meth:`PhysicsWorld.save_state`)."""

    qpos: NDArray[np.float64]
    qvel: NDArray[np.float64]
    ctrl: NDArray[np.float64]
    mocap_pos: NDArray[np.float64]
    mocap_quat: NDArray[np.float64]
    time_s: float
    active: tuple[int, ...]


@dataclass(frozen=True)
class StepStats:
    """Physics steps taken so far and the wall time spent inside ``mj_step``."""

    steps: int
    step_wall_s: float

    @property
    def step_rate_hz(self) -> float:
        """Steps per wall-clock second (0 before the first step)."""
        return self.steps / self.step_wall_s if self.step_wall_s > 0 else 0.0


def _pose(pos: NDArray[np.float64], quat_wxyz: NDArray[np.float64]) -> NDArray[np.float64]:
    w, x, y, z = quat_wxyz
    return make_transform(Rotation.from_quat([x, y, z, w]).as_matrix(), pos)


def _wxyz(R: NDArray[np.float64]) -> NDArray[np.float64]:
    x, y, z, w = Rotation.from_matrix(R).as_quat()
    return np.array([w, x, y, z])


class PhysicsWorld:
    """Library objects on a table and a parallel-jaw hand, simulated by MuJoCo (module docstring).

    Build with :meth:`from_scene` (objects at a scene's poses) or :meth:`create` (objects parked,
    to be placed one by one).
    """

    def __init__(self, library: ObjectLibrary, object_ids: list[int], config: PhysicsConfig,
                 gripper: GripperConfig, seed: int, table: TableConfig, walls: BoxWalls | None) -> None:
        if len(set(object_ids)) != len(object_ids):
            raise ValueError(f"object ids must be distinct, got {object_ids}")
        self.library = library
        self.config = config
        self.gripper = gripper
        self.seed = int(seed)
        self.table = table
        lo, hi = config.friction_range
        self.friction = {i: float(np.random.default_rng([self.seed, i]).uniform(lo, hi)) for i in object_ids}
        entries = []
        for k, i in enumerate(object_ids):
            model = library.get(i)
            park = make_transform(None, (0.0, 0.0, _PARK_DEPTH_M - 0.5 * k))
            entries.append((model, convex_parts(model, config.decomposition), park, self.friction[i]))
        self._T_grasp_tcp = gripper.T_grasp_tcp
        self._T_tcp_grasp = invert(self._T_grasp_tcp)
        xml = build_mjcf(entries, config, gripper, table.size_m, table.thickness_m, self._park_hand_pose(), walls)
        self.model = mujoco.MjModel.from_xml_string(xml)
        self.data = mujoco.MjData(self.model)
        m = self.model
        self._body = {i: mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, f"object_{i}") for i in object_ids}
        self._qadr = {i: int(m.jnt_qposadr[m.body_jntadr[b]]) for i, b in self._body.items()}
        self._dadr = {i: int(m.jnt_dofadr[m.body_jntadr[b]]) for i, b in self._body.items()}
        self._park = {i: entries[k][2] for k, i in enumerate(object_ids)}
        self._geom_object = np.full(m.ngeom, -1, dtype=np.int64)
        for i, b in self._body.items():
            self._geom_object[m.geom_bodyid == b] = i
        self._geoms = {i: np.flatnonzero(self._geom_object == i) for i in object_ids}
        gid = lambda name: mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, name)  # noqa: E731
        self._finger_geoms = np.array([gid("finger_left"), gid("finger_right")])
        self._hand_geoms = np.array([gid("palm"), *self._finger_geoms])
        self._wall_geoms = np.array([g for g in (gid(f"wall_{k}") for k in range(4)) if g >= 0], dtype=np.int64)
        jid = lambda name: mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, name)  # noqa: E731
        self._hand_qadr = int(m.jnt_qposadr[jid("hand")])
        self._hand_dadr = int(m.jnt_dofadr[jid("hand")])
        self._finger_qadr = np.array([m.jnt_qposadr[jid("finger_left")], m.jnt_qposadr[jid("finger_right")]])
        self._finger_dadr = np.array([m.jnt_dofadr[jid("finger_left")], m.jnt_dofadr[jid("finger_right")]])
        self._mocap = int(m.body_mocapid[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, "hand_target")])
        self._ctrl_closed = float(m.actuator_ctrlrange[0, 0])
        self._active: list[int] = []
        self._steps = 0
        self._step_wall_s = 0.0
        for i in object_ids:
            self._disable(i)
        self.set_walls(False)  # compiled with collisions on (sim.physics.model, NOTE)
        self.reset_hand(self.gripper.tcp_poses(self._park_hand_pose()), gripper.max_width_m)

    # ------------------------------------------------------------------ construction

    @classmethod
    def create(cls, library: ObjectLibrary, object_ids: ArrayLike, config: PhysicsConfig | None = None,
               gripper: GripperConfig | None = None, seed: int = 0, *, table: TableConfig | None = None,
               walls: BoxWalls | None = None) -> PhysicsWorld:
        """A world that can hold ``object_ids`` (all parked until :meth:`place_object`).

        Args:
            library: object meshes.
            object_ids: library ids of every object the world may hold.
            config: physics settings (default :class:`PhysicsConfig`).
            gripper: hand geometry (default ``configs/gripper/ag95.yaml``).
            seed: draws each object's friction (per object id, so the same object has the same
                friction in every world of this seed).
            table: the table (default :class:`sim.world.TableConfig`).
            walls: a drop box, disabled until :meth:`set_walls` (scene generation).
        """
        ids = [int(i) for i in np.asarray(object_ids, dtype=np.int64).reshape(-1)]
        return cls(library, ids, config or PhysicsConfig(), gripper or load_gripper(str(DEFAULT_GRIPPER_PATH)),
                   seed, table or TableConfig(), walls)

    @classmethod
    def from_scene(cls, scene: Scene, library: ObjectLibrary, config: PhysicsConfig | None = None,
                   gripper: GripperConfig | None = None, seed: int = 0, *,
                   table: TableConfig | None = None) -> PhysicsWorld:
        """A world holding ``scene``'s objects at their poses (not yet settled)."""
        world = cls.create(library, scene.object_ids, config, gripper, seed, table=table)
        for i, T in zip(scene.object_ids, scene.poses):
            world.place_object(int(i), T)
        return world

    # ------------------------------------------------------------------ objects

    @property
    def object_ids(self) -> tuple[int, ...]:
        """Ids of the objects in the world (placed, not removed), in placement order."""
        return tuple(self._active)

    def _require(self, object_id: int) -> int:
        object_id = int(object_id)
        if object_id not in self._body:
            raise KeyError(f"object {object_id} was not given to this world (it holds {sorted(self._body)})")
        return object_id

    def _disable(self, object_id: int) -> None:
        g = self._geoms[object_id]
        self.model.geom_contype[g] = 0
        self.model.geom_conaffinity[g] = 0
        self.model.body_gravcomp[self._body[object_id]] = 1.0
        self._set_object_state(object_id, self._park[object_id])

    def _set_object_state(self, object_id: int, T: NDArray[np.float64]) -> None:
        q, v = self._qadr[object_id], self._dadr[object_id]
        self.data.qpos[q:q + 3] = T[:3, 3]
        self.data.qpos[q + 3:q + 7] = _wxyz(T[:3, :3])
        self.data.qvel[v:v + 6] = 0.0

    def place_object(self, object_id: int, T_table_object: ArrayLike) -> None:
        """Put object ``object_id`` (back) into the world at rest at ``T_table_object`` (4, 4)."""
        object_id = self._require(object_id)
        T = np.asarray(T_table_object, dtype=np.float64).reshape(4, 4)
        g = self._geoms[object_id]
        self.model.geom_contype[g] = 1
        self.model.geom_conaffinity[g] = 1
        self.model.body_gravcomp[self._body[object_id]] = 0.0
        self._set_object_state(object_id, T)
        if object_id not in self._active:
            self._active.append(object_id)
        mujoco.mj_forward(self.model, self.data)

    def remove_object(self, object_id: int) -> None:
        """Take object ``object_id`` out of the world (KeyError if it is not in it)."""
        object_id = self._require(object_id)
        if object_id not in self._active:
            raise KeyError(f"object {object_id} is not in the world (present: {self._active})")
        self._active.remove(object_id)
        self._disable(object_id)
        mujoco.mj_forward(self.model, self.data)

    def set_object_velocity(self, object_id: int, linear_m_s: ArrayLike, angular_rad_s: ArrayLike = (0, 0, 0)) -> None:
        """Set an object's linear velocity (table frame) [m/s] and angular velocity (object frame) [rad/s]."""
        v = self._dadr[self._require(object_id)]
        self.data.qvel[v:v + 3] = np.asarray(linear_m_s, dtype=np.float64)
        self.data.qvel[v + 3:v + 6] = np.asarray(angular_rad_s, dtype=np.float64)

    def object_poses(self) -> dict[int, NDArray[np.float64]]:
        """``T_table_object`` (4, 4) of every object in the world, keyed by id."""
        return {i: _pose(self.data.xpos[self._body[i]], self.data.xquat[self._body[i]]) for i in self._active}

    def object_speeds_m_s(self) -> dict[int, float]:
        """Linear speed of each object's frame origin [m/s]."""
        return {i: float(np.linalg.norm(self.data.qvel[self._dadr[i]:self._dadr[i] + 3])) for i in self._active}

    def to_scene(self, layout: str, seed: int = -1) -> Scene:
        """The objects in the world at their current poses as a :class:`sim.scenes.Scene`."""
        poses = self.object_poses()
        ids = np.array(list(poses), dtype=np.int64)
        return Scene(seed, layout, ids, np.array([poses[i] for i in ids]).reshape(len(ids), 4, 4))

    def objects_in_workspace(self, box: Box) -> set[int]:
        """Ids of the objects whose frame origin is inside ``box`` (table frame)."""
        ids = sorted(self._active)
        inside = box.contains(np.array([self.data.xpos[self._body[i]] for i in ids]).reshape(-1, 3))
        return {i for i, keep in zip(ids, inside) if keep}

    def prune(self, box: Box) -> list[int]:
        """Remove the objects outside ``box`` (table frame; VGN's workspace pruning); returns their ids."""
        inside = self.objects_in_workspace(box)
        gone = [i for i in self._active if i not in inside]
        for i in gone:
            self.remove_object(i)
        return gone

    def save_state(self) -> PhysicsState:
        """A snapshot of the simulation (every object, the hand, the time) for :meth:`restore_state`."""
        d = self.data
        return PhysicsState(d.qpos.copy(), d.qvel.copy(), d.ctrl.copy(), d.mocap_pos.copy(), d.mocap_quat.copy(),
                            float(d.time), tuple(self._active))

    def restore_state(self, state: PhysicsState) -> None:
        """Return to a snapshot taken by :meth:`save_state` of this world (objects placed or removed since
        are put back as they were)."""
        for i in [i for i in self._active if i not in state.active]:
            self.remove_object(i)
        for i in state.active:
            if i not in self._active:
                self.place_object(i, self._park[i])
        self._active = list(state.active)
        d = self.data
        d.qpos[:], d.qvel[:], d.ctrl[:] = state.qpos, state.qvel, state.ctrl
        d.mocap_pos[:], d.mocap_quat[:] = state.mocap_pos, state.mocap_quat
        d.time = state.time_s
        mujoco.mj_forward(self.model, d)

    def set_walls(self, enabled: bool) -> None:
        """Switch the drop box's walls on or off (a world built without ``walls`` has none)."""
        self.model.geom_contype[self._wall_geoms] = int(enabled)
        self.model.geom_conaffinity[self._wall_geoms] = int(enabled)
        mujoco.mj_forward(self.model, self.data)

    # ------------------------------------------------------------------ stepping

    @property
    def sim_time_s(self) -> float:
        """Simulated time since the world was built [s]."""
        return float(self.data.time)

    def step(self, n: int = 1) -> None:
        """Advance the physics by ``n`` steps (the hand holds its target)."""
        t0 = time.perf_counter()
        for _ in range(n):
            mujoco.mj_step(self.model, self.data)
        self._step_wall_s += time.perf_counter() - t0
        self._steps += n

    def stats(self) -> StepStats:
        """Steps taken and wall time inside them (physics step rate: ``stats().step_rate_hz``)."""
        return StepStats(self._steps, self._step_wall_s)

    def step_rate_hz(self) -> float:
        """Physics steps per wall-clock second over the world's life."""
        return self.stats().step_rate_hz

    def _steps_for(self, duration_s: float) -> int:
        return max(1, int(round(duration_s / self.config.timestep_s)))

    def settle(self, max_time_s: float = 2.0, speed_tol_m_s: float = 0.01, check_every_s: float = 0.05) -> bool:
        """Simulate until every object moves slower than ``speed_tol_m_s`` or ``max_time_s`` passed.

        Returns:
            True if the objects came to rest in time.
        """
        n = self._steps_for(check_every_s)
        t_end = self.sim_time_s + max_time_s
        while True:
            self.step(n)
            if all(v < speed_tol_m_s for v in self.object_speeds_m_s().values()):
                return True
            if self.sim_time_s >= t_end:
                return False

    # ------------------------------------------------------------------ hand

    def _park_hand_pose(self) -> NDArray[np.float64]:
        """Hand (grasp) frame of the parked hand: 0.5 m above the table centre, approach straight down."""
        # grasp x (approach) = table -z, y (closing) = table x, z = x cross y = table -y
        R = np.column_stack([(0.0, 0.0, -1.0), (1.0, 0.0, 0.0), (0.0, -1.0, 0.0)])
        return make_transform(R, (0.0, 0.0, PARK_HEIGHT_M))

    def tcp_pose(self) -> NDArray[np.float64]:
        """Where the hand's TCP is now (``T_table_tcp``; it lags its target slightly under load)."""
        b = self.model.jnt_bodyid[mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_JOINT, "hand")]
        return _pose(self.data.xpos[b], self.data.xquat[b]) @ self._T_grasp_tcp

    def tcp_target(self) -> NDArray[np.float64]:
        """The commanded TCP pose (the mocap target)."""
        return _pose(self.data.mocap_pos[self._mocap], self.data.mocap_quat[self._mocap]) @ self._T_grasp_tcp

    def _set_target(self, T_table_hand: NDArray[np.float64]) -> None:
        self.data.mocap_pos[self._mocap] = T_table_hand[:3, 3]
        self.data.mocap_quat[self._mocap] = _wxyz(T_table_hand[:3, :3])

    def reset_hand(self, T_table_tcp: ArrayLike, width_m: float | None = None) -> None:
        """Teleport the hand to ``T_table_tcp`` at rest, fingers at ``width_m`` (default: fully open)."""
        T_hand = np.asarray(T_table_tcp, dtype=np.float64) @ self._T_tcp_grasp
        self._set_target(T_hand)
        q, v = self._hand_qadr, self._hand_dadr
        self.data.qpos[q:q + 3] = T_hand[:3, 3]
        self.data.qpos[q + 3:q + 7] = _wxyz(T_hand[:3, :3])
        self.data.qvel[v:v + 6] = 0.0
        half = self._half_width(self.gripper.max_width_m if width_m is None else width_m)
        self.data.qpos[self._finger_qadr] = half
        self.data.qvel[self._finger_dadr] = 0.0
        self.data.ctrl[:] = half
        mujoco.mj_forward(self.model, self.data)

    def park_hand(self) -> None:
        """Teleport the hand, open, out of the way (0.5 m above the table centre)."""
        self.reset_hand(self._park_hand_pose() @ self._T_grasp_tcp)

    def _half_width(self, width_m: float) -> float:
        return 0.5 * self.gripper.opening_for(width_m)

    def move_tcp(self, T_table_tcp: ArrayLike, duration_s: float, stop_on_contact: bool = False) -> bool:
        """Move the TCP target from where it is to ``T_table_tcp`` in ``duration_s`` of simulated time.

        Position is interpolated linearly, orientation by slerp; physics is stepped all along.

        Args:
            stop_on_contact: stop (the target stays where it got to) as soon as the hand touches
                an object or the table.

        Returns:
            True if the whole motion ran, False if it stopped on contact.
        """
        start = _pose(self.data.mocap_pos[self._mocap], self.data.mocap_quat[self._mocap])
        goal = np.asarray(T_table_tcp, dtype=np.float64) @ self._T_tcp_grasp
        n = self._steps_for(duration_s)
        s = np.arange(1, n + 1) / n
        rotations = Slerp([0.0, 1.0], Rotation.from_matrix([start[:3, :3], goal[:3, :3]]))(s).as_quat()
        positions = start[:3, 3] + s[:, None] * (goal[:3, 3] - start[:3, 3])
        for k in range(n):
            x, y, z, w = rotations[k]
            self.data.mocap_pos[self._mocap] = positions[k]
            self.data.mocap_quat[self._mocap] = (w, x, y, z)
            self.step()
            if stop_on_contact and self.hand_in_contact():
                return False
        return True

    def set_opening(self, width_m: float, duration_s: float = 0.5) -> None:
        """Drive the fingers to ``width_m`` (clipped to the gripper's range) over ``duration_s``.

        The target ramps linearly from the current opening; each finger pushes with at most
        ``finger_force_n``.  A width at or below the minimum commands a target beyond it, so the
        fingers squeeze with the full force limit on whatever they hold.
        """
        target = self._ctrl_closed if width_m <= self.gripper.min_width_m else self._half_width(width_m)
        start = 0.5 * self.opening_m()
        n = self._steps_for(duration_s)
        for k in range(1, n + 1):
            self.data.ctrl[:] = start + (target - start) * k / n
            self.step()

    def close(self, duration_s: float = 0.5) -> None:
        """Close the fingers under the force limit (:meth:`set_opening` to the minimum)."""
        self.set_opening(self.gripper.min_width_m, duration_s)

    def opening_m(self) -> float:
        """Current distance between the finger pads [m], read like the gripper's own sensor: within
        [min_width_m, max_width_m] (squeezing nothing, the soft joint limit gives ~1 mm under the force limit)."""
        width = float(self.data.qpos[self._finger_qadr].sum())
        return self.gripper.opening_for(width)

    def _contact_pairs(self) -> NDArray[np.int64]:
        n = self.data.ncon
        if n == 0:
            return np.zeros((0, 2), dtype=np.int64)
        return np.stack([self.data.contact.geom1[:n], self.data.contact.geom2[:n]], axis=1)

    def _touching(self, geoms: NDArray[np.int64]) -> NDArray[np.int64]:
        """The geoms that touch any of ``geoms`` now."""
        pairs = self._contact_pairs()
        a, b = np.isin(pairs[:, 0], geoms), np.isin(pairs[:, 1], geoms)
        return np.concatenate([pairs[a, 1], pairs[b, 0]])

    def fingers_in_contact(self) -> set[int]:
        """Ids of the objects that touch either finger pad."""
        return {int(i) for i in self._geom_object[self._touching(self._finger_geoms)] if i >= 0}

    def grip_status(self) -> tuple[GraspStatus, set[int]]:
        """VGN's verdict on the grip now, and the objects the fingers touch: SUCCESS when they touch
        exactly one object and the opening is above ``min_opening_fraction`` of the maximum."""
        held = self.fingers_in_contact()
        if not held:
            return GraspStatus.NOTHING_HELD, held
        if len(held) > 1:
            return GraspStatus.SEVERAL_OBJECTS, held
        if self.opening_m() <= self.config.grasp.min_opening_fraction * self.gripper.max_width_m:
            return GraspStatus.CLOSED, held
        return GraspStatus.SUCCESS, held

    def hand_in_contact(self) -> bool:
        """True if palm or fingers touch anything (object, table or wall)."""
        return len(self._touching(self._hand_geoms)) > 0

    def objects_touching(self, object_id: int) -> set[int]:
        """Ids of the other objects in contact with ``object_id`` now."""
        object_id = self._require(object_id)
        others = self._geom_object[self._touching(self._geoms[object_id])]
        return {int(i) for i in others if i >= 0 and i != object_id}

    # ------------------------------------------------------------------ grasping

    def execute_grasp(self, T_table_grasp: ArrayLike, width_m: float | None = None, *,
                      depth_m: float = 0.0) -> GraspOutcome:
        """VGN's grasp sequence (``shared/reference/simulation.md`` 2.6) with this world's hand.

        1. Teleport the open hand (``width_m``, default the maximum) to the pre-grasp pose,
           ``pregrasp_offset_m`` back along the approach; contact there fails the grasp.
        2. Approach the grasp at ``approach_speed_m_s``, stopping at the first contact (allowed).
        3. Close under the force limit for ``close_duration_s``.
        4. Retreat ``lift_m``: up along the table's +z for a side grasp (approach more than
           ``side_grasp_angle_rad`` from straight down), back along the approach otherwise.
        5. Success: the fingers touch exactly one object and the opening is above
           ``min_opening_fraction`` of the maximum.

        The held object stays in the hand; remove it with :meth:`remove_object` (VGN does) and
        :meth:`park_hand` before the next capture.

        Args:
            T_table_grasp: (4, 4) grasp frame (x = approach, y = closing) whose TCP
                (``gripper.tcp_poses``) is where the robot's TCP goes.
            width_m: opening for the approach [m].
            depth_m: move the grasp this far along its approach first (a GraspNet grasp centred
                between the fingers: pass its depth).
        """
        t_wall, t_sim = time.perf_counter(), self.sim_time_s
        cfg = self.config.grasp
        T_grasp = np.asarray(T_table_grasp, dtype=np.float64).copy()
        approach = T_grasp[:3, 0] / np.linalg.norm(T_grasp[:3, 0])
        T_grasp[:3, 3] += depth_m * approach
        T_tcp = self.gripper.tcp_poses(T_grasp)
        T_pre = T_tcp.copy()
        T_pre[:3, 3] -= cfg.pregrasp_offset_m * approach
        self.reset_hand(T_pre, width_m)

        def outcome(status: GraspStatus, object_id: int | None = None) -> GraspOutcome:
            return GraspOutcome(status is GraspStatus.SUCCESS, object_id, status, self.opening_m(),
                                self.sim_time_s - t_sim, time.perf_counter() - t_wall)

        if self.hand_in_contact():
            return outcome(GraspStatus.PREGRASP_COLLISION)
        self.move_tcp(T_tcp, cfg.pregrasp_offset_m / cfg.approach_speed_m_s, stop_on_contact=True)
        self.close(cfg.close_duration_s)
        T_lift = self.tcp_target()
        side = np.arccos(np.clip(-approach[2], -1.0, 1.0)) > cfg.side_grasp_angle_rad
        T_lift[:3, 3] += cfg.lift_m * (np.array([0.0, 0.0, 1.0]) if side else -approach)
        self.move_tcp(T_lift, cfg.lift_m / cfg.lift_speed_m_s)
        status, held = self.grip_status()
        return outcome(status, held.pop() if status is GraspStatus.SUCCESS else None)
