# One trial of the paper's controller on the ideal kinematic plant, exact calibration.
#   jvs run configs/run_default.yaml
trial:
  start_rotvec_deg: [5.0, -10.0, 8.0]   # tool displacement from the goal (rotation vector, degrees)
  start_trans_m: [0.03, -0.02, 0.05]
  noise_px: 0.1
loop:
  estimator: vanishing
  samples_per_edge: 32
  stop_d_px: 15.0          # the paper's rule: stop when d(T) < d_px ...
  stop_theta_deg: 180.0    # ... alone (180 disables the extra rotation condition)
  max_steps: 400
output:
  dir: runs/run_default
