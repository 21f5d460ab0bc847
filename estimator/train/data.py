"""Training data: cross-view pairs of a GraspNet-layout dataset as batched network inputs.

One item is one reference frame of the training scenes; its aux view is drawn anew every epoch
(:class:`~estimator.data.pairs.ViewPolicy`), and the item's randomness (point sampling, aux
draw, augmentation) comes from ``seed, epoch, index`` alone, so any worker count, a resumed run
and every rank of a distributed run see the same pair for the same (epoch, index).

GSNet's augmentation is one linear map A of the camera frame: a mirror x -> -x (p = 0.5) then
a rotation about the camera x axis.  It is applied as a change of coordinates of *both*
cameras: ref' = A ref, aux' = A aux, T_ref_aux' = A T_ref_aux A^-1 (still rigid, even when A
mirrors), object poses T_ref_object' = A T_ref_object.  Point labels, matches and non-matches
are unchanged.  With a mirror the label rotations R_pose R_view have det -1; the grasp stage
sees q = R^T (p - c), which the mirror leaves unchanged, and the parallel-jaw gripper is
symmetric about its closing axis, so the labels stay exact.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import torch
from numpy.typing import NDArray

from estimator.data.pairs import PairConfig, ViewPolicy, make_pair
from estimator.data.reader import GraspNetReader, SampleConfig
from estimator.model.config import EstimatorConfig
from estimator.model.losses import GraspTargets, ViewPairs

__all__ = ["PairBatch", "PairDataset", "TrainItem", "augmentation", "collate_pairs", "pair_config"]


def pair_config(config: EstimatorConfig) -> PairConfig:
    """The pair construction of a training config (points per view = ``inference.num_points``)."""
    train = config.train
    policy = (ViewPolicy("uniform") if train.aux_view == "uniform"
              else ViewPolicy("angular", *train.aux_angle_deg))
    sample = SampleConfig(num_points=config.inference.num_points, grasp_points_per_object=train.grasp_points_per_object,
                          graspness_norm=train.graspness_norm)
    return PairConfig(sample=sample, view_policy=policy, max_non_matches=train.max_non_matches)


def augmentation(rng: np.random.Generator, mirror: bool, rotation_deg: float) -> NDArray[np.float64]:
    """(3, 3) GSNet's map A = Rx(angle) @ (diag(-1, 1, 1) with p = 0.5 when ``mirror``)."""
    A = np.eye(3)
    if mirror and rng.random() < 0.5:
        A[0, 0] = -1.0
    angle = np.deg2rad(rng.uniform(-rotation_deg, rotation_deg))
    c, s = np.cos(angle), np.sin(angle)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]]) @ A


@dataclass(frozen=True)
class TrainItem:
    """One augmented pair, numpy only (cheap to send from a worker process).

    Attributes:
        ref: (N, 3) float32 reference cloud [m]; aux: (N', 3) aux cloud in its own frame, or
            None when the run does not feed the aux view.
        T_ref_aux: (4, 4) float64.
        ref_objectness, aux_objectness: (N,), (N',) bool point labels.
        ref_graspness, aux_graspness: (N,), (N',) float32 point labels.
        grasps: the reference view's objects' grasp labels, posed in the (augmented) ref frame.
        matches, non_matches: (P, 2), (Q, 2) int64 (ref, aux) indices; angles (Q,) [rad].
        scene, ref_ann, aux_ann: where the pair came from.
    """

    ref: NDArray[np.float32]
    aux: NDArray[np.float32] | None
    T_ref_aux: NDArray[np.float64]
    ref_objectness: NDArray[np.bool_]
    aux_objectness: NDArray[np.bool_] | None
    ref_graspness: NDArray[np.float32]
    aux_graspness: NDArray[np.float32] | None
    grasps: tuple[GraspTargets, ...]
    matches: NDArray[np.int64]
    non_matches: NDArray[np.int64]
    non_match_angle_rad: NDArray[np.float32]
    scene: int
    ref_ann: int
    aux_ann: int


