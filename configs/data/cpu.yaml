# Enough to train the shipped CPU model (configs/estimator/cpu_small.yaml): 96 scenes x 32 views
# at 640x360 (GraspNet's RealSense intrinsics halved), Poisson(4)+1 objects per scene (VGN/GIGA's
# training count), packed, meshes of <= 2000 triangles.  Labels: 128 grasp points per object, all
# 300 views x 12 angles x 4 depths.
# Splits: train 0-71 and test_seen 72-83 draw from the seen objects, test_novel 84-95 from the
# held-out novel ones (configs/world/objects.yaml).
name: cpu
seed: 1
num_scenes: 96
scene:
  layout: packed
  num_objects: null
  poisson_lambda: 4.0
views:
  count: 32
  elevation_deg: [30.0, 75.0]
  distance_m: [0.45, 0.6]
camera:
  scale: 0.5
labels:
  grasp_points: 128
  view_stride: 1
  model_points: 20000
splits:
  train: [0, 71]
  test_seen: [72, 83]
  test_novel: [84, 95]
  test: [72, 95]
novel_splits: [test_novel]
mesh_faces: 2000
collision_point_spacing_m: 0.005
