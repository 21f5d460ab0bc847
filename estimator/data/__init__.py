"""Data in the GraspNet-1Billion layout: paths, reader, graspness labels, cross-view pairs.

Torch-free: samples are numpy dataclasses (:class:`FrameSample`, :class:`PairSample`) that the
training code turns into tensors.

Example:
    >>> from estimator.data import GraspNetReader, PairConfig, make_pair
    >>> reader = GraspNetReader("data/mini")  # doctest: +SKIP
    >>> pair = make_pair(reader, scene=0, ref_ann=0, cfg=PairConfig(), rng=np.random.default_rng(0))  # doctest: +SKIP
"""

from estimator.data.graspness import GRASPNESS_MU_MAX, best_views, point_graspness, scene_graspness
from estimator.data.layout import CAMERAS, GRASPNET_SPLITS, LAYOUT, GraspNetLayout, split_scenes
from estimator.data.pairs import PairConfig, PairSample, ViewPolicy, choose_aux_view, make_pair, relative_pose
from estimator.data.reader import (
    DatasetFileError,
    Frame,
    FrameMeta,
    FrameSample,
    GraspNetReader,
    ObjectGraspLabel,
    ObjectGrasps,
    SampleConfig,
    WorkspaceConfig,
    depth_to_cloud,
    graspnet_workspace_mask,
)

__all__ = [
    "CAMERAS",
    "GRASPNESS_MU_MAX",
    "GRASPNET_SPLITS",
    "LAYOUT",
    "DatasetFileError",
    "Frame",
    "FrameMeta",
    "FrameSample",
    "GraspNetLayout",
    "GraspNetReader",
    "ObjectGraspLabel",
    "ObjectGrasps",
    "PairConfig",
    "PairSample",
    "SampleConfig",
    "ViewPolicy",
    "WorkspaceConfig",
    "best_views",
    "choose_aux_view",
    "depth_to_cloud",
    "graspnet_workspace_mask",
    "make_pair",
    "point_graspness",
    "relative_pose",
    "scene_graspness",
    "split_scenes",
]
