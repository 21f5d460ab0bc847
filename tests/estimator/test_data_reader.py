"""Reader and layout: the GraspNet layout, clouds and masks, and a generated mini dataset read back."""

import re
import shutil
import xml.etree.ElementTree as ET

import numpy as np
import pytest
from scipy.spatial import cKDTree
from scipy.spatial.transform import Rotation

from estimator.config import ConfigError
from estimator.data.layout import GRASPNET_SPLITS, LAYOUT, GraspNetLayout, resolve_splits
from estimator.data.pairs import PairConfig, make_pair
from estimator.data.reader import (
    DatasetFileError,
    GraspNetReader,
    SampleConfig,
    WorkspaceConfig,
    depth_to_cloud,
    graspnet_workspace_mask,
)
from estimator.geometry import invert, transform_points
from estimator.pointcloud import sample_indices
from tests.estimator.mini_data import mini_root

# The real GraspNet-1Billion layout as graspnetAPI documents it (graspnet.md 5.1), written out
# independently of estimator.data.layout; graspness is what GSNet's generate_graspness.py adds.
REAL_LAYOUT = {
    "scenes/scene_0007/object_id_list.txt",
    "scenes/scene_0007/rs_wrt_kn.npy",
    "scenes/scene_0007/realsense/rgb/0012.png",
    "scenes/scene_0007/realsense/depth/0012.png",
    "scenes/scene_0007/realsense/label/0012.png",
    "scenes/scene_0007/realsense/meta/0012.mat",
    "scenes/scene_0007/realsense/annotations/0012.xml",
    "scenes/scene_0007/realsense/rect/0012.npy",
    "scenes/scene_0007/realsense/camK.npy",
    "scenes/scene_0007/realsense/camera_poses.npy",
    "scenes/scene_0007/realsense/cam0_wrt_table.npy",
    "models/005/nontextured.ply",
    "models/005/textured.obj",
    "models/005/textured.sdf",
    "dex_models/005.pkl",
    "grasp_label/005_labels.npz",
    "collision_label/scene_0007/collision_labels.npz",
    "graspness/scene_0007/realsense/0012.npy",
}


def test_every_layout_entry_is_a_documented_real_path():
    layout = GraspNetLayout("/root", camera="realsense")
    for key in LAYOUT:
        rel = layout.relpath(key, scene=7, ann=12, obj=5)
        assert rel in REAL_LAYOUT, key
        assert GraspNetLayout.match(rel) == key


def test_kinect_paths_and_unknown_key():
    layout = GraspNetLayout("/root", camera="kinect")
    assert layout.relpath("depth", scene=190, ann=255) == "scenes/scene_0190/kinect/depth/0255.png"
    with pytest.raises(KeyError, match="unknown layout key"):
        layout.relpath("nope")
    with pytest.raises(ValueError, match="camera"):
        GraspNetLayout("/root", camera="zed")


def test_depth_to_cloud_pinhole():
    K = np.array([[500.0, 0, 2.0], [0, 400.0, 1.0], [0, 0, 1]])
    depth = np.zeros((3, 5), np.uint16)
    depth[2, 4] = 1500  # u = 4, v = 2
    cloud = depth_to_cloud(depth, K, 1000.0)
    assert cloud.shape == (3, 5, 3)
    np.testing.assert_allclose(cloud[2, 4], [(4 - 2) * 1.5 / 500, (2 - 1) * 1.5 / 400, 1.5])
    assert not cloud[0, 0].any()


def test_graspnet_workspace_mask_is_foreground_bbox_plus_outlier_in_table_frame():
    T_table_camera = np.eye(4)
    T_table_camera[:3, 3] = [0.0, 0.0, 1.0]
    cloud = np.array([[[0.0, 0, 0], [0.1, 0, 0], [0.115, 0, 0], [0.125, 0, 0]]])
    label = np.array([[1, 2, 0, 0]])
    mask = graspnet_workspace_mask(cloud, label, T_table_camera, outlier_m=0.02)
    np.testing.assert_array_equal(mask, [[True, True, True, False]])
    assert not graspnet_workspace_mask(cloud, np.zeros_like(label), T_table_camera).any()


