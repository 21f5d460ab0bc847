# The gripper model of the GraspNet-1Billion evaluation (graspnetAPI): height 0.02,
# finger width 0.01, finger bases at x = -depth_base = -0.02, palm 0.01 thick behind them.
name: GraspNet evaluation gripper
max_width_m: 0.1
height_m: 0.02
finger_width_m: 0.01
finger_length_m: null
depth_base_m: 0.02
palm_thickness_m: 0.01
approach_corridor_m: 0.0
flange_to_tcp_m: 0.2
