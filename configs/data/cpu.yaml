# Enough to train the shipped CPU model (configs/estimator/cpu_small.yaml): 64 scenes x 24 views
# at 640x360 (GraspNet's RealSense intrinsics halved), Poisson(4)+1 objects per scene (VGN/GIGA's
# training count), packed, meshes of <= 2000 triangles.  Labels: 64 grasp points per object, all
# 300 views x 12 angles x 4 depths.
# Splits: train 0-47 and test_seen 48-55 draw from the seen objects, test_novel 56-63 from the
# held-out novel ones (configs/world/objects.yaml).
name: cpu
seed: 1
num_scenes: 64
scene:
  layout: packed
  num_objects: null
  poisson_lambda: 4.0
views:
  count: 24
  elevation_deg: [30.0, 75.0]
  distance_m: [0.45, 0.6]
camera:
  scale: 0.5
labels:
  grasp_points: 64
  view_stride: 1
  model_points: 20000
splits:
  train: [0, 47]
  test_seen: [48, 55]
  test_novel: [56, 63]
  test: [48, 63]
novel_splits: [test_novel]
mesh_faces: 2000
collision_point_spacing_m: 0.005