def test_sampling_is_seeded_and_pads_with_repeats():
    a = sample_indices(100, 30, np.random.default_rng(5))
    b = sample_indices(100, 30, np.random.default_rng(5))
    np.testing.assert_array_equal(a, b)
    assert len(np.unique(a)) == 30
    c = sample_indices(10, 25, np.random.default_rng(0))
    assert len(c) == 25 and set(c[:10]) == set(range(10))
    with pytest.raises(ValueError, match="empty"):
        sample_indices(0, 5, np.random.default_rng(0))


# --- a generated mini dataset read back ------------------------------------------------------
def _reader():
    return GraspNetReader(mini_root())


def test_frame_shapes_dtypes_and_intrinsics():
    reader = _reader()
    f = reader.frame(0, 2)
    h, w = f.depth.shape
    assert (w, h) == (320, 180)
    assert f.depth.dtype == np.uint16 and f.rgb.dtype == np.uint8 and f.rgb.shape == (h, w, 3)
    assert f.label.shape == (h, w) and f.label.dtype == np.int32
    ids = reader.object_ids(0)
    np.testing.assert_array_equal(f.meta.object_ids, ids)
    assert set(np.unique(f.label)) <= {0, *(ids + 1)}
    np.testing.assert_allclose(f.meta.K, reader.camK(0))
    assert f.meta.factor_depth == 1000.0
    assert f.meta.poses.shape == (len(ids), 4, 4)
    for T in f.meta.poses:
        np.testing.assert_allclose(T[:3, :3] @ T[:3, :3].T, np.eye(3), atol=1e-9)
    np.testing.assert_allclose(reader.camera_poses(0)[0], np.eye(4), atol=1e-12)


def test_frames_agree_with_poses_models_and_the_table():
    reader = _reader()
    f = reader.frame(0, 1)
    cloud = f.cloud()
    valid = f.depth > 0
    # object pixels lie on the posed model surface (the noise model scales each frame's depth by
    # ~1 %, i.e. a few mm here)
    for obj, T in zip(f.meta.object_ids, f.meta.poses):
        pts = cloud[valid & (f.label == obj + 1)]
        model = transform_points(T, reader.model_points(int(obj)))
        dist, _ = cKDTree(model).query(pts)
        assert np.median(dist) < 0.008, obj
    # background pixels near the objects lie on the table plane z = 0 of T_table_camera
    table = transform_points(f.T_table_camera, cloud[valid & (f.label == 0)])
    near = np.linalg.norm(table[:, :2], axis=1) < 0.2
    assert np.median(np.abs(table[near, 2])) < 0.008
    # the annotation XML carries the same poses (4 decimals), in graspnetAPI's format
    root = ET.parse(reader.layout.path("annotation", scene=0, ann=1)).getroot()
    for obj_el, obj, T in zip(root, f.meta.object_ids, f.meta.poses):
        assert int(obj_el.find("obj_id").text) == obj
        np.testing.assert_allclose([float(v) for v in obj_el.find("pos_in_world").text.split()], T[:3, 3], atol=1e-4)
        w, x, y, z = (float(v) for v in obj_el.find("ori_in_world").text.split())
        np.testing.assert_allclose(Rotation.from_quat([x, y, z, w]).as_matrix(), T[:3, :3], atol=1e-3)


def test_graspness_file_indexes_the_masked_cloud():
    reader = _reader()
    f = reader.frame(1, 0)
    mask = f.mask(WorkspaceConfig())
    g = reader.graspness(1, 0)
    assert g.shape == (mask.sum(), 1) and g.dtype == np.float64
    assert g.min() == 0.0 and g.max() == 1.0
    # graspness is higher on objects than on the table, where it only copies the nearest object point
    on_object = f.label[mask] > 0
    assert g[on_object].mean() > g[~on_object].mean()


