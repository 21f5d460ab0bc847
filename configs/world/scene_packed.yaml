# Evaluation scenes, packed: 5 upright objects apart in a 0.3 m x 0.3 m workspace (VGN/GIGA protocol).
layout: packed
num_objects: 5
object_split: novel
workspace_size_m: [0.3, 0.3]
workspace_center_m: [0.0, 0.0]
clearance_m: 0.005
