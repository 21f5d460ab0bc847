"""The MuJoCo model (MJCF text) of a physics world: table, optional drop box, gripper, objects.

Frames: the MuJoCo world frame is the table frame (z up, table top at z = 0).  Each object body's
frame is its library object frame, so a body pose is ``T_table_object``.  The hand body's frame is
the gripper's grasp frame (x = approach, y = closing, z = finger height; see :mod:`estimator.gripper`),
whose TCP is ``T_grasp_tcp``: as in robot_app's box model the fingertips are at the TCP's x
(x_tip), the fingers occupy x in (x_tip - L, x_tip) (L = finger length) and slide along +-y, and
the palm lies behind the finger bases.

The hand is a free body welded to a mocap body.  NOTE(physics): a mocap body moves kinematically
(infinite force); the weld is a soft equality constraint, so the hand follows its target closely in
free space but yields when it pushes into the table or a pile, with bounded forces and no
tunnelling, and no arm or IK is needed: the mocap target is simply the TCP trajectory the robot
executes.  Hand and fingers are gravity-compensated so the weld carries only contact loads.

Collision bits: objects, table and walls have contype = conaffinity = 1; gripper geoms have
contype 2 and conaffinity 1, so they touch everything except each other.  A removed object (and a
disabled wall) gets contype = conaffinity = 0 at run time.  NOTE(physics): every geom must be
compiled with collisions on: MuJoCo leaves a geom compiled with contype = conaffinity = 0 out of its
body's collision tree, and switching it on later then has no effect (measured with mujoco 4.2: the
drop box's walls let objects through).  The walls are compiled on and switched off at start.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from scipy.spatial.transform import Rotation

from estimator.gripper import GripperConfig
from sim.objects import ObjectModel
from sim.physics.config import PhysicsConfig

__all__ = ["BoxWalls", "build_mjcf"]

WALL_THICKNESS_M = 0.01
#: Torsional and rolling friction of every geom (MuJoCo's defaults).
_TORSION, _ROLLING = 0.005, 0.0001


@dataclass(frozen=True)
class BoxWalls:
    """Four walls of an open box on the table (the "pile" drop box); the world switches them off at start.

    Attributes:
        center_xy_m: box centre on the table [m].
        inner_size_m: inner side length [m].
        height_m: wall height [m].
    """

    center_xy_m: tuple[float, float] = (0.0, 0.0)
    inner_size_m: float = 0.15
    height_m: float = 0.25


def _f(values) -> str:
    return " ".join(f"{float(v):.9g}" for v in np.ravel(values))


def _pos_quat(T: NDArray[np.float64]) -> str:
    x, y, z, w = Rotation.from_matrix(T[:3, :3]).as_quat()
    return f'pos="{_f(T[:3, 3])}" quat="{_f((w, x, y, z))}"'


def _table_xml(size_m: tuple[float, float], thickness_m: float, friction: float) -> str:
    return (f'<geom name="table" type="box" size="{_f((size_m[0] / 2, size_m[1] / 2, thickness_m / 2))}" '
            f'pos="0 0 {-thickness_m / 2:.9g}" friction="{_f((friction, _TORSION, _ROLLING))}" '
            f'contype="1" conaffinity="1" rgba="0.6 0.5 0.4 1"/>')


def _walls_xml(walls: BoxWalls) -> str:
    cx, cy = walls.center_xy_m
    h, half, t = walls.height_m, walls.inner_size_m / 2, WALL_THICKNESS_M
    out = []
    for k, (dx, dy, sx, sy) in enumerate([(half + t / 2, 0, t / 2, half + t), (-half - t / 2, 0, t / 2, half + t),
                                           (0, half + t / 2, half + t, t / 2), (0, -half - t / 2, half + t, t / 2)]):
        out.append(f'<geom name="wall_{k}" type="box" size="{_f((sx, sy, h / 2))}" '
                   f'pos="{_f((cx + dx, cy + dy, h / 2))}" contype="1" conaffinity="1" rgba="0.3 0.3 0.8 0.3"/>')
    return "\n".join(out)


def _hand_xml(gripper: GripperConfig, config: PhysicsConfig, T_table_hand: NDArray[np.float64],
              friction: float) -> str:
    x_tip = float(gripper.T_grasp_tcp[0, 3])  # fingertips at the TCP's x, as robot_app's box model
    L = -float(gripper.finger_base_x(0.0))
    fw, hz = gripper.finger_width_m, gripper.height_m / 2
    half_palm_y = gripper.max_width_m / 2 + fw
    pt = gripper.palm_thickness_m
    pad = (f'friction="{_f((friction, _TORSION, _ROLLING))}" condim="4" contype="2" conaffinity="1"')
    fm = config.finger_mass_kg
    finger_inertia = _f(fm / 12 * np.array([(2 * fw) ** 2 + 4 * hz**2, L**2 + 4 * hz**2, L**2 + fw**2]))
    hm = config.hand_mass_kg
    palm_inertia = _f(hm / 12 * np.array([(2 * half_palm_y) ** 2 + 4 * hz**2, pt**2 + 4 * hz**2,
                                          pt**2 + (2 * half_palm_y) ** 2]))
    lo, hi = gripper.min_width_m / 2, gripper.max_width_m / 2
    fingers = []
    for side, sign in (("left", 1), ("right", -1)):
        fingers.append(f"""
      <body name="finger_{side}" gravcomp="1">
        <joint name="finger_{side}" type="slide" axis="0 {sign} 0" range="{_f((lo, hi))}" limited="true"
               damping="{config.finger_damping_n_s_m:.9g}" solreflimit="{config.contact_timeconst_s:.9g} 1"/>
        <inertial pos="{_f((x_tip - L / 2, sign * fw / 2, 0))}" mass="{fm:.9g}" diaginertia="{finger_inertia}"/>
        <geom name="finger_{side}" type="box" size="{_f((L / 2, fw / 2, hz))}"
              pos="{_f((x_tip - L / 2, sign * fw / 2, 0))}" {pad} rgba="0.2 0.2 0.2 1"/>
      </body>""")
    return f"""
    <body name="hand_target" mocap="true" {_pos_quat(T_table_hand)}/>
    <body name="hand" {_pos_quat(T_table_hand)} gravcomp="1">
      <freejoint name="hand"/>
      <inertial pos="{_f((x_tip - L - pt / 2, 0, 0))}" mass="{hm:.9g}" diaginertia="{palm_inertia}"/>
      <geom name="palm" type="box" size="{_f((pt / 2, half_palm_y, hz))}" pos="{_f((x_tip - L - pt / 2, 0, 0))}"
            {pad} rgba="0.4 0.4 0.4 1"/>{"".join(fingers)}
    </body>"""


def _object_xml(model: ObjectModel, parts: list[NDArray[np.float64]], T: NDArray[np.float64], density: float,
                friction: float, max_hull_vertices: int) -> tuple[str, str]:
    mesh = model.mesh
    mass = density * float(mesh.volume)
    inertia = density * np.asarray(mesh.moment_inertia)  # about the centre of mass, object axes
    full = (inertia[0, 0], inertia[1, 1], inertia[2, 2], inertia[0, 1], inertia[0, 2], inertia[1, 2])
    assets, geoms = [], []
    for k, verts in enumerate(parts):
        name = f"object_{model.id}_{k}"
        assets.append(f'<mesh name="{name}" vertex="{_f(verts)}" maxhullvert="{max_hull_vertices}"/>')
        geoms.append(f'<geom name="{name}" type="mesh" mesh="{name}" friction="{_f((friction, _TORSION, _ROLLING))}" '
                     'contype="1" conaffinity="1" rgba="0.8 0.3 0.2 1"/>')
    body = (f'<body name="object_{model.id}" {_pos_quat(T)}>\n      <freejoint name="object_{model.id}"/>\n'
            f'      <inertial pos="{_f(mesh.center_mass)}" mass="{mass:.9g}" fullinertia="{_f(full)}"/>\n      '
            + "\n      ".join(geoms) + "\n    </body>")
    return "\n    ".join(assets), body


def build_mjcf(
    objects: list[tuple[ObjectModel, list[NDArray[np.float64]], NDArray[np.float64], float]],
    config: PhysicsConfig,
    gripper: GripperConfig,
    table_size_m: tuple[float, float],
    table_thickness_m: float,
    T_table_hand: NDArray[np.float64],
    walls: BoxWalls | None = None,
) -> str:
    """MJCF text of the world (module docstring).

    Args:
        objects: per object (model, convex parts, initial ``T_table_object``, sliding friction).
        config: solver, material and actuator settings.
        gripper: finger and palm geometry.
        table_size_m: table extent (x, y) [m]; ``table_thickness_m`` its thickness.
        T_table_hand: initial hand (grasp) frame.
        walls: an optional drop box (disabled at start).
    """
    low_friction = config.friction_range[0]
    assets, bodies = [], []
    for model, parts, T, friction in objects:
        a, b = _object_xml(model, parts, T, config.density_kg_m3, friction, config.decomposition.max_hull_vertices)
        assets.append(a)
        bodies.append(b)
    ctrl_lo = gripper.min_width_m / 2 - config.finger_force_n / config.finger_kp_n_m
    ctrl = f'ctrlrange="{_f((ctrl_lo, gripper.max_width_m / 2))}"'
    force = f'forcerange="{_f((-config.finger_force_n, config.finger_force_n))}"'
    actuators = "\n    ".join(f'<position name="finger_{s}" joint="finger_{s}" kp="{config.finger_kp_n_m:.9g}" '
                              f'{ctrl} {force}/>' for s in ("left", "right"))
    return f"""<mujoco model="crossgrasp_physics">
  <compiler angle="radian" inertiafromgeom="false" autolimits="true"/>
  <option timestep="{config.timestep_s:.9g}" iterations="{config.solver_iterations}" cone="{config.cone}"
          impratio="{config.impratio:.9g}" integrator="implicitfast" gravity="0 0 -9.81"/>
  <default>
    <geom solref="{config.contact_timeconst_s:.9g} 1"/>
  </default>
  <asset>
    {"".join(assets)}
  </asset>
  <worldbody>
    {_table_xml(table_size_m, table_thickness_m, low_friction)}
    {_walls_xml(walls) if walls is not None else ""}
    {_hand_xml(gripper, config, T_table_hand, low_friction)}
    {"".join(bodies)}
  </worldbody>
  <equality>
    <weld body1="hand_target" body2="hand" relpose="0 0 0 1 0 0 0" solref="{config.weld_timeconst_s:.9g} 1"/>
    <joint joint1="finger_left" joint2="finger_right"/>
  </equality>
  <actuator>
    {actuators}
  </actuator>
</mujoco>
"""