def test_frame_sample_carries_labels_in_the_camera_frame():
    reader = _reader()
    cfg = SampleConfig(num_points=4000, min_object_points=20)
    s = reader.frame_sample(0, 3, cfg, np.random.default_rng(0))
    assert s.points.shape == (4000, 3) and s.points.dtype == np.float32
    assert s.segment.shape == s.graspness.shape == s.has_approach.shape == (4000,)
    assert s.objectness.any() and (~s.objectness).any()
    assert s.grasps, "objects with enough points carry grasp labels"
    for og in s.grasps:
        k = list(s.object_ids).index(og.object_id)
        label = reader.grasp_label(og.object_id)
        assert og.scores.shape == og.widths.shape == og.collision.shape == (len(og.points), 300, 12, 4)
        assert len(og.points) == len(label.points)  # Np < 300: all points kept (GSNet rule)
        np.testing.assert_array_equal(og.points, label.points)
        np.testing.assert_allclose(og.points_camera, transform_points(s.object_poses[k], label.points))
        assert og.collision[~label.collision].mean() > 0.5  # scene collisions (table, neighbours) added
    approach = s.best_approach[s.has_approach]
    np.testing.assert_allclose(np.linalg.norm(approach, axis=1), 1.0, atol=1e-5)
    again = reader.frame_sample(0, 3, cfg, np.random.default_rng(0))
    np.testing.assert_array_equal(s.points, again.points)


def test_frame_sample_object_graspness_lifts_every_object_to_its_best_point():
    reader = _reader()
    rng = np.random.default_rng
    frame = reader.frame_sample(0, 3, SampleConfig(num_points=4000, min_object_points=20), rng(0))
    obj = reader.frame_sample(0, 3, SampleConfig(num_points=4000, min_object_points=20, graspness_norm="object"),
                              rng(0))
    np.testing.assert_array_equal(frame.points, obj.points)
    on_object = frame.segment > 0
    np.testing.assert_array_equal(obj.graspness[~on_object], frame.graspness[~on_object])
    assert np.all(obj.graspness >= frame.graspness - 1e-6)
    # each object's values are its frame values over one factor: the best point's
    full = reader.graspness(0, 3)[:, 0]
    labels = reader.frame(0, 3).label[reader.frame(0, 3).mask(WorkspaceConfig())]
    for o in np.unique(frame.segment[on_object]):
        m = frame.segment == o
        peak = full[labels == o].max()
        assert peak > 0
        np.testing.assert_allclose(obj.graspness[m], frame.graspness[m] / peak, rtol=1e-5)
    with pytest.raises(ConfigError, match="graspness_norm"):
        SampleConfig(graspness_norm="scene")


def test_pair_matches_coincide_in_3d():
    reader = _reader()
    cfg = PairConfig(sample=SampleConfig(num_points=6000, min_object_points=20))
    pair = make_pair(reader, 0, 0, cfg, np.random.default_rng(1), aux_ann=1)
    np.testing.assert_allclose(pair.T_ref_aux, invert(reader.camera_poses(0)[0]) @ reader.camera_poses(0)[1])
    assert len(pair.matches) > 100
    ref = pair.ref.points[pair.matches[:, 0]]
    aux = transform_points(pair.T_ref_aux, pair.aux.points[pair.matches[:, 1]])
    assert np.linalg.norm(ref - aux, axis=1).max() <= 0.005
    # in the table frame too: both ends are the same place seen from two cameras
    T0, T1 = pair.ref.T_table_camera, pair.aux.T_table_camera
    gap = (transform_points(T0, pair.ref.points[pair.matches[:, 0]])
           - transform_points(T1, pair.aux.points[pair.matches[:, 1]]))
    assert np.linalg.norm(gap, axis=1).max() <= 0.005 + 1e-6
    if len(pair.non_matches):
        assert np.all(pair.ref.segment[pair.non_matches[:, 0]] == pair.aux.segment[pair.non_matches[:, 1]])
        assert pair.non_match_angle_rad.min() > np.deg2rad(60.0)


