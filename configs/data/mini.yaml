# Tests and smoke runs: 2 scenes x 4 views at 320x180, 3 objects each, coarse labels
# (24 grasp points per object, every 10th of the 300 views; the other views are stored as
# invalid, score -1).  Generates in seconds.
name: mini
seed: 0
num_scenes: 2
scene:
  layout: packed
  num_objects: 3
views:
  count: 4
  elevation_deg: [40.0, 70.0]
  distance_m: [0.45, 0.55]
camera:
  scale: 0.25
labels:
  grasp_points: 24
  view_stride: 10
  model_points: 5000
splits:
  train: [0, 0]
  test_novel: [1, 1]
novel_splits: [test_novel]
mesh_faces: 2000
