"""Synthetic datasets in the exact GraspNet-1Billion layout (``grasp-datagen``).

What is written (paths: :mod:`estimator.data.layout`):

* per scene: ``object_id_list.txt``; per view (``realsense``): ``rgb``/``depth``/``label`` PNGs
  (depth uint16 mm, label = object_id + 1), ``meta/NNNN.mat`` (``poses`` (3, 4, N)
  T_camera_object, ``cls_indexes`` (1, N), ``intrinsic_matrix``, ``factor_depth``),
  ``annotations/NNNN.xml`` (graspnetAPI's format); ``camK.npy``, ``camera_poses.npy``
  (T_cam0_cami) and ``cam0_wrt_table.npy`` (T_table_cam0);
* per object: GraspNet's model files (:mod:`estimator.data.models`: ``nontextured.ply``, a dense
  mesh whose vertices the evaluator poses, ``textured.obj`` and its SDF ``textured.sdf``, for force
  closure) and ``grasp_label/XXX_labels.npz`` (:mod:`~sim.datagen.labels`);
* per scene: ``collision_label/scene_XXXX/collision_labels.npz``; per frame: GSNet graspness;
* at the root: ``manifest.yaml`` and ``splits.yaml`` (:mod:`~sim.datagen.integrity`).

Label images mark only pixels with a depth return: GraspNet's workspace mask takes the box of
all foreground pixels, and one without depth projects to the camera origin.

Modules: :mod:`~sim.datagen.presets` (the presets), :mod:`~sim.datagen.labels` (grasp and
collision labels), :mod:`~sim.datagen.files` (GraspNet's file formats), :mod:`~sim.datagen.graspness`,
:mod:`~sim.datagen.integrity` (manifest, adoption, partial and corrupt files),
:mod:`~sim.datagen.pipeline` (generation, resuming, shards) and :mod:`~sim.datagen.cli`.

Example:
    >>> from sim.datagen import generate, load_preset
    >>> generate("data/mini", load_preset("mini"), workers=2)  # doctest: +SKIP
"""

from sim.datagen.cli import main
from sim.datagen.files import annotation_xml
from sim.datagen.graspness import write_graspness
from sim.datagen.integrity import DatasetMismatchError
from sim.datagen.labels import compute_object_label, compute_scene_collision, farthest_points, label_points
from sim.datagen.pipeline import generate, make_scenes
from sim.datagen.presets import CameraConfig, DatagenConfig, LabelConfig, ViewsConfig, camera_views, load_preset

__all__ = [
    "CameraConfig",
    "DatagenConfig",
    "DatasetMismatchError",
    "LabelConfig",
    "ViewsConfig",
    "annotation_xml",
    "camera_views",
    "compute_object_label",
    "compute_scene_collision",
    "farthest_points",
    "generate",
    "label_points",
    "load_preset",
    "main",
    "make_scenes",
    "write_graspness",
]
