# Fine-tuning data for the app's viewpoints: the app's reference camera looks straight down from
# 0.6 m, outside the cpu preset's 30-75 deg elevations, and its aux views sit ~0.4 m away at
# ~45 deg.  48 scenes x 16 views at elevations 55-89.5 deg (equal-area spiral: half the views
# steeper than 65 deg, a fifth steeper than 75), 0.4-0.65 m away; otherwise the cpu preset (same
# objects, labels and image), so a cpu dataset's models/ and grasp_label/ can be copied in first.
# Splits: train 0-39 and test_seen 40-43 from the seen objects, test_novel 44-47 from the novel ones.
name: topdown
seed: 2
num_scenes: 48
scene:
  layout: packed
  num_objects: null
  poisson_lambda: 4.0
views:
  count: 16
  elevation_deg: [55.0, 89.5]
  distance_m: [0.4, 0.65]
camera:
  scale: 0.5
labels:
  grasp_points: 128
  view_stride: 1
  model_points: 20000
splits:
  train: [0, 39]
  test_seen: [40, 43]
  test_novel: [44, 47]
  test: [40, 47]
novel_splits: [test_novel]
mesh_faces: 2000
collision_point_spacing_m: 0.005
