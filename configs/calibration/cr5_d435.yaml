# hand-eye-calibrate run --config configs/calibration/cr5_d435.yaml [--backend mock|real]
# Eye-in-hand calibration of the wrist D435 on the CR5 (calibration.cli.CalibrationConfig).
# Paths are relative to this file, except capture_root (relative to the working directory).
robot_config: ../robot/cr5.yaml
# The printed board: after printing, measure a square with a calliper and put the measured value here
# (scale marker_length_m by the same factor).
board:
  squares_x: 7
  squares_y: 5
  square_length_m: 0.030
  marker_length_m: 0.022
  dictionary: DICT_5X5_100
  legacy_pattern: false
# null: start from wherever the arm is (jog it so the camera sees the whole board from 0.3-0.6 m).
start_q_rad: null
poses:
  num_poses: 18           # candidates incl. the start view; those failing IK/limits/safety are skipped
  tilt_deg: 25.0          # orbit about the board centre, about a different in-image axis per pose
  min_tilt_fraction: 0.6   # tilts drawn in 15-25 deg
  roll_deg: 20.0          # about the optical axis, alternating sign
  shift_m: 0.03           # sideways and in distance
  max_joint_step_rad: 1.2 # IK solutions farther than this from the start joints are skipped (branch flips)
  seed: 0
detection:
  min_corners: 8
  max_reprojection_px: 1.0
  min_spread_squares: 0.5
output_file: hand_eye.yaml    # the robot config's hand_eye_file must name this file
capture_root: runs/calibration
settle_s: 0.5             # real robot: wait after each move, then drop discard_frames frames
discard_frames: 2
frame_timeout_s: 5.0
backend: mock
# backend real: robot, camera, workspace and safety limits of the lab app config (optional for mock).
app_config: ../app/cr5_d435.yaml
# backend mock: the app's mock world, an empty table with the board on it. Its camera renders from the
# true mount, the robot config's camera_mount moved by mount_error_m / mount_error_deg in a random
# direction (seeded): what the calibration has to find.
mock:
  world:
    seed: 0
    mount_error_m: 0.008
    mount_error_deg: 1.5
  board_center_table_m: [0.0, 0.0]   # table frame: origin at the app's workspace centre
  board_yaw_rad: 0.2
  print_margin_m: 0.01
