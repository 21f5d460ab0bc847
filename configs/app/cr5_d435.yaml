# The lab robot: Dobot CR5 (controller V4) + DH AG-95 on the tool RS-485 + wrist RealSense D435.
# Moving the arm needs `clutter-removal --config configs/app/cr5_d435.yaml --confirm-real-robot`.
robot_config: ../robot/cr5.yaml
backend: real
robot:
  type: dobot
  settings:
    host: 192.168.5.1
    protocol: v4
    execution: servoj
camera:
  type: realsense
  config_file: ../camera/d435.yaml
gripper:
  type: ag95
  settings:
    slave_id: 1
estimator:
  type: model_free
observation:
  ref_height_m: 0.6
safety:
  speed_factor_cap_percent: 50
stop:
  max_attempts: 20
  max_consecutive_failures: 2
drop_q_rad: [-1.2, 0.1, -1.8, -1.0, 1.5708, 0.0]
