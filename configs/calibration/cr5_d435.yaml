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
  min_tilt_fraction: 0.5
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
settle_s: 0.5
frame_timeout_s: 5.0
backend: mock
# backend real: robot, camera and safety limits of the lab app config.
app_config: ../app/cr5_d435.yaml
# backend mock: the board on the table under the home view; the true camera mount is the nominal one
# of the robot config moved by mount_error_* (what the calibration has to find).
mock:
  initial_q_rad: [0.38, 0.265, -1.622, -0.214, 1.571, 0.38]
  board_center_base_m: [0.45, 0.0, 0.0]
  board_yaw_rad: 0.2
  mount_error_translation_m: [0.004, -0.006, 0.003]
  mount_error_rpy_rad: [0.012, -0.008, 0.02]
  width: 640
  height: 480
  fx: 615.0
  fy: 615.0
  cx: 320.0
  cy: 240.0
  blur_sigma_px: 0.7
  noise_std: 2.0
  seed: 0
