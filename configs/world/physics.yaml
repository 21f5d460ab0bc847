# The MuJoCo physics world (sim.physics.PhysicsConfig; units in the key names).
timestep_s: 0.002
solver_iterations: 50
# Elliptic cones and impratio 10: a held box slips ~1 mm instead of 24-28 mm with MuJoCo's defaults
# (shared/reference/simulation.md 4.3; tests/sim/test_physics.py measures < 2 mm).
cone: elliptic
impratio: 10.0
density_kg_m3: 600.0
friction_range: [0.6, 1.0]
# Per finger.  The AG-95 grips with 45-160 N in total; 20 N per finger is VGN's Panda-hand effort.
finger_force_n: 20.0
finger_kp_n_m: 2000.0
finger_damping_n_s_m: 20.0
hand_mass_kg: 0.8
finger_mass_kg: 0.05
weld_timeconst_s: 0.02
contact_timeconst_s: 0.005
decomposition:
  cache_dir: ~/.cache/crossgrasp/coacd
  convex_volume_ratio: 0.95
  threshold: 0.08
  max_parts: 12
  max_input_faces: 2000
  resolution: 1000
  mcts_iterations: 60
  preprocess_resolution: 30
  max_hull_vertices: 64
# VGN's grasp sequence (vgn simulation.py::execute_grasp).
grasp:
  pregrasp_offset_m: 0.05
  approach_speed_m_s: 0.1
  close_duration_s: 0.5
  lift_m: 0.1
  lift_speed_m_s: 0.1
  side_grasp_angle_rad: 1.0471975511965976
  min_opening_fraction: 0.1
