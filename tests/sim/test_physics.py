"""The MuJoCo physics world (sim.physics, issue 17): grasps decided by contact, settled scenes, collision models.

Only procedural objects (no download); spheres and the mug are left out because their mesh
processing (stable poses) or CoACD run takes seconds.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from estimator.cell import Box
from estimator.config import ConfigError
from estimator.geometry import invert, make_transform, rot_z
from sim.objects import ObjectLibrary
from sim.physics import (
    BoxWalls,
    DecompositionConfig,
    GraspStatus,
    PhysicsConfig,
    PhysicsSceneConfig,
    PhysicsWorld,
    build_physics_scene,
    convex_parts,
    load_physics_config,
)
from sim.physics import collision as collision_module
from sim.scenes import Scene, SceneConfig

BOX, FLAT_BOX, CUBE, L_SHAPE = 100, 101, 102, 109  # 40x60x80, 120x80x30, 50 mm cube, non-convex L
PILE_POOL = [100, 101, 102, 103, 104, 109]
#: Grasp frame of a top-down grasp: approach (x) = table -z, closing (y) = table x.
R_DOWN = np.column_stack([(0.0, 0.0, -1.0), (1.0, 0.0, 0.0), (0.0, -1.0, 0.0)])


@pytest.fixture(scope="module")
def library() -> ObjectLibrary:
    return ObjectLibrary()


@pytest.fixture(scope="module")
def config(tmp_path_factory) -> PhysicsConfig:
    cache = tmp_path_factory.mktemp("coacd")
    return PhysicsConfig(decomposition=DecompositionConfig(cache_dir=str(cache)))


def one_object(library, config, object_id, T, seed=0) -> PhysicsWorld:
    world = PhysicsWorld.from_scene(Scene(-1, "test", np.array([object_id]), T[None]), library, config, seed=seed)
    assert world.settle(1.0)
    return world


def resting(z_m: float, yaw_rad: float = 0.0) -> np.ndarray:
    return make_transform(rot_z(yaw_rad), (0.0, 0.0, z_m))


def top_down(x_m: float, y_m: float, z_m: float, yaw_rad: float = 0.0) -> np.ndarray:
    return make_transform(rot_z(yaw_rad) @ R_DOWN, (x_m, y_m, z_m))


# --------------------------------------------------------------------------- config


def test_shipped_yaml_is_the_default_config():
    assert load_physics_config("configs/world/physics.yaml") == PhysicsConfig()


@pytest.mark.parametrize(("changes", "key"), [
    ({"impratio": 0.5}, "impratio"),
    ({"friction_range": (1.0, 0.5)}, "friction_range"),
    ({"friction_range": (0.0, 0.5)}, "friction_range"),
    ({"timestep_s": 0.0}, "timestep_s"),
    ({"finger_force_n": -1.0}, "finger_force_n"),
    ({"contact_timeconst_s": 0.003}, "contact_timeconst_s"),  # < 2 timesteps of 0.002 s
    ({"density_kg_m3": 0.0}, "density_kg_m3"),
])
def test_config_rejects_bad_values_naming_the_key(changes, key):
    with pytest.raises(ConfigError) as info:
        replace(PhysicsConfig(), **changes)
    assert info.value.key == key


def test_decomposition_config_rejects_bad_values():
    with pytest.raises(ConfigError, match="convex_volume_ratio"):
        DecompositionConfig(convex_volume_ratio=1.5)
    with pytest.raises(ConfigError, match="max_parts"):
        DecompositionConfig(max_parts=0)


# --------------------------------------------------------------------------- collision models


def test_convex_object_is_one_hull_without_coacd(library, config, monkeypatch):
    monkeypatch.setattr(collision_module, "_run_coacd", lambda *a: pytest.fail("CoACD ran on a convex cube"))
    parts = convex_parts(library.get(CUBE), config.decomposition)
    assert len(parts) == 1
    assert np.allclose(np.abs(parts[0]).max(axis=0), 0.025)


def test_concave_object_is_decomposed_once_and_cached(library, tmp_path, monkeypatch):
    settings = DecompositionConfig(cache_dir=str(tmp_path))
    parts = convex_parts(library.get(L_SHAPE), settings)
    assert len(parts) >= 2  # an L is two convex legs
    files = list(tmp_path.glob("l_shape_*.npz"))
    assert len(files) == 1 and not list(tmp_path.glob("*.tmp*"))
    monkeypatch.setattr(collision_module, "_run_coacd", lambda *a: pytest.fail("the cache was not used"))
    again = convex_parts(library.get(L_SHAPE), settings)
    assert all(np.array_equal(a, b) for a, b in zip(parts, again)) and len(again) == len(parts)
    # another CoACD setting is another cache entry, never the stale file
    monkeypatch.setattr(collision_module, "_run_coacd", lambda mesh, cfg: parts)
    convex_parts(library.get(L_SHAPE), replace(settings, threshold=0.05))
    assert len(list(tmp_path.glob("l_shape_*.npz"))) == 2


def test_object_mass_comes_from_density(library, config):
    world = one_object(library, replace(config, density_kg_m3=1000.0), CUBE, resting(0.025))
    body = world.model.body("object_102")
    assert body.mass[0] == pytest.approx(1000.0 * 0.05**3, rel=1e-6)


def test_friction_is_drawn_in_range_from_the_seed(library, config):
    ids = PILE_POOL
    a = PhysicsWorld.create(library, ids, config, seed=3).friction
    b = PhysicsWorld.create(library, ids[::-1], config, seed=3).friction
    c = PhysicsWorld.create(library, ids, config, seed=4).friction
    assert a == b  # per object id, independent of the order and set of objects
    assert a != c
    assert all(config.friction_range[0] <= f <= config.friction_range[1] for f in a.values())


# --------------------------------------------------------------------------- grasping


def test_held_box_slips_less_than_2_mm_over_lift_and_hold(library, config):
    # 0.3 kg box (40 x 60 x 80 mm, upright), squeezed across its 40 mm side, as the reference's test
    heavy = replace(config, density_kg_m3=0.3 / (0.04 * 0.06 * 0.08))
    world = one_object(library, heavy, BOX, resting(0.04))
    T_tcp = world.gripper.tcp_poses(top_down(0.0, 0.0, 0.045))
    world.reset_hand(T_tcp, 0.06)
    world.close(0.5)
    assert world.fingers_in_contact() == {BOX}
    T_tcp_box = invert(world.tcp_pose()) @ world.object_poses()[BOX]
    T_up = T_tcp.copy()
    T_up[2, 3] += 0.10
    assert world.move_tcp(T_up, 1.0)
    world.step(round(2.0 / heavy.timestep_s))
    assert world.object_poses()[BOX][2, 3] > 0.04 + 0.09  # it really went up with the hand
    slip = np.linalg.norm((invert(world.tcp_pose()) @ world.object_poses()[BOX])[:3, 3] - T_tcp_box[:3, 3])
    assert slip < 0.002


def test_default_friction_cone_lets_the_box_slip_more(library, config):
    # the contrast that motivates elliptic cones and impratio 10 (reference: 24-28 mm vs 1.2 mm)
    heavy = replace(config, density_kg_m3=0.3 / (0.04 * 0.06 * 0.08), cone="pyramidal", impratio=1.0,
                    friction_range=(0.5, 0.5))
    world = one_object(library, heavy, BOX, resting(0.04))
    T_tcp = world.gripper.tcp_poses(top_down(0.0, 0.0, 0.045))
    world.reset_hand(T_tcp, 0.06)
    world.close(0.5)
    z0 = world.object_poses()[BOX][2, 3] - world.tcp_pose()[2, 3]
    T_up = T_tcp.copy()
    T_up[2, 3] += 0.10
    world.move_tcp(T_up, 1.0)
    world.step(round(2.0 / heavy.timestep_s))
    assert abs(world.object_poses()[BOX][2, 3] - world.tcp_pose()[2, 3] - z0) > 0.004


def test_top_down_grasp_of_a_5cm_cube_succeeds(library, config):
    world = one_object(library, config, CUBE, resting(0.025))
    outcome = world.execute_grasp(top_down(0.0, 0.0, 0.01), 0.08)
    assert outcome.success and outcome.status is GraspStatus.SUCCESS
    assert outcome.object_id == CUBE
    assert outcome.opening_m == pytest.approx(0.05, abs=0.002)
    assert world.object_poses()[CUBE][2, 3] > 0.025 + 0.09  # lifted ~10 cm
    assert outcome.sim_time_s == pytest.approx(0.5 + 0.5 + 1.0, abs=0.01)


def test_grasp_in_empty_space_fails(library, config):
    world = one_object(library, config, CUBE, resting(0.025))
    outcome = world.execute_grasp(top_down(0.2, 0.2, 0.01), 0.08)
    assert not outcome.success and outcome.status is GraspStatus.NOTHING_HELD
    assert outcome.object_id is None
    assert outcome.opening_m < 0.005
    assert world.object_poses()[CUBE][2, 3] == pytest.approx(0.025, abs=0.002)  # untouched


def test_grasp_across_a_box_wider_than_the_opening_fails(library, config):
    # 120 x 80 x 30 mm box lying flat; the AG-95 opens 95 mm
    world = one_object(library, config, FLAT_BOX, resting(0.015))
    across_120 = world.execute_grasp(top_down(0.0, 0.0, 0.005), world.gripper.max_width_m)
    assert not across_120.success and across_120.object_id is None
    assert world.object_poses()[FLAT_BOX][2, 3] < 0.03  # still on the table
    # control: the same box, closing across its 80 mm side, is held
    world.park_hand()
    assert world.settle(1.0)
    across_80 = world.execute_grasp(top_down(0.0, 0.0, 0.005, yaw_rad=np.pi / 2), world.gripper.max_width_m)
    assert across_80.success and across_80.object_id == FLAT_BOX


def test_grasp_whose_pregrasp_pose_is_in_the_table_fails(library, config):
    world = one_object(library, config, CUBE, resting(0.025))
    from_below = make_transform(np.column_stack([(0.0, 0.0, 1.0), (1.0, 0.0, 0.0), (0.0, 1.0, 0.0)]),
                                (0.2, 0.0, 0.03))
    outcome = world.execute_grasp(from_below, 0.08)
    assert outcome.status is GraspStatus.PREGRASP_COLLISION and not outcome.success


def test_move_tcp_stops_on_contact_and_reports_it(library, config):
    world = one_object(library, config, CUBE, resting(0.025))
    world.reset_hand(world.gripper.tcp_poses(top_down(0.0, 0.0, 0.15)), 0.03)  # too narrow for the cube
    reached = world.move_tcp(world.gripper.tcp_poses(top_down(0.0, 0.0, 0.01)), 1.0, stop_on_contact=True)
    assert not reached
    assert world.hand_in_contact()
    # stopped on the cube's top (the fingertips at the TCP), not pushed into it; the target, which
    # the welded hand trails by ~v x weld time constant, stopped within a few mm of it
    assert world.tcp_pose()[2, 3] == pytest.approx(0.05, abs=0.002)
    assert world.tcp_target()[2, 3] > 0.05 - 0.008


def test_remove_object_and_workspace_queries(library, config):
    scene = Scene(-1, "test", np.array([CUBE, BOX]),
                  np.array([make_transform(None, (0.0, 0.0, 0.025)), make_transform(None, (0.3, 0.0, 0.04))]))
    world = PhysicsWorld.from_scene(scene, library, config)
    world.settle(0.5)
    assert world.objects_in_workspace(Box((-0.15, -0.15, -0.05), (0.15, 0.15, 0.3))) == {CUBE}
    world.remove_object(CUBE)
    assert set(world.object_poses()) == {BOX}
    with pytest.raises(KeyError, match="not in the world"):
        world.remove_object(CUBE)
    world.step(100)
    assert world.object_poses()[BOX][2, 3] == pytest.approx(0.04, abs=0.001)
    assert world.stats().steps > 0 and world.step_rate_hz() > 0


# --------------------------------------------------------------------------- scenes


@pytest.mark.parametrize("walls_on", [True, False])
def test_drop_box_walls_hold_objects_only_when_on(library, config, walls_on):
    world = PhysicsWorld.create(library, [CUBE], config, walls=BoxWalls(inner_size_m=0.15))
    world.set_walls(walls_on)
    world.place_object(CUBE, make_transform(None, (0.0, 0.0, 0.03)))
    world.set_object_velocity(CUBE, (0.0, 1.5, 0.0))  # thrown towards the +y wall (inner face y = 0.075)
    world.step(round(0.5 / config.timestep_s))
    y = world.object_poses()[CUBE][1, 3]
    assert (y <= 0.075 - 0.025 + 0.002) if walls_on else (y > 0.1)


@pytest.fixture(scope="module")
def pile(library, config):
    return build_physics_scene(library, SceneConfig(layout="pile", num_objects=5), seed=7, physics=config,
                               object_ids=PILE_POOL)


def test_settled_pile_objects_move_slower_than_1cm_s(pile):
    scene, world = pile
    assert len(scene) >= 3 and scene.layout == "pile" and scene.seed == 7
    world.step(100)  # still at rest a moment later, not just at the instant settle() checked
    speeds = world.object_speeds_m_s()
    assert set(speeds) == set(scene.object_ids.tolist())
    assert max(speeds.values()) < 0.01
    z = scene.poses[:, 2, 3]
    assert np.all((z > 0.0) & (z < 0.2))  # on the table, nothing left hanging in the air
    assert np.all(np.abs(scene.poses[:, :2, 3]) <= 0.15)  # pruned to the workspace


def test_pile_regenerates_identically_from_its_seed(library, config, pile):
    scene, _ = pile
    again, _ = build_physics_scene(library, SceneConfig(layout="pile", num_objects=5), seed=7, physics=config,
                                   object_ids=PILE_POOL)
    assert np.array_equal(again.object_ids, scene.object_ids)
    assert np.array_equal(again.poses, scene.poses)
    other, _ = build_physics_scene(library, SceneConfig(layout="pile", num_objects=5), seed=8, physics=config,
                                   object_ids=PILE_POOL)
    assert not (np.array_equal(other.object_ids, scene.object_ids)
                and np.allclose(other.poses, scene.poses, atol=1e-3))


def test_packed_scene_is_upright_apart_and_reproducible(library, config):
    scene_config = SceneConfig(layout="packed", num_objects=4)
    scene, world = build_physics_scene(library, scene_config, seed=2, physics=config, object_ids=PILE_POOL)
    margin = PhysicsSceneConfig().packed_margin_m
    assert 1 <= len(scene) <= 4
    for i, T in zip(scene.object_ids, scene.poses):
        upright = library.get(int(i)).stable_poses
        best = upright[int(np.argmax(upright[:, 2, 2]))]
        assert T[2, 2] == pytest.approx(best[2, 2], abs=0.02)  # still upright after settling
        assert world.objects_touching(int(i)) == set()
        # the footprint was placed packed_margin_m inside the workspace; settling moves it little
        xy = (library.get(int(i)).simplified.vertices @ T[:3, :3].T + T[:3, 3])[:, :2]
        half = 0.5 * np.asarray(scene_config.workspace_size_m)
        assert np.all(np.abs(xy - scene_config.workspace_center_m) <= half - margin + 0.005)
    again, _ = build_physics_scene(library, scene_config, seed=2, physics=config, object_ids=PILE_POOL)
    assert np.array_equal(again.poses, scene.poses)


def test_physics_scene_serialises_like_any_scene(pile, tmp_path):
    scene, _ = pile
    scene.save(tmp_path / "scene.json")
    loaded = Scene.load(tmp_path / "scene.json")
    assert np.array_equal(loaded.object_ids, scene.object_ids)
    assert np.allclose(loaded.poses, scene.poses, atol=1e-12)


def test_physics_scene_config_rejects_bad_values():
    with pytest.raises(ConfigError, match="drop_area_fraction"):
        PhysicsSceneConfig(drop_area_fraction=0.0)
