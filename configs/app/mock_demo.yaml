# `make demo`: clear 5 objects from a simulated table with the cross-view network fine-tuned on
# top-down views and the model-free sampler together (`--estimator model_free` runs the sampler alone),
# their candidates ordered by the learned grasp ranker.
# The mock camera has RealSense-like depth noise (a depth scale 1 % off per frame among it) and a
# camera mount that is 2 mm / 0.5 deg off the configured one, as a real hand-eye calibration would
# be; every capture is levelled on the table and its depth scale corrected (observation.table_refine,
# on by default).
robot_config: ../robot/cr5.yaml
backend: mock
estimator:
  type: hybrid
  checkpoint: ../../checkpoints/cpu_small_topdown.pt
  seed: 0
mock:
  seed: 3
  scene:
    layout: packed
    num_objects: 5
    object_split: novel
  mount_error_m: 0.002
  mount_error_deg: 0.5
  friction_mu: 0.5   # the simulated pads' true friction
selection:
  ranker: ../../checkpoints/grasp_ranker.pt   # tries the candidates most probable to hold first
  min_probability: 0.45   # and not those it rates below this (README "The grasp ranker")
  min_probability_after_failure: 0.9   # nor, while the last attempt failed, those below this
  failed_grasp_repeat_m: 0.01   # a grasp within 1 cm and 20 deg of one that failed is not tried again
  failed_grasp_repeat_deg: 20.0
observation:
  ref_height_m: 0.6
stop:
  max_attempts: 12
  max_consecutive_failures: 2
  max_cycles_without_grasp: 2   # look again once: every frame's depth noise differs
drop_q_rad: [-1.2, 0.1, -1.8, -1.0, 1.5708, 0.0]
run_root: runs
