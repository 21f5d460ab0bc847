# The lab cell: a Dobot CR5 on the table it clears (estimator.cell.CellConfig).  Every plane, box
# and clearance of planning, safety, selection, segmentation, the mock world and calibration is
# derived from this file; the robot YAML points here (`cell:`).  Frames: base = the CR5 base;
# the table frame has the base axes and its origin on the table surface at the workspace centre.
table_origin_base_m: [0.45, 0.0, 0.0]
workspace_size_m: [0.3, 0.3]         # the area to clear (VGN/GIGA: 0.3 x 0.3)
workspace_height_m: 0.25             # above the table, still workspace (segmentation, crops)
tcp_clearance_m: 0.002               # safety layer: lowest TCP sample above the table
body_clearance_m: 0.005              # planning: links, camera, TCP and gripper box above the table
controller_period_s: 0.008           # CR5 servo period: plans are sampled and streamed at it
speed_factor_percent: 30             # global speed ratio sent on connect (capped by safety)
