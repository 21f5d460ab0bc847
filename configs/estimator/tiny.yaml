# Smoke-test size (unit tests, quick checks): the paper's modules at toy widths.  Not for training.
model:
  fusion: post
  backbone:
    feature_dim: 32
    width_multiplier: 0.25
    voxel_size_m: 0.005
  seeds:
    num_seeds: 32
    graspness_threshold: 0.1
  grid:
    num_views: 300
    num_angles: 12
    num_depths: 4
    depth_step_m: 0.01
    max_width_m: 0.1
    head_dim: 32
  cylinder:
    radius_m: 0.05
    hmin_m: -0.02
    hmax_m: 0.04
  crop:
    num_samples: 16
    mlp_dims: [32, 32]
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
    token_dim: 16
    num_heads: 2
    num_rounds: 2
    ffn_ratio: 2.0
    pos_hidden_dim: 16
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
  num_points: 512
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
