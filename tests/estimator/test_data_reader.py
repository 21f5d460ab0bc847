"""Reader and layout: the GraspNet layout, clouds and masks, and a generated mini dataset read back."""

import numpy as np
import pytest

from estimator.data.layout import LAYOUT, GraspNetLayout
from estimator.data.reader import depth_to_cloud, graspnet_workspace_mask, sample_indices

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
