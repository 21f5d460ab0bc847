"""Typed configuration of the cross-view grasp estimator (model, losses, inference, training).

The tree is loaded strictly from YAML (``configs/estimator/*.yaml``) with
:func:`load_estimator_config`; every field has the paper's value as default where the paper
gives one (Sec. 4.1: N = 15000, C = 512, 1024 seeds, 300 views, K = 8, 12 x 4, loss weights
10/100/10/15, lambda_self 0.2).  This module imports no torch.

Modes (``model.fusion``) and the ablation switches of the paper's Table 2:

* ``post`` (the paper): both views are encoded separately; cross-view cylinder grouping,
  similarity alignment (``simali``), cylindrical registration (``cylreg``) and alternating
  attention (``altatt``) fuse the aux view into each seed; ``aux_view: false`` keeps only the
  reference group (and so no overlap tokens either).
* ``pre``: the aux cloud, moved into the reference frame, is appended to the reference cloud
  before the single-view (GSNet) network.
* ``none``: the single-view GSNet network (CloudCrop + SWADNet); GSNet weights import into it.

``simali``/``cylreg``/``altatt``/``aux_view`` only matter for ``post``; ``loss.spacon`` and
``loss.dirdis`` (the self-supervised terms) apply in every mode whenever an aux view is fed.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal

from estimator.cell import Box
from estimator.config import check, load_config

__all__ = [
    "BackboneConfig",
    "CollisionConfig",
    "CropConfig",
    "CrossViewConfig",
    "CylinderConfig",
    "EstimatorConfig",
    "GraspGridConfig",
    "InferenceConfig",
    "LossConfig",
    "ModelConfig",
    "NmsConfig",
    "SeedConfig",
    "TrainConfig",
    "load_estimator_config",
]

Fusion = Literal["post", "pre", "none"]
NeighborSelection = Literal["random", "nearest", "index_order"]


@dataclass(frozen=True)
class BackboneConfig:
    """ResUNet14 (MinkUNet14D) point encoder.

    Attributes:
        feature_dim: per-point feature size C (GSNet: 512).
        width_multiplier: scales every internal channel count (CPU configs use 0.25-0.5).
        voxel_size_m: voxel edge used to quantise the points [m].
    """

    feature_dim: int = 512
    width_multiplier: float = 1.0
    voxel_size_m: float = 0.005

    def __post_init__(self) -> None:
        check(self.feature_dim > 0, "feature_dim", f"must be > 0, got {self.feature_dim}")
        check(0 < self.width_multiplier <= 4, "width_multiplier", f"must be in (0, 4], got {self.width_multiplier}")
        check(0 < self.voxel_size_m < 0.1, "voxel_size_m", f"must be in (0, 0.1) m, got {self.voxel_size_m}")


@dataclass(frozen=True)
class SeedConfig:
    """Graspable-point selection and farthest point sampling of the grasp seeds.

    Attributes:
        num_seeds: seeds per scene M (GSNet M_POINT 1024).
        graspness_threshold: a point is graspable when argmax objectness == 1 and its
            predicted graspness exceeds this (GSNet 0.1).
    """

    num_seeds: int = 1024
    graspness_threshold: float = 0.1

    def __post_init__(self) -> None:
        check(self.num_seeds > 0, "num_seeds", f"must be > 0, got {self.num_seeds}")


@dataclass(frozen=True)
class GraspGridConfig:
    """The discrete grasp parameters predicted per seed (GSNet layout).

    Attributes:
        num_views: approach templates (GraspNet Fibonacci views; approach = -view).
        num_angles: in-plane angles k * pi / num_angles.
        num_depths: depths (d + 1) * depth_step_m.
        depth_step_m: depth increment [m].
        max_width_m: widest grasp [m]; wider labels count as "no grasp", predictions are clamped.
        head_dim: hidden width of the grasp (SWAD) head.
    """

    num_views: int = 300
    num_angles: int = 12
    num_depths: int = 4
    depth_step_m: float = 0.01
    max_width_m: float = 0.1
    head_dim: int = 256

    def __post_init__(self) -> None:
        for name in ("num_views", "num_angles", "num_depths", "head_dim"):
            value = getattr(self, name)
            check(value > 0, name, f"must be > 0, got {value}")
        check(0 < self.depth_step_m < 0.1, "depth_step_m", f"must be in (0, 0.1) m, got {self.depth_step_m}")
        check(0 < self.max_width_m <= 0.3, "max_width_m", f"must be in (0, 0.3] m, got {self.max_width_m}")


@dataclass(frozen=True)
class CylinderConfig:
    """The grasp cylinder around a seed, in the gripper frame (x approach, y closing, z height).

    A point q (gripper frame, relative to the seed) is inside when hmin_m < q_x < hmax_m and
    q_y^2 + q_z^2 < radius_m^2 (GSNet CylinderQuery).
    """

    radius_m: float = 0.05
    hmin_m: float = -0.02
    hmax_m: float = 0.04

    def __post_init__(self) -> None:
        check(0 < self.radius_m < 0.5, "radius_m", f"must be in (0, 0.5) m, got {self.radius_m}")
        check(self.hmin_m < 0 < self.hmax_m, "hmax_m",
              f"need hmin_m < 0 < hmax_m (the seed must lie inside), got {self.hmin_m}, {self.hmax_m}")


@dataclass(frozen=True)
class CropConfig:
    """GSNet CloudCrop (single-view modes): cylinder grouping among the seeds, shared MLP, max-pool.

    Attributes:
        num_samples: neighbours per seed, first hits in seed order (GSNet nsample 16).
        mlp_dims: SharedMLP output widths after the 3 + C input (GSNet [256, 256]); the last
            one is the grasp head's input.
    """

    num_samples: int = 16
    mlp_dims: tuple[int, ...] = (256, 256)

    def __post_init__(self) -> None:
        check(self.num_samples > 0, "num_samples", f"must be > 0, got {self.num_samples}")
        check(len(self.mlp_dims) > 0 and all(d > 0 for d in self.mlp_dims), "mlp_dims",
              f"must be a non-empty list of positive widths, got {list(self.mlp_dims)}")


@dataclass(frozen=True)
class CrossViewConfig:
    """Cross-view-aligned cylinder integration (``fusion: post``).

    Attributes:
        aux_view: use the auxiliary view's group (off: reference group only).
        simali: similarity-based alignment -> K overlap tokens (needs ``aux_view``; without it
            there is nothing to align and the switch has no effect).
        cylreg: embed (theta, r, d) cylindrical coordinates; off: the Cartesian gripper-frame xyz.
        altatt: alternating local self-attention / seed cross-attention; off: max-pooling of
            the grouped tokens into the seed.
        num_neighbors: K points per view and seed, drawn from the points inside the cylinder:
            a uniform random subset (``selection: random``, the default; GSNet's "first K hits
            in random cloud order", seeded, so the tokens cover the whole cylinder), the K
            nearest to the seed (``nearest``, an ablation: on a 4096-point pair they lie a
            median 0.5 cm from the seed, about 1 % of the cylinder) or the first K in cloud
            order (``index_order``, GSNet's CloudCrop).  Slots left empty when fewer points are
            inside are masked.
        selection: see ``num_neighbors``.
        lambda_feat: weight of the feature cosine in the alignment similarity; the distance
            term uses gripper-frame coordinates divided by the cylinder radius.
        overlap_max_distance_m: an overlap token is kept only when its two points lie within
            this distance [m]; farther pairs are not an overlap and are masked.
        overlap_mutual: keep only mutual best matches (i's best aux match has i as its best
            reference match).
        token_dim: attention width D (features are projected C -> D).
        num_heads: attention heads (must divide token_dim).
        num_rounds: L rounds of (self-attention, cross-attention); the paper's Eq. 8 shows one.
        ffn_ratio: feed-forward hidden width / token_dim.
        pos_hidden_dim: hidden width of the positional-embedding MLP.
    """

    aux_view: bool = True
    simali: bool = True
    cylreg: bool = True
    altatt: bool = True
    num_neighbors: int = 8
    selection: NeighborSelection = "random"
    lambda_feat: float = 1.0
    overlap_max_distance_m: float = 0.015
    overlap_mutual: bool = True
    token_dim: int = 256
    num_heads: int = 4
    num_rounds: int = 1
    ffn_ratio: float = 2.0
    pos_hidden_dim: int = 64

    def __post_init__(self) -> None:
        check(self.num_neighbors > 0, "num_neighbors", f"must be > 0, got {self.num_neighbors}")
        check(self.lambda_feat >= 0, "lambda_feat", f"must be >= 0, got {self.lambda_feat}")
        check(self.overlap_max_distance_m > 0, "overlap_max_distance_m",
              f"must be > 0, got {self.overlap_max_distance_m}")
        check(self.token_dim > 0, "token_dim", f"must be > 0, got {self.token_dim}")
        check(self.num_heads > 0 and self.token_dim % self.num_heads == 0, "num_heads",
              f"must be > 0 and divide token_dim {self.token_dim}, got {self.num_heads}")
        check(self.num_rounds > 0, "num_rounds", f"must be > 0, got {self.num_rounds}")
        check(self.ffn_ratio > 0, "ffn_ratio", f"must be > 0, got {self.ffn_ratio}")
        check(self.pos_hidden_dim > 0, "pos_hidden_dim", f"must be > 0, got {self.pos_hidden_dim}")


@dataclass(frozen=True)
class ModelConfig:
    """The network: backbone, seeds, approach views, grouping and the grasp head."""

    fusion: Fusion = "post"
    backbone: BackboneConfig = field(default_factory=BackboneConfig)
    seeds: SeedConfig = field(default_factory=SeedConfig)
    grid: GraspGridConfig = field(default_factory=GraspGridConfig)
    cylinder: CylinderConfig = field(default_factory=CylinderConfig)
    crop: CropConfig = field(default_factory=CropConfig)
    cross_view: CrossViewConfig = field(default_factory=CrossViewConfig)

    @property
    def uses_aux_in_network(self) -> bool:
        """Whether the grasp predictions depend on the aux view (pre, or post with aux_view)."""
        return self.fusion == "pre" or (self.fusion == "post" and self.cross_view.aux_view)


@dataclass(frozen=True)
class LossConfig:
    """Supervised (GSNet) and self-supervised (paper Eq. 9-11) loss terms.

    Attributes:
        objectness_weight: cross-entropy on all points.
        graspness_weight: lambda_g, regression on object points only.
        view_weight: lambda_A, view-graspness regression (all seeds x views).
        score_weight: lambda_G, grasp-score regression (all seeds x angles x depths).
        width_weight: lambda_w, width x 10 regression where the score label > 0.
        self_weight: lambda_self on (L_con + L_dis).
        spacon: spatial-consistency term L_con on matches.
        dirdis: direction-discriminative term L_dis on non-matches, margin 1 - cos(theta).
        regression: ``smooth_l1`` (GSNet's code) or ``l2`` (the paper's text).
        view_mu_threshold: a grasp counts for view graspness when 0 < mu <= this (GSNet 0.6).
        score_zero_mu: grasps needing at least this friction get score label 0, like no grasp, and
            the label falls log-linearly from the batch's smallest mu to it; None = GSNet's label
            (zero at the batch's largest mu).  For a gripper whose pads hold mu 0.5, 0.6 (the next
            value of the 0.1-step label grid) makes the score rank what the pads can hold.
    """

    objectness_weight: float = 1.0
    graspness_weight: float = 10.0
    view_weight: float = 100.0
    score_weight: float = 15.0
    width_weight: float = 10.0
    self_weight: float = 0.2
    spacon: bool = True
    dirdis: bool = True
    regression: Literal["smooth_l1", "l2"] = "smooth_l1"
    view_mu_threshold: float = 0.6
    score_zero_mu: float | None = None

    def __post_init__(self) -> None:
        for name in ("objectness_weight", "graspness_weight", "view_weight", "score_weight", "width_weight",
                     "self_weight"):
            value = getattr(self, name)
            check(value >= 0, name, f"must be >= 0, got {value}")
        check(self.view_mu_threshold > 0, "view_mu_threshold", f"must be > 0, got {self.view_mu_threshold}")
        check(self.score_zero_mu is None or self.score_zero_mu > 0, "score_zero_mu",
              f"must be > 0 or null, got {self.score_zero_mu}")


@dataclass(frozen=True)
class CollisionConfig:
    """Model-free collision filtering of predicted grasps against the scene points of both views,
    as graspnet-baseline's ModelFreeCollisionDetector (finger/palm/approach-corridor boxes).

    Attributes:
        enabled: run the filter.
        voxel_size_m: the scene cloud is voxel-downsampled to this [m] (the iou unit).
        approach_dist_m: length of the corridor swept behind the palm [m] (at least 0.01).
        collision_thresh: a grasp collides when (points in the gripper boxes) / (box volume in
            voxels) exceeds this.
        finger_width_m: finger thickness along the closing axis; also the palm thickness [m].
        finger_length_m: finger length along the approach axis [m].
    """

    enabled: bool = True
    voxel_size_m: float = 0.01
    approach_dist_m: float = 0.05
    collision_thresh: float = 0.01
    finger_width_m: float = 0.01
    finger_length_m: float = 0.06

    def __post_init__(self) -> None:
        check(0 < self.voxel_size_m < 0.1, "voxel_size_m", f"must be in (0, 0.1) m, got {self.voxel_size_m}")
        check(self.approach_dist_m >= 0, "approach_dist_m", f"must be >= 0, got {self.approach_dist_m}")
        check(self.collision_thresh >= 0, "collision_thresh", f"must be >= 0, got {self.collision_thresh}")
        check(self.finger_width_m > 0, "finger_width_m", f"must be > 0, got {self.finger_width_m}")
        check(self.finger_length_m > 0, "finger_length_m", f"must be > 0, got {self.finger_length_m}")


@dataclass(frozen=True)
class NmsConfig:
    """graspnetAPI grasp NMS: suppress when closer than translation AND rotation thresholds."""

    enabled: bool = True
    translation_thresh_m: float = 0.03
    rotation_thresh_deg: float = 30.0

    def __post_init__(self) -> None:
        check(self.translation_thresh_m >= 0, "translation_thresh_m", f"must be >= 0, got {self.translation_thresh_m}")
        check(0 <= self.rotation_thresh_deg <= 180, "rotation_thresh_deg",
              f"must be in [0, 180], got {self.rotation_thresh_deg}")


@dataclass(frozen=True)
class TableFilterConfig:
    """Drop grasps whose fingers would go into the table (the collision filter's 1 cm voxels and
    density threshold let a fingertip a few cm into a table pass).

    Attributes:
        enabled: fit the table plane to the reference cloud (seeded RANSAC) and filter.
        distance_m: RANSAC inlier distance [m].
        ransac_iterations: plane hypotheses tried.
        clearance_m: the lowest finger corner (``collision``'s gripper model) stays at least this
            high above the plane [m]; negative allows that much penetration.
    """

    enabled: bool = True
    distance_m: float = 0.004
    ransac_iterations: int = 200
    clearance_m: float = 0.0

    def __post_init__(self) -> None:
        check(self.distance_m > 0, "distance_m", f"must be > 0, got {self.distance_m}")
        check(self.ransac_iterations >= 1, "ransac_iterations", f"must be >= 1, got {self.ransac_iterations}")
        check(abs(self.clearance_m) <= 0.05, "clearance_m", f"must be within +-0.05 m, got {self.clearance_m}")


@dataclass(frozen=True)
class InferenceConfig:
    """Pre- and post-processing around the network in :class:`estimator.inference.GraspEstimator`.

    Attributes:
        num_points: points sampled per view N (with replacement only when fewer).
        workspace: crop box in the reference camera frame (aux points are tested after
            moving them into it); null keeps every finite point.
        seed: sampling seed; the same input and seed give the same grasps.
        width_scale: decoded width = width_scale * predicted (width x 10) / 10 (GSNet 1.2).
        grasp_height_m: height written into the grasps [m].
        min_score: drop grasps scoring below this; null keeps all.
        collision: model-free collision filter.
        table: the table-plane filter (on by default; a checkpoint written without it gets it).
        nms: grasp NMS.
        top_k: keep at most this many grasps (best first); null keeps all.
    """

    num_points: int = 15000
    workspace: Box | None = None
    seed: int = 0
    width_scale: float = 1.2
    grasp_height_m: float = 0.02
    min_score: float | None = None
    collision: CollisionConfig = field(default_factory=CollisionConfig)
    table: TableFilterConfig = field(default_factory=TableFilterConfig)
    nms: NmsConfig = field(default_factory=NmsConfig)
    top_k: int | None = 50

    def __post_init__(self) -> None:
        check(self.num_points > 0, "num_points", f"must be > 0, got {self.num_points}")
        check(self.width_scale > 0, "width_scale", f"must be > 0, got {self.width_scale}")
        check(self.grasp_height_m > 0, "grasp_height_m", f"must be > 0, got {self.grasp_height_m}")
        check(self.top_k is None or self.top_k > 0, "top_k", f"must be > 0 or null, got {self.top_k}")


@dataclass(frozen=True)
class TrainConfig:
    """How ``grasp-train`` trains (GSNet's recipe by default); clouds have ``inference.num_points``.

    Attributes:
        batch_size: cross-view pairs per step and process.
        epochs: passes over the training frames (each frame is a reference view once).
        lr: Adam learning rate at step 0.
        lr_schedule: ``exp``: lr x lr_decay^epoch (GSNet: 0.95); ``cosine``: cosine from lr to
            0 over all steps.
        lr_decay: per-epoch factor of ``exp``.
        weight_decay: Adam weight decay.
        grad_clip_norm: clip the global gradient norm to this; null: no clipping.
        bn_momentum_init: batch-norm momentum at epoch 0 (graspnet-baseline: 0.5) ...
        bn_momentum_decay: ... times this every ``bn_momentum_step_epochs`` (0.5 every 2) ...
        bn_momentum_step_epochs: see above.
        bn_momentum_min: ... but not below this (0.001).
        aux_view: ``uniform``: the aux view is drawn uniformly among the scene's other views
            anew every epoch (the paper); ``angular``: within ``aux_angle_deg`` of the reference.
        aux_angle_deg: [min, max] angle between the optical axes for ``angular`` [deg].
        mirror: GSNet augmentation: mirror both clouds about the camera y-z plane with p = 0.5.
        rotation_deg: GSNet augmentation: rotate both clouds about the camera x axis by a
            uniform angle in +- this [deg].
        grasp_points_per_object: grasp points kept per object and frame (null: GSNet's rule).
        graspness_norm: point graspness target: ``frame`` (GSNet: min-max over the frame) or
            ``object`` (each object's best point scaled to 1, so flat objects get seeds too).
        max_non_matches: non-match pairs per pair for the direction loss.
        label_cache_objects: objects whose grasp labels a data worker keeps in memory.
        num_workers: data-loading processes per training process (0: in the training process).
        log_every_steps: metrics.jsonl / progress-bar period.
        checkpoint_every_steps: ``last.pt`` (full training state) period.
        val_split: held-out split predicted and scored after every epoch.
        val_frames: frames of ``val_split`` evaluated (spread evenly over its scenes and views).
        amp: CUDA autocast dtype (``none`` on CPU).
        seed: seeds initialisation, sampling, augmentation and the aux-view draw.
    """

    batch_size: int = 2
    epochs: int = 10
    lr: float = 1e-3
    lr_schedule: Literal["exp", "cosine"] = "exp"
    lr_decay: float = 0.95
    weight_decay: float = 0.0
    grad_clip_norm: float | None = 10.0
    bn_momentum_init: float = 0.5
    bn_momentum_decay: float = 0.5
    bn_momentum_step_epochs: int = 2
    bn_momentum_min: float = 0.001
    aux_view: Literal["uniform", "angular"] = "uniform"
    aux_angle_deg: tuple[float, float] = (0.0, 180.0)
    mirror: bool = True
    rotation_deg: float = 30.0
    grasp_points_per_object: int | None = None
    graspness_norm: Literal["frame", "object"] = "frame"
    max_non_matches: int = 2048
    label_cache_objects: int = 128
    num_workers: int = 0
    log_every_steps: int = 10
    checkpoint_every_steps: int = 200
    val_split: str = "test_seen"
    val_frames: int = 8
    amp: Literal["none", "bf16", "fp16"] = "none"
    seed: int = 0

    def __post_init__(self) -> None:
        for name in ("batch_size", "epochs", "log_every_steps", "checkpoint_every_steps", "label_cache_objects"):
            check(getattr(self, name) > 0, name, f"must be > 0, got {getattr(self, name)}")
        check(self.lr > 0, "lr", f"must be > 0, got {self.lr}")
        check(0 < self.lr_decay <= 1, "lr_decay", f"must be in (0, 1], got {self.lr_decay}")
        check(self.weight_decay >= 0, "weight_decay", f"must be >= 0, got {self.weight_decay}")
        check(self.grad_clip_norm is None or self.grad_clip_norm > 0, "grad_clip_norm",
              f"must be > 0 or null, got {self.grad_clip_norm}")
        check(0 < self.bn_momentum_min <= self.bn_momentum_init <= 1, "bn_momentum_init",
              f"need 0 < bn_momentum_min <= bn_momentum_init <= 1, got {self.bn_momentum_min}, "
              f"{self.bn_momentum_init}")
        check(0 < self.bn_momentum_decay <= 1, "bn_momentum_decay", f"must be in (0, 1], got {self.bn_momentum_decay}")
        check(self.bn_momentum_step_epochs > 0, "bn_momentum_step_epochs", "must be > 0")
        lo, hi = self.aux_angle_deg
        check(0 <= lo <= hi <= 180, "aux_angle_deg", f"need 0 <= min <= max <= 180, got {list(self.aux_angle_deg)}")
        check(0 <= self.rotation_deg <= 180, "rotation_deg", f"must be in [0, 180], got {self.rotation_deg}")
        check(self.grasp_points_per_object is None or self.grasp_points_per_object > 0, "grasp_points_per_object",
              f"must be > 0 or null, got {self.grasp_points_per_object}")
        check(self.max_non_matches >= 0, "max_non_matches", f"must be >= 0, got {self.max_non_matches}")
        check(self.num_workers >= 0, "num_workers", f"must be >= 0, got {self.num_workers}")
        check(self.val_frames >= 0, "val_frames", f"must be >= 0, got {self.val_frames}")
        check(self.seed >= 0, "seed", f"must be >= 0, got {self.seed}")

    def bn_momentum(self, epoch: int) -> float:
        """Batch-norm momentum of ``epoch`` (step decay with a floor)."""
        decayed = self.bn_momentum_init * self.bn_momentum_decay ** (epoch // self.bn_momentum_step_epochs)
        return max(decayed, self.bn_momentum_min)


@dataclass(frozen=True)
class EstimatorConfig:
    """Everything needed to build, train and run the estimator; checkpoints embed it."""

    model: ModelConfig = field(default_factory=ModelConfig)
    loss: LossConfig = field(default_factory=LossConfig)
    inference: InferenceConfig = field(default_factory=InferenceConfig)
    train: TrainConfig = field(default_factory=TrainConfig)


def load_estimator_config(path: str | Path) -> EstimatorConfig:
    """Load ``configs/estimator/*.yaml``; errors name the file and the dotted key."""
    return load_config(path, EstimatorConfig)
