# A CPU-trainable variant of the paper's network (2 cores, a few thousand frames in about an
# hour): 4096 points, half-width backbone with 128-d features, 256 seeds, 64-d tokens.
# Same modules and switches as paper.yaml; only sizes differ.
model:
  fusion: post
  backbone:
    feature_dim: 128
    width_multiplier: 0.5
    voxel_size_m: 0.005
  seeds:
    num_seeds: 256
    graspness_threshold: 0.1
  grid:
    num_views: 300
    num_angles: 12
    num_depths: 4
    depth_step_m: 0.01
    max_width_m: 0.1
    head_dim: 128
  cylinder:
    radius_m: 0.05
    hmin_m: -0.02
    hmax_m: 0.04
  crop:
    num_samples: 16
    mlp_dims: [128, 128]
  cross_view:
    aux_view: true
    simali: true
    cylreg: true
    altatt: true
    num_neighbors: 8
    selection: random
    lambda_feat: 1.0
    overlap_max_distance_m: 0.015
    overlap_mutual: true
    token_dim: 64
    num_heads: 4
    num_rounds: 1
    ffn_ratio: 2.0
    pos_hidden_dim: 32
loss:
  objectness_weight: 1.0
  graspness_weight: 10.0
  view_weight: 100.0
  score_weight: 15.0
  width_weight: 10.0
  self_weight: 0.2
  spacon: true
  dirdis: true
  regression: smooth_l1
  view_mu_threshold: 0.6
inference:
  num_points: 4096
  workspace: null
  seed: 0
  width_scale: 1.2
  grasp_height_m: 0.02
  min_score: null
  collision:
    enabled: true
    voxel_size_m: 0.01
    approach_dist_m: 0.05
    collision_thresh: 0.01
    finger_width_m: 0.01
    finger_length_m: 0.06
  table:  # drop grasps whose fingers reach below the table plane fitted to the reference cloud
    enabled: true
    distance_m: 0.004
    ransac_iterations: 200
    clearance_m: 0.0
  nms:
    enabled: true
    translation_thresh_m: 0.03
    rotation_thresh_deg: 30.0
  top_k: 50
train:
  batch_size: 1              # more updates per CPU-second; the backbone batch norm still sees 2 x 4096 points
  epochs: 10                 # the shipped run stops earlier, on its time budget (see checkpoints/*.md)
  lr: 0.001
  lr_schedule: exp           # GSNet: lr x 0.95^epoch
  lr_decay: 0.95
  weight_decay: 0.0
  grad_clip_norm: 10.0
  bn_momentum_init: 0.5
  bn_momentum_decay: 0.5
  bn_momentum_step_epochs: 2
  bn_momentum_min: 0.001
  aux_view: uniform          # the paper: any other view of the scene, drawn anew every epoch
  aux_angle_deg: [0.0, 180.0]
  mirror: true
  rotation_deg: 30.0
  grasp_points_per_object: null
  max_non_matches: 2048
  label_cache_objects: 128
  num_workers: 0
  log_every_steps: 10
  checkpoint_every_steps: 100
  val_split: test_seen
  val_frames: 8
  amp: none
  seed: 0
