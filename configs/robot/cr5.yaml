# Dobot CR5 + DH AG-95 + wrist RealSense D435 (robot_app.kinematics.RobotConfig).
# Paths are relative to this file.
urdf: cr5.urdf
gripper: ../gripper/ag95.yaml
# Conservative planning limits, well below the ~180 deg/s the controller allows.
max_velocity_rad_s: [1.5, 1.5, 1.5, 1.5, 1.5, 1.5]
max_acceleration_rad_s2: [4.0, 4.0, 4.0, 4.0, 4.0, 4.0]
max_jerk_rad_s3: [40.0, 40.0, 40.0, 40.0, 40.0, 40.0]
# The URDF allows +-2pi on most joints; keep the planner to one turn either way of zero.
min_position_rad: [-3.14, -3.14, -2.792, -3.14, -3.14, -6.28]
max_position_rad: [3.14, 3.14, 2.792, 3.14, 3.14, 6.28]
# Nominal D435 mount: 7 cm off the flange axis, 3 cm in front of the flange, optical axis along flange z.
camera_mount:
  translation_m: [0.0, -0.07, 0.03]
  rpy_rad: [0.0, 0.0, 0.0]
# Written by hand-eye-calibrate; overrides camera_mount when the file exists.
hand_eye_file: ../calibration/hand_eye.yaml
# Camera ~0.5 m above the table looking down at the workspace centre (x 0.45 m).
home_q_rad: [0.38, 0.265, -1.622, -0.214, 1.571, 0.38]
# The table, workspace, clearances, controller period and speed factor: stated once, here.
cell: ../cell/cr5_table.yaml