class PairDataset(torch.utils.data.Dataset):
    """Every (scene, view) of ``scenes`` as a reference frame with a drawn aux view.

    Args:
        root: dataset root (GraspNet layout).
        scenes: training scene ids.
        config: the estimator config (its ``train`` section drives sampling and augmentation).
        with_aux: load and return the aux view (off for a single-view run without the
            self-supervised terms, which never looks at it).
        camera: ``realsense`` or ``kinect``.
    """

    def __init__(self, root: str, scenes: Sequence[int], config: EstimatorConfig, with_aux: bool = True,
                 camera: str = "realsense") -> None:
        self.root = root
        self.camera = camera
        self.config = config
        self.pair_cfg = pair_config(config)
        self.with_aux = with_aux
        self.epoch = 0
        self._reader: GraspNetReader | None = None
        reader = self.reader
        self.frames = [(s, a) for s in scenes for a in reader.ann_ids(s)]
        if not self.frames:
            raise ValueError(f"{root}: the training scenes {list(scenes)[:5]}... have no frames")

    @property
    def reader(self) -> GraspNetReader:
        # one reader (and label cache) per process: created lazily so that workers build their own
        if self._reader is None:
            cache = self.config.train.label_cache_objects
            self._reader = GraspNetReader(self.root, self.camera, label_cache_size=cache)
        return self._reader

    def __getstate__(self) -> dict:
        state = dict(self.__dict__)
        state["_reader"] = None
        return state

    def set_epoch(self, epoch: int) -> None:
        self.epoch = epoch

    def __len__(self) -> int:
        return len(self.frames)

    def __getitem__(self, index: int) -> TrainItem:
        train = self.config.train
        rng = np.random.default_rng([train.seed, self.epoch, index])
        scene, ann = self.frames[index]
        if self.with_aux:
            pair = make_pair(self.reader, scene, ann, self.pair_cfg, rng)
            ref, aux, T = pair.ref, pair.aux, pair.T_ref_aux
            matches, non_matches, angles = pair.matches, pair.non_matches, pair.non_match_angle_rad
        else:
            ref = self.reader.frame_sample(scene, ann, self.pair_cfg.sample, rng)
            aux, T = None, np.eye(4)
            matches = non_matches = np.zeros((0, 2), dtype=np.int64)
            angles = np.zeros(0, dtype=np.float32)
        A = np.eye(4)
        A[:3, :3] = augmentation(rng, train.mirror, train.rotation_deg)
        grasps = tuple(GraspTargets(points=g.points, scores=g.scores, widths=g.widths, pose=A @ g.pose,
                                    collision=g.collision) for g in ref.grasps)
        return TrainItem(
            ref=(ref.points @ A[:3, :3].T).astype(np.float32),
            aux=None if aux is None else (aux.points @ A[:3, :3].T).astype(np.float32),
            T_ref_aux=A @ T @ np.linalg.inv(A),
            ref_objectness=ref.objectness, aux_objectness=None if aux is None else aux.objectness,
            ref_graspness=ref.graspness, aux_graspness=None if aux is None else aux.graspness,
            grasps=grasps, matches=matches, non_matches=non_matches, non_match_angle_rad=angles,
            scene=scene, ref_ann=ann, aux_ann=-1 if aux is None else aux.ann,
        )


@dataclass
class PairBatch:
    """A batch of B pairs as tensors (the network's inputs and the loss's labels).

    Attributes:
        ref: (B, N, 3); aux: (B, N', 3) or None; T_ref_aux: (B, 4, 4).
        objectness, graspness: (B, Np) labels of the points the network scores (ref; with
            ``pre_fusion`` ref then aux).
        grasps: per pair, its objects' grasp labels.
        pairs: matches / non-matches with batch indices, or None without aux.
        frames: (scene, ref_ann, aux_ann) per pair.
    """

    ref: torch.Tensor
    aux: torch.Tensor | None
    T_ref_aux: torch.Tensor
    objectness: torch.Tensor
    graspness: torch.Tensor
    grasps: list[tuple[GraspTargets, ...]]
    pairs: ViewPairs | None
    frames: list[tuple[int, int, int]]

    def to(self, device: torch.device) -> PairBatch:
        move = {k: getattr(self, k) for k in ("ref", "aux", "T_ref_aux", "objectness", "graspness")}
        moved = {k: None if v is None else v.to(device, non_blocking=True) for k, v in move.items()}
        pairs = None if self.pairs is None else ViewPairs(self.pairs.matches.to(device),
                                                          self.pairs.non_matches.to(device),
                                                          self.pairs.non_match_angle_rad.to(device))
        return PairBatch(**moved, grasps=self.grasps, pairs=pairs, frames=self.frames)


def _with_batch(rows: Sequence[NDArray[np.int64]]) -> torch.Tensor:
    return torch.as_tensor(np.concatenate([np.column_stack([np.full(len(r), b), r]) for b, r in enumerate(rows)])
                           .astype(np.int64).reshape(-1, 3))


def collate_pairs(items: Sequence[TrainItem], pre_fusion: bool = False) -> PairBatch:
    """Stack items into a :class:`PairBatch`.

    Every cloud of a batch must have the same point count (the samplers draw exactly
    ``num_points``, with replacement from smaller clouds), so the batch is a plain stack.
    """
    sizes = {len(it.ref) for it in items} | {len(it.aux) for it in items if it.aux is not None}
    if len(sizes) != 1:
        raise ValueError(f"clouds of one batch must have one point count, got {sorted(sizes)}")
    has_aux = items[0].aux is not None
    ref = torch.as_tensor(np.stack([it.ref for it in items]))
    aux = torch.as_tensor(np.stack([it.aux for it in items])) if has_aux else None
    if pre_fusion and has_aux:
        objectness = np.stack([np.concatenate([it.ref_objectness, it.aux_objectness]) for it in items])
        graspness = np.stack([np.concatenate([it.ref_graspness, it.aux_graspness]) for it in items])
    else:
        objectness = np.stack([it.ref_objectness for it in items])
        graspness = np.stack([it.ref_graspness for it in items])
    pairs = None
    if has_aux:
        pairs = ViewPairs(matches=_with_batch([it.matches for it in items]),
                          non_matches=_with_batch([it.non_matches for it in items]),
                          non_match_angle_rad=torch.as_tensor(np.concatenate([it.non_match_angle_rad for it in items])
                                                              .astype(np.float32)))
    return PairBatch(
        ref=ref, aux=aux, T_ref_aux=torch.as_tensor(np.stack([it.T_ref_aux for it in items]), dtype=torch.float32),
        objectness=torch.as_tensor(objectness.astype(np.int64)), graspness=torch.as_tensor(graspness),
        grasps=[it.grasps for it in items], pairs=pairs, frames=[(it.scene, it.ref_ann, it.aux_ann) for it in items],
    )