def test_reader_opens_only_real_layout_files_and_they_all_exist(monkeypatch):
    opened = []
    original = GraspNetLayout.path

    def recording(self, key, **kw):
        p = original(self, key, **kw)
        opened.append(p)
        return p

    monkeypatch.setattr(GraspNetLayout, "path", recording)
    reader = GraspNetReader(mini_root())
    make_pair(reader, 1, 2, PairConfig(sample=SampleConfig(num_points=2000, min_object_points=20)),
              np.random.default_rng(0))
    reader.model_points(int(reader.object_ids(1)[0]))
    reader.model_mesh(int(reader.object_ids(1)[0]))
    rel = {p.relative_to(mini_root()).as_posix() for p in opened}
    kinds = {GraspNetLayout.match(r) for r in rel}
    assert {"depth", "meta", "grasp_label", "collision_label", "graspness", "camera_poses"} <= kinds
    for r in rel:
        assert (mini_root() / r).is_file(), r  # what the reader needs exists in our data
        generic = re.sub(r"scene_\d{4}", "scene_0007", r)
        generic = re.sub(r"(?<=/)\d{4}\.", "0012.", generic)
        generic = re.sub(r"(?<=models/)\d{3}|^grasp_label/\d{3}", lambda m: m.group(0)[:-3] + "005", generic)
        assert generic in REAL_LAYOUT, r  # ... and exists in the real dataset's layout


def test_missing_and_corrupt_files_are_named(tmp_path):
    root = tmp_path / "mini"
    shutil.copytree(mini_root(), root)
    layout = GraspNetLayout(root)
    layout.path("depth", scene=0, ann=1).unlink()
    reader = GraspNetReader(root)
    with pytest.raises(DatasetFileError, match=r"scene_0000/realsense/depth/0001\.png: missing"):
        reader.frame(0, 1)
    layout.path("meta", scene=0, ann=2).write_bytes(b"not a mat file")
    with pytest.raises(DatasetFileError, match=r"meta/0002\.mat: corrupt"):
        reader.meta(0, 2)
    obj = int(reader.object_ids(0)[0])
    layout.path("grasp_label", obj=obj).write_bytes(b"PK\x03\x04 truncated")
    with pytest.raises(DatasetFileError, match=rf"grasp_label/{obj:03d}_labels\.npz"):
        reader.grasp_label(obj)
    with pytest.raises(DatasetFileError, match="dataset root does not exist"):
        GraspNetReader(tmp_path / "nowhere")


def test_splits_come_from_the_flag_else_the_dataset_else_graspnet(tmp_path):
    splits, origin = resolve_splits(None, tmp_path)
    assert splits == GRASPNET_SPLITS and origin == "GraspNet-1Billion's splits (the dataset has no splits.yaml)"
    (tmp_path / "splits.yaml").write_text("splits:\n  train: [0, 3]\n  test_seen: [4, 5]\n")
    assert resolve_splits(None, tmp_path) == ({"train": (0, 3), "test_seen": (4, 5)}, str(tmp_path / "splits.yaml"))
    assert resolve_splits("graspnet", tmp_path)[0] == GRASPNET_SPLITS
    preset = tmp_path / "preset.yaml"
    preset.write_text("splits:\n  train: [0, 0]\n")
    assert resolve_splits(str(preset), tmp_path) == ({"train": (0, 0)}, f"--splits {preset}")
    preset.write_text("splits:\n  train: [3, 1]\n")
    with pytest.raises(ConfigError, match=r"preset.yaml: splits.train: must be \[first, last\]"):
        resolve_splits(str(preset), tmp_path)
