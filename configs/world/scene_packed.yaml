# Evaluation scenes, packed: 5 upright objects apart in the cell's workspace (VGN/GIGA protocol; the
# workspace size comes from configs/cell/cr5_table.yaml, 0.3 m x 0.3 m).
layout: packed
num_objects: 5
object_split: novel
workspace_center_m: [0.0, 0.0]
clearance_m: 0.005
