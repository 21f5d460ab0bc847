# DH-Robotics AG-95 on the CR5 flange.  Box model from the datasheet (95 mm stroke,
# finger pads ~ 20 mm wide and 45 mm long); the TCP sits between the fingertips.
name: DH AG-95
max_width_m: 0.095
min_width_m: 0.0
height_m: 0.02
finger_width_m: 0.012
finger_length_m: 0.045
palm_thickness_m: 0.03
approach_corridor_m: 0.05
# TCP frame: z = approach, y = closing direction (x = -finger height).
tcp_in_grasp_m: [0.0, 0.0, 0.0]
tcp_rpy_in_grasp_rad: [0.0, 1.5707963267948966, 0.0]
# Flange -> TCP along the approach: ~200 mm at zero opening (AG-95 length table).
flange_to_tcp_m: 0.2
