"""Scene generation: determinism, resting poses, workspace, no interpenetration, counts, JSON."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import trimesh
from scipy.spatial import cKDTree

from estimator.config import ConfigError
from sim import ObjectLibrary, Scene, SceneConfig, generate_scene, load_scene_config
from sim.objects import load_object_split
from sim.scenes import draw_object_count

WORLD_CONFIGS = Path(__file__).resolve().parents[2] / "configs" / "world"
# procedural shapes + two YCB objects: cheap to process, convex and non-convex
POOL = [100, 101, 102, 103, 104, 106, 107, 108, 109, 11, 21]


@pytest.fixture(scope="module")
def library() -> ObjectLibrary:
    return ObjectLibrary()


def posed(library: ObjectLibrary, scene: Scene) -> list[trimesh.Trimesh]:
    meshes = []
    for i, T in zip(scene.object_ids, scene.poses):
        m = library.get(int(i)).simplified.copy()
        m.apply_transform(T)
        meshes.append(m)
    return meshes


def assert_no_interpenetration(meshes: list[trimesh.Trimesh], tol_m: float = 1e-4) -> None:
    """Independent of the generator (trimesh ray tests, not Open3D): no sample of one mesh is deeper
    than ``tol_m`` inside another."""
    rng = np.random.default_rng(0)
    for a, ma in enumerate(meshes):
        pts, _ = trimesh.sample.sample_surface(ma, 400, seed=rng)
        for b, mb in enumerate(meshes):
            if a == b or not (np.all(ma.bounds[0] <= mb.bounds[1]) and np.all(mb.bounds[0] <= ma.bounds[1])):
                continue
            inside = mb.contains(pts)
            if inside.any():
                depth = np.abs(trimesh.proximity.signed_distance(mb, pts[inside]))
                assert depth.max() < tol_m, f"objects {a} and {b} interpenetrate by {depth.max():.4f} m"


@pytest.mark.parametrize("layout", ["packed", "pile"])
def test_scenes_are_deterministic(library, layout):
    cfg = SceneConfig(layout=layout, num_objects=4)
    a = generate_scene(library, cfg, seed=11, object_ids=POOL)
    b = generate_scene(library, cfg, seed=11, object_ids=POOL)
    c = generate_scene(library, cfg, seed=12, object_ids=POOL)
    assert a.object_ids.tolist() == b.object_ids.tolist() and np.array_equal(a.poses, b.poses)
    assert not (a.object_ids.tolist() == c.object_ids.tolist() and np.allclose(a.poses, c.poses))


def test_packed_scene_is_upright_apart_and_inside(library):
    cfg = SceneConfig(layout="packed", num_objects=6)
    scene = generate_scene(library, cfg, seed=3, object_ids=POOL)
    assert len(scene) == 6 and len(set(scene.object_ids.tolist())) == 6
    meshes = posed(library, scene)
    for i, (T, m) in zip(scene.object_ids, zip(scene.poses, meshes)):
        assert m.bounds[0, 2] == pytest.approx(cfg.gap_m, abs=1e-9)  # resting on the table
        assert np.all(np.abs(m.bounds[:, :2]) <= 0.15 + 1e-9), f"object {i} leaves the workspace"
        if int(i) in (100, 103, 108):  # box, cylinder, mug: stand on their base
            assert T[2, 2] == pytest.approx(1.0, abs=1e-6)
    samples = [trimesh.sample.sample_surface(m, 3000, seed=k)[0] for k, m in enumerate(meshes)]
    for a in range(len(meshes)):
        for b in range(a + 1, len(meshes)):
            gap = cKDTree(samples[b]).query(samples[a])[0].min()
            assert gap >= cfg.clearance_m - 0.004, f"objects {a} and {b} are {gap:.4f} m apart"
    assert_no_interpenetration(meshes)


def test_pile_scene_rests_and_stacks_without_interpenetration(library):
    cfg = SceneConfig(layout="pile", num_objects=6)
    scene = generate_scene(library, cfg, seed=5, object_ids=POOL)
    assert len(scene) == 6
    meshes = posed(library, scene)
    lows = np.array([m.bounds[0, 2] for m in meshes])
    assert (lows >= cfg.gap_m - 1e-9).all()  # nothing below the table
    assert (lows > cfg.gap_m + 0.005).any()  # some object rests on another one
    on_table = np.isclose(lows, cfg.gap_m, atol=1e-6)
    assert on_table.any()
    assert_no_interpenetration(meshes)
    assert np.all(np.abs(scene.poses[:, :2, 3]) < 0.15)  # origins over the workspace


def test_poisson_count_for_training():
    cfg = SceneConfig(num_objects=None, poisson_lambda=4.0)
    rng = np.random.default_rng(0)
    counts = np.array([draw_object_count(cfg, rng) for _ in range(4000)])
    assert counts.min() >= 1
    assert counts.mean() == pytest.approx(5.0, abs=0.1)  # Poisson(4) + 1
    assert counts.var() == pytest.approx(4.0, rel=0.1)
    assert draw_object_count(SceneConfig(), rng) == 5


def test_scene_json_round_trip(library, tmp_path):
    scene = generate_scene(library, SceneConfig(num_objects=3), seed=2, object_ids=POOL)
    path = tmp_path / "scene.json"
    scene.save(path)
    back = Scene.load(path)
    assert back.seed == 2 and back.layout == "packed"
    assert back.object_ids.tolist() == scene.object_ids.tolist()
    np.testing.assert_array_equal(back.poses, scene.poses)
    data = json.loads(path.read_text())
    data["objects"][0]["name"] = "not_it"
    with pytest.raises(ValueError, match="file says 'not_it'"):
        Scene.from_dict(data)
    data["format_version"] = 99
    with pytest.raises(ValueError, match="format_version"):
        Scene.from_dict(data)


def test_scene_errors(library):
    with pytest.raises(KeyError, match="unknown object id 555"):
        generate_scene(library, object_ids=[100, 555])
    with pytest.raises(ValueError, match="at least one object id"):
        generate_scene(library, object_ids=[])
    with pytest.raises(ConfigError, match="num_objects"):
        SceneConfig(num_objects=0)
    with pytest.raises(ValueError, match="distinct"):
        Scene(0, "packed", np.array([1, 1]), np.stack([np.eye(4)] * 2))
    with pytest.raises(ValueError, match="expected \\(2, 4, 4\\)"):
        Scene(0, "packed", np.array([1, 2]), np.eye(4))


def test_scene_configs_load():
    packed = load_scene_config(WORLD_CONFIGS / "scene_packed.yaml")
    pile = load_scene_config(WORLD_CONFIGS / "scene_pile.yaml")
    train = load_scene_config(WORLD_CONFIGS / "scene_train.yaml")
    assert (packed.layout, packed.num_objects, packed.object_split) == ("packed", 5, "novel")
    assert (pile.layout, pile.num_objects) == ("pile", 5)
    assert train.num_objects is None and train.poisson_lambda == 4.0 and train.object_split == "seen"
    assert packed.workspace_size_m == (0.3, 0.3)


def test_default_pool_is_the_seen_split(library):
    scene = generate_scene(library, SceneConfig(num_objects=2), seed=4)
    assert set(scene.object_ids.tolist()) <= set(load_object_split().seen)
