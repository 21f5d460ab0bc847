# GraspNet-1Billion's proportions: 190 scenes x 256 views at 1280x720 (RealSense intrinsics),
# 10 objects per scene, 512 grasp points per object, all 300 x 12 x 4 grasps.  Scene splits as
# GraspNet's (train 0-99, test_seen 100-129, test_similar 130-159, test_novel 160-189); our
# object split has no "similar" class, so test_similar draws from the seen objects like test_seen.
# Days of CPU time: meant for a many-core machine with --workers and --shard.
name: full
seed: 2
num_scenes: 190
scene:
  layout: packed
  num_objects: 10
views:
  count: 256
camera:
  scale: 1.0
labels:
  grasp_points: 512
  view_stride: 1
  model_points: 50000
splits:
  train: [0, 99]
  test_seen: [100, 129]
  test_similar: [130, 159]
  test_novel: [160, 189]
  test: [100, 189]
novel_splits: [test_novel]
