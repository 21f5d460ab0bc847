"""GraspNet's per-object model files as grasp-datagen writes them (mini preset)."""

import shutil

import numpy as np
import open3d as o3d
import trimesh

from estimator.data.layout import GraspNetLayout
from estimator.data.models import mesh_ply, ply_counts, write_model_files
from estimator.data.reader import GraspNetReader
from estimator.sdf import read_sdf
from sim.datagen import load_preset
from tests.estimator.mini_data import mini_root


def _first_object(root) -> int:
    return int(GraspNetReader(root).object_ids(0)[0])


def test_nontextured_ply_is_a_dense_mesh_on_the_objects_surface():
    root = mini_root()
    layout = GraspNetLayout(root)
    obj = _first_object(root)
    data = layout.path("model_points", obj=obj).read_bytes()
    counts = ply_counts(data)
    assert counts["face"] > 0 and counts["vertex"] >= 0.8 * load_preset("mini").labels.model_points
    ply = trimesh.load(layout.path("model_points", obj=obj), process=False)
    assert len(ply.faces) == counts["face"]
    stored = trimesh.load(layout.path("model_mesh", obj=obj), process=False, force="mesh")
    assert abs(ply.area - stored.area) < 1e-5 * stored.area  # split triangles: the same surface
    _, dist, _ = trimesh.proximity.closest_point(stored, ply.vertices[::25])
    assert dist.max() < 1e-6
    # graspnetAPI reads it with open3d as points: the mesh's vertices
    cloud = o3d.io.read_point_cloud(str(layout.path("model_points", obj=obj)))
    assert len(cloud.points) == counts["vertex"]


def test_textured_sdf_is_the_meshs_signed_distance_on_sdfgens_grid():
    root = mini_root()
    layout = GraspNetLayout(root)
    obj = _first_object(root)
    sdf = read_sdf(layout.path("model_sdf", obj=obj))
    mesh = trimesh.load(layout.path("model_mesh", obj=obj), process=False, force="mesh")
    assert sdf.shape == (100, 100, 100)
    assert abs(sdf.resolution - mesh.extents.max() / 90) < 1e-6 * sdf.resolution + 1e-8
    points, faces = trimesh.sample.sample_surface(mesh, 200, seed=0)
    normals = mesh.face_normals[faces]
    dx = sdf.resolution
    on = sdf.interpolate(sdf.to_grid(points))
    assert np.abs(on).max() < 0.5 * dx
    out = sdf.interpolate(sdf.to_grid(points + 2 * dx * normals))
    inward = sdf.interpolate(sdf.to_grid(points - 0.5 * dx * normals))
    assert np.median(out) > 1.5 * dx and np.median(inward) < 0


def test_missing_files_are_added_and_a_point_cloud_ply_becomes_a_mesh(tmp_path):
    src = GraspNetLayout(mini_root())
    obj = _first_object(mini_root())
    layout = GraspNetLayout(tmp_path)
    layout.path("model_mesh", obj=obj).parent.mkdir(parents=True)
    shutil.copy(src.path("model_mesh", obj=obj), layout.path("model_mesh", obj=obj))
    points = np.random.default_rng(0).random((100, 3)).astype(np.float32)
    layout.path("model_points", obj=obj).write_bytes(mesh_ply(points, np.zeros((0, 3), dtype=np.int32)))
    write_model_files(layout, obj, None, dense_vertices=5000)
    assert ply_counts(layout.path("model_points", obj=obj).read_bytes())["face"] > 0
    for key in ("model_points", "model_mesh", "model_sdf"):
        assert layout.path(key, obj=obj).read_bytes() == src.path(key, obj=obj).read_bytes()
    before = {k: layout.path(k, obj=obj).stat().st_mtime_ns for k in ("model_points", "model_mesh", "model_sdf")}
    write_model_files(layout, obj, None, dense_vertices=5000)  # complete: nothing is rewritten
    assert before == {k: layout.path(k, obj=obj).stat().st_mtime_ns for k in before}
