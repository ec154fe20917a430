# Gradient search for the calibration error that leaves the largest tool error after 2 s,
# inside Theorem 1's positive-definite set (oracle estimator: isolates the control law).
#   jvs worst-case configs/worst_case.yaml --starts 8 --iterations 30
trial:
  start_rotvec_deg: [5.0, -5.0, 3.0]
  start_trans_m: [0.02, -0.01, 0.03]
loop:
  estimator: oracle
  max_steps: 50
output:
  dir: runs/worst_case
