"""The inference API: depth -> cloud, preprocessing, predict, collision filtering, NMS, top-k."""

from __future__ import annotations

import dataclasses
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

import estimator
from estimator.cell import Box
from estimator.geometry import make_transform, rot_x, viewpoint_to_rotation
from estimator.grasp import GraspSet
from estimator.inference import (
    GraspEstimator,
    below_table_mask,
    cloud_from_depth,
    collision_mask,
    sample_points,
    voxel_downsample,
)
from estimator.model.config import CollisionConfig, InferenceConfig, load_estimator_config
from estimator.pointcloud import measured_pixels, pixel_points

ROOT = Path(__file__).resolve().parents[2]
TINY = ROOT / "configs/estimator/tiny.yaml"
K = np.array([[600.0, 0.0, 3.5], [0.0, 600.0, 2.5], [0.0, 0.0, 1.0]])


def _scene(rng, n=1500):
    """A table at 0.6 m with two boxes, in the reference frame, and an aux view of it."""
    table = np.column_stack([rng.uniform(-0.15, 0.15, n), rng.uniform(-0.1, 0.1, n), np.full(n, 0.6)])
    box = np.column_stack([rng.uniform(-0.03, 0.03, n // 3), rng.uniform(-0.02, 0.02, n // 3), np.full(n // 3, 0.55)])
    ref = np.concatenate([table, box])
    T_ref_aux = make_transform(rot_x(0.4), [0.0, -0.2, 0.05])
    aux = (ref - T_ref_aux[:3, 3]) @ T_ref_aux[:3, :3]  # the same scene seen from the aux camera
    return ref, aux, T_ref_aux


@pytest.fixture(scope="module")
def est() -> GraspEstimator:
    cfg = load_estimator_config(TINY)
    est = GraspEstimator.from_config(cfg, seed=0)
    with torch.no_grad():  # make every point graspable so that predictions are non-trivial
        est.model.graspable.conv.weight.zero_()
        est.model.graspable.conv.bias.copy_(torch.tensor([-5.0, 5.0, 5.0]))
    return est


def test_cloud_from_depth_back_projects_and_crops():
    depth = np.zeros((5, 7))
    depth[2, 3] = 0.5  # (u, v) = (3, 2)
    depth[4, 6] = 1.2
    depth[0, 0] = np.nan
    cloud = cloud_from_depth(depth, K)
    np.testing.assert_allclose(cloud, [[(3 - 3.5) * 0.5 / 600, (2 - 2.5) * 0.5 / 600, 0.5],
                                       [(6 - 3.5) * 1.2 / 600, (4 - 2.5) * 1.2 / 600, 1.2]])
    box = Box(min_m=(-1.0, -1.0, 0.0), max_m=(1.0, 1.0, 1.0))
    np.testing.assert_allclose(cloud_from_depth(depth, K, box), cloud[:1])
    # the same box given in a frame 0.5 m further along z keeps the far point instead
    T_box_camera = make_transform(t=[0.0, 0.0, -0.5])
    np.testing.assert_allclose(cloud_from_depth(depth, K, box, T_box_camera), cloud)
    with pytest.raises(ValueError, match="millimetres"):
        cloud_from_depth(np.zeros((5, 7), dtype=np.uint16), K)
    with pytest.raises(ValueError, match="intrinsic"):
        cloud_from_depth(depth, np.eye(2))


@pytest.mark.parametrize("dtype", [np.float32, np.float64])
@pytest.mark.parametrize("scale", [1.0137, np.float64(0.9871)])
def test_measured_pixels_rescaled_give_the_rescaled_images_cloud_exactly(dtype, scale):
    # the app back-projects a capture once and rescales its pixels' depth after the table
    # refinement: its cloud must be the one of the rescaled image, to the last bit
    rng = np.random.default_rng(0)
    depth = rng.uniform(0.3, 1.2, (48, 64)).astype(dtype)
    depth[rng.random(depth.shape) < 0.2] = 0.0
    K64 = np.array([[60.0, 0.0, 31.7], [0.0, 61.0, 23.2], [0.0, 0.0, 1.0]])
    u, v, z = measured_pixels(depth)
    assert z.dtype == dtype and len(u) == np.count_nonzero(depth)
    np.testing.assert_array_equal(pixel_points(u, v, z, K64), cloud_from_depth(depth, K64))
    np.testing.assert_array_equal(pixel_points(u, v, z / scale, K64), cloud_from_depth(depth / scale, K64))


def test_sample_points_and_voxel_downsample():
    rng = np.random.default_rng(0)
    pts = rng.normal(size=(10, 3))
    few = sample_points(pts, 25, np.random.default_rng(1))
    assert few.shape == (25, 3) and np.array_equal(few[:10], pts)  # all points, then repeats
    many = sample_points(pts, 4, np.random.default_rng(1))
    assert len({tuple(p) for p in many}) == 4
    grid = voxel_downsample(np.array([[0.001, 0.001, 0.001], [0.003, 0.003, 0.003], [0.012, 0.0, 0.0]]), 0.01)
    np.testing.assert_allclose(sorted(grid.tolist()), [[0.002, 0.002, 0.002], [0.012, 0.0, 0.0]])


def _grasp(t, approach=(0.0, 0.0, 1.0), width=0.05, depth=0.02):
    R = viewpoint_to_rotation(np.array([approach]), 0.0)
    return GraspSet.create(score=[1.0], width=width, depth=depth, rotation=R, translation=[t])


def test_collision_mask_detects_fingers_in_the_scene():
    cfg = CollisionConfig()
    # a grasp approaching along +z at the origin; closing axis y
    free = _grasp([0.0, 0.0, 0.0])
    R = free.rotation[0]
    # a dense patch of points exactly where the +y finger goes (x_g in (d-L, d), y_g in (w/2, w/2 + f))
    xs, zs = np.meshgrid(np.linspace(-0.035, 0.015, 11), np.linspace(-0.008, 0.008, 5))
    finger = np.column_stack([xs.ravel(), np.full(xs.size, 0.03), zs.ravel()])
    # points between the fingers (the object being grasped) never count as collisions
    between = np.column_stack([np.zeros(20), np.linspace(-0.02, 0.02, 20), np.zeros(20)])
    to_scene = lambda q: q @ R.T  # noqa: E731 (gripper frame -> scene frame, t = 0)
    assert not collision_mask(free, to_scene(between), cfg)[0]
    assert collision_mask(free, to_scene(np.concatenate([between, finger])), cfg)[0]
    # the same points 0.2 m away do not collide
    assert not collision_mask(_grasp([0.2, 0.0, 0.0]), to_scene(finger), cfg)[0]
    # points in the approach corridor behind the palm collide
    corridor = np.column_stack([np.full(10, -0.07), np.linspace(-0.02, 0.02, 10), np.zeros(10)])
    assert collision_mask(free, to_scene(corridor), cfg)[0]
    assert collision_mask(GraspSet.empty(), to_scene(corridor), cfg).shape == (0,)


def test_predict_gives_sorted_grasps_in_the_reference_frame_deterministically(est):
    rng = np.random.default_rng(1)
    ref, aux, T = _scene(rng)
    g1 = est.predict(ref, aux, T)
    g2 = est.predict(ref.copy(), aux.copy(), T.copy())
    assert 0 < len(g1) <= est.config.inference.top_k
    np.testing.assert_array_equal(g1.to_array(), g2.to_array())
    assert np.all(np.diff(g1.score) <= 0)
    # seeds are reference points: every grasp centre is one of them
    d = np.min(np.linalg.norm(g1.translation[:, None] - ref[None], axis=2), axis=1)
    assert d.max() < 1e-6
    np.testing.assert_allclose(np.linalg.det(g1.rotation), 1.0, atol=1e-6)
    # a different seed samples different points
    other = est.with_inference(seed=5).predict(ref, aux, T)
    assert not np.array_equal(other.to_array(), g1.to_array())


def test_same_seed_gives_the_same_random_model():
    cfg = load_estimator_config(TINY)
    a = GraspEstimator.from_config(cfg, seed=3).model.state_dict()
    b = GraspEstimator.from_config(cfg, seed=3).model.state_dict()
    c = GraspEstimator.from_config(cfg, seed=4).model.state_dict()
    assert all(torch.equal(a[k], b[k]) for k in a)
    assert not all(torch.equal(a[k], c[k]) for k in a)


def test_postprocessing_switches(est):
    ref, aux, T = _scene(np.random.default_rng(2))
    inf = est.config.inference
    raw = est.with_inference(top_k=None, collision=CollisionConfig(enabled=False),
                             table=dataclasses.replace(inf.table, enabled=False),
                             nms=dataclasses.replace(inf.nms, enabled=False)).predict(ref, aux, T)
    assert len(raw) == est.config.model.seeds.num_seeds
    top3 = est.with_inference(top_k=3).predict(ref, aux, T)
    assert len(top3) <= 3
    floor = float(np.median(raw.score))
    assert np.all(est.with_inference(min_score=floor, top_k=None).predict(ref, aux, T).score >= floor)
    collided = est.with_inference(top_k=None, table=dataclasses.replace(inf.table, enabled=False),
                                  nms=dataclasses.replace(inf.nms, enabled=False))
    assert len(collided.predict(ref, aux, T)) < len(raw)  # table points block grasps approaching through it
    above = est.with_inference(top_k=None, collision=CollisionConfig(enabled=False),
                               nms=dataclasses.replace(inf.nms, enabled=False))
    assert len(above.predict(ref, aux, T)) < len(raw)  # and the table plane those reaching below it


def test_empty_inputs_give_no_grasps(est):
    ref, aux, T = _scene(np.random.default_rng(3))
    assert len(est.predict(np.zeros((0, 3)))) == 0
    far = Box(min_m=(5.0, 5.0, 5.0), max_m=(6.0, 6.0, 6.0))
    assert len(est.with_inference(workspace=far).predict(ref, aux, T)) == 0
    assert len(est.predict(np.full((10, 3), np.nan))) == 0
    blind = GraspEstimator.from_config(est.config, seed=0)
    with torch.no_grad():
        blind.model.graspable.conv.weight.zero_()
        blind.model.graspable.conv.bias.copy_(torch.tensor([5.0, -5.0, -5.0]))  # no object point anywhere
    assert len(blind.predict(ref, aux, T)) == 0


def test_predict_without_aux_and_bad_inputs(est):
    ref, aux, T = _scene(np.random.default_rng(4))
    assert len(est.predict(ref)) > 0  # the aux groups are then empty and masked
    with pytest.raises(ValueError, match="T_ref_aux"):
        est.predict(ref, aux)
    with pytest.raises(ValueError, match="rigid"):
        est.predict(ref, aux, np.diag([2.0, 1.0, 1.0, 1.0]))
    with pytest.raises(ValueError, match=r"\(N, 3\)"):
        est.predict(ref[:, :2])


def test_import_estimator_does_not_import_torch():
    code = ("import sys, estimator, estimator.geometry, estimator.grasp; "
            "assert 'torch' not in sys.modules, 'torch imported'; "
            "cfg = estimator.load_estimator_config(sys.argv[1]); assert 'torch' not in sys.modules; "
            "print(type(cfg).__name__, estimator.GraspEstimator.__name__)")
    out = subprocess.run([sys.executable, "-c", code, str(TINY)], capture_output=True, text=True, cwd=ROOT,
                         timeout=120)
    assert out.returncode == 0, out.stderr
    assert out.stdout.split() == ["EstimatorConfig", "GraspEstimator"]
    assert set(estimator.__all__) == {"EstimatorConfig", "GraspEstimator", "load", "load_estimator",
                                      "load_estimator_config"}


def test_the_table_filter_drops_grasps_whose_fingers_reach_below_the_table():
    rng = np.random.default_rng(0)
    table = np.c_[rng.uniform(-0.15, 0.15, (4000, 2)), np.full(4000, 0.6)]  # camera 0.6 m above, looking down
    # top-down grasps (approach = camera +z), 4 cm deep, centred 1 cm and 6 cm above the table
    down = viewpoint_to_rotation(np.array([[0.0, 0.0, 1.0]] * 2), np.zeros(2))
    grasps = GraspSet.create(score=[0.9, 0.8], width=0.05, rotation=down, depth=0.04,
                             translation=[[0.0, 0.0, 0.59], [0.0, 0.0, 0.54]])
    inference = InferenceConfig()
    assert below_table_mask(grasps, table, inference).tolist() == [True, False]
    # no plane (too few points on one), no filtering
    scattered = rng.uniform(-0.2, 0.2, (500, 3)) + [0.0, 0.0, 0.5]
    assert below_table_mask(grasps, scattered, inference).tolist() == [False, False]
    lenient = dataclasses.replace(inference, table=dataclasses.replace(inference.table, clearance_m=-0.05))
    assert below_table_mask(grasps, table, lenient).tolist() == [False, False]
