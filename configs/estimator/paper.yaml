# The paper's network (Sec. 4.1): N = 15000 points, C = 512, 1024 seeds, 300 views, K = 8,
# 12 angles x 4 depths, post-fusion with every Table 2 component on.  GPU-sized.
model:
  fusion: post                 # post | pre | none (single-view GSNet)
  backbone:
    feature_dim: 512           # C
    width_multiplier: 1.0
    voxel_size_m: 0.005
  seeds:
    num_seeds: 1024            # N_s
    graspness_threshold: 0.1
  grid:
    num_views: 300             # N_A
    num_angles: 12             # N_r
    num_depths: 4              # N_d
    depth_step_m: 0.01
    max_width_m: 0.1
    head_dim: 256
  cylinder:
    radius_m: 0.05
    hmin_m: -0.02
    hmax_m: 0.04
  crop:                        # used by fusion none/pre only
    num_samples: 16
    mlp_dims: [256, 256]
  cross_view:                  # used by fusion post only
    aux_view: true
    simali: true
    cylreg: true
    altatt: true
    num_neighbors: 8           # K
    selection: random
    lambda_feat: 1.0
    overlap_max_distance_m: 0.015
    overlap_mutual: true
    token_dim: 128              # the paper does not fix it; 128 (not C = 512) keeps two-view inference
    num_heads: 4                #   within 2x the single-view network (benchmarks/RESULTS.md "estimator")
    num_rounds: 1               # L: one SA + CA round, as in the paper's Eq. 8 (two: post_L2 in "estimator")
    ffn_ratio: 2.0
    pos_hidden_dim: 128
loss:
  objectness_weight: 1.0
  graspness_weight: 10.0       # lambda_g
  view_weight: 100.0           # lambda_A
  score_weight: 15.0           # lambda_G
  width_weight: 10.0           # lambda_w
  self_weight: 0.2             # lambda_self
  spacon: true
  dirdis: true
  regression: smooth_l1
  view_mu_threshold: 0.6
inference:
  num_points: 15000            # N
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
