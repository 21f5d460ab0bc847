"""Grasp labels of GraspNet-1Billion's grid, computed with the shared analysis.

Per object (object frame): ``points`` (Np, 3) are farthest-point samples of the surface; for each
point, view (the 300 GraspNet views, approach = -view), in-plane angle (k * 15 deg) and depth
(0.01 .. 0.04 m) the label gripper (``labels.gripper`` of the preset; GraspNet's
``configs/gripper/graspnet_eval.yaml`` by default) is closed from its full
opening along its y axis on the finger-tip line x = depth (Dex-Net's line of action, which the
evaluator uses too):

* ``offsets[..., 2]`` (width): twice the distance from the grasp axis to the farther contact,
  plus ``width_margin_m`` on each side (the opening is symmetric about the grasp point); 0 where
  a finger touches nothing;
* ``scores``: the smallest force-closure mu on the grid 0.1 .. 1.2 at that width, -1 when the
  fingers find no two contacts, the width exceeds the opening or no mu works;
* ``collision``: the gripper at that width collides with the object itself.  It is evaluated
  where the grasp has force closure and is True elsewhere (no grasp either way).

Coarse presets compute only every ``view_stride``-th view; the others are stored in the full
(Np, 300, 12, 4) shape as invalid (score -1, width 0, collision True).

Scene collision labels (per scene object, same shape, ``arr_i`` in ``object_id_list.txt``
order) mark grasps colliding with anything in the scene: the object itself, the other objects or
the table (z < 0).  They are evaluated where the label is a valid, self-collision-free grasp and
are True elsewhere, so self collision is contained in them (every consumer, GSNet's graspness
and label code, graspnetAPI's loadGrasp, ANDs them with ``scores > 0``).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import trimesh
from numpy.typing import NDArray

from estimator.analysis import AnalysisScene, analyze, close_fingers, force_closure_mu
from estimator.evaluate import GRASPNET_ANALYSIS
from estimator.geometry import generate_views, transform_points, viewpoint_to_rotation
from estimator.gripper import GripperConfig
from sim.datagen.presets import LabelConfig

NUM_ANGLES = 12
NUM_DEPTHS = 4
ANGLES_RAD = np.arange(NUM_ANGLES) * np.pi / NUM_ANGLES
DEPTHS_M = 0.01 * np.arange(1, NUM_DEPTHS + 1)


def farthest_points(points: NDArray, k: int, rng: np.random.Generator) -> NDArray[np.int64]:
    """Indices of ``k`` farthest-point samples of ``points`` (N, 3), random start."""
    n = len(points)
    if k >= n:
        return np.arange(n)
    chosen = np.empty(k, dtype=np.int64)
    chosen[0] = rng.integers(n)
    dist = np.linalg.norm(points - points[chosen[0]], axis=1)
    for j in range(1, k):
        chosen[j] = int(np.argmax(dist))
        dist = np.minimum(dist, np.linalg.norm(points - points[chosen[j]], axis=1))
    return chosen


def _label_grasps(points: NDArray, view_ids: NDArray) -> tuple[NDArray, NDArray, NDArray]:
    """Grasp poses of points x views x angles x depths, flattened in that order: R, t, depth."""
    views = generate_views()[view_ids]
    n_v = len(view_ids)
    R_va = viewpoint_to_rotation(np.repeat(-views, NUM_ANGLES, axis=0), np.tile(ANGLES_RAD, n_v))
    per_point = n_v * NUM_ANGLES * NUM_DEPTHS
    R = np.tile(np.repeat(R_va, NUM_DEPTHS, axis=0), (len(points), 1, 1))
    t = np.repeat(points, per_point, axis=0)
    depth = np.tile(DEPTHS_M, len(points) * n_v * NUM_ANGLES)
    return R, t, depth


def compute_object_label(
    mesh: trimesh.Trimesh, object_id: int, cfg: LabelConfig, gripper: GripperConfig, spacing_m: float,
    rng: np.random.Generator,
) -> dict[str, NDArray]:
    """The GraspNet label arrays of one object (module docstring) at ``cfg.grasp_points``
    farthest-point samples of its surface: points, offsets, collision, scores."""
    samples, _ = trimesh.sample.sample_surface(mesh, max(20 * cfg.grasp_points, 2000), seed=rng)
    points = samples[farthest_points(samples, cfg.grasp_points, rng)]
    return label_points(mesh, object_id, points, cfg, gripper, spacing_m)


def label_points(
    mesh: trimesh.Trimesh, object_id: int, points: NDArray, cfg: LabelConfig, gripper: GripperConfig,
    spacing_m: float,
) -> dict[str, NDArray]:
    """GraspNet label arrays for given grasp points (Np, 3) on ``mesh`` (object frame)."""
    points = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    n = len(points)
    view_ids = np.arange(0, 300, cfg.view_stride)
    shape = (n, 300, NUM_ANGLES, NUM_DEPTHS)
    scores = np.full(shape, -1.0, dtype=np.float32)
    widths = np.zeros(shape, dtype=np.float32)
    collision = np.ones(shape, dtype=bool)
    scene = AnalysisScene.single(mesh, object_id, point_spacing_m=spacing_m)
    acfg = GRASPNET_ANALYSIS
    per_point = len(view_ids) * NUM_ANGLES * NUM_DEPTHS
    step = max(1, cfg.chunk_grasps // per_point)
    for start in range(0, n, step):
        chunk = points[start:start + step]
        R, t, depth = _label_grasps(chunk, view_ids)
        # 1) close from the full opening: contacts and force closure
        contacts = close_fingers(scene, R, t, gripper.max_width_m, depth, gripper, acfg)
        mu, _ = force_closure_mu(contacts, acfg)
        # the opening is symmetric about t: it must clear the farther contact, plus the margin
        y_off = np.einsum("nfc,nc->nf", contacts.points - t[:, None, :], R[:, :, 1])
        width = 2.0 * (np.maximum(-y_off[:, 0], y_off[:, 1]) + cfg.width_margin_m)
        ok = (mu > 0) & np.isfinite(width) & (width <= gripper.max_width_m)
        # 2) the gripper at that opening: collision with the object itself, mu again
        res = analyze(scene, R[ok], t[ok], width[ok], depth[ok], gripper, acfg)
        flat_scores = np.full(len(R), -1.0)
        flat_scores[ok] = res.mu
        flat_width = np.where(np.isfinite(width), width, 0.0)
        flat_coll = np.ones(len(R), dtype=bool)
        flat_coll[ok] = res.collision
        block = (len(chunk), len(view_ids), NUM_ANGLES, NUM_DEPTHS)
        scores[start:start + len(chunk), view_ids] = flat_scores.reshape(block)
        widths[start:start + len(chunk), view_ids] = flat_width.reshape(block)
        collision[start:start + len(chunk), view_ids] = flat_coll.reshape(block)
    offsets = np.empty((*shape, 3), dtype=np.float32)
    offsets[..., 0] = ANGLES_RAD[None, None, :, None]
    offsets[..., 1] = DEPTHS_M[None, None, None, :]
    offsets[..., 2] = widths
    return {"points": points.astype(np.float32), "offsets": offsets, "collision": collision, "scores": scores}


def compute_scene_collision(
    world_meshes: Sequence[trimesh.Trimesh], object_ids: Sequence[int], T_table_objects: NDArray,
    labels: Sequence[dict[str, NDArray]], gripper: GripperConfig, spacing_m: float, chunk: int,
) -> list[NDArray[np.bool_]]:
    """Per scene object, (Np, 300, 12, 4) collision of its label grasps with the whole scene
    (all objects and the table z < 0); True wherever the label is not a valid self-collision-free grasp."""
    scene = AnalysisScene(world_meshes, object_ids, T_table_objects, table_z_m=0.0, point_spacing_m=spacing_m)
    acfg = GRASPNET_ANALYSIS
    out = []
    for label, T in zip(labels, T_table_objects):
        scores, offsets = label["scores"], label["offsets"]
        coll = np.ones(scores.shape, dtype=bool)
        cand = np.argwhere((scores > 0) & ~label["collision"])
        views = generate_views()
        for s in range(0, len(cand), chunk):
            c = cand[s:s + chunk]
            R_obj = viewpoint_to_rotation(-views[c[:, 1]], ANGLES_RAD[c[:, 2]])
            R = np.einsum("ij,njk->nik", T[:3, :3], R_obj)
            t = transform_points(T, label["points"][c[:, 0]])
            width = offsets[c[:, 0], c[:, 1], c[:, 2], c[:, 3], 2]
            res = analyze(scene, R, t, width, DEPTHS_M[c[:, 3]], gripper, acfg)
            coll[c[:, 0], c[:, 1], c[:, 2], c[:, 3]] = res.collision
        out.append(coll)
    return out
