# One trial of the paper's set 1 (A_est off ×5 in focal length) at σ = 0.5 px pixel noise, with
# jvs's noise-robust loop (`jvs reproduce --modern`, jvs.paper.MODERN_LOOP): H∞ constrained by F,
# a goal image averaged over 1024 frames, the noise-aware stop starting look-and-move with looks
# of 32 → 128 → 512 frames. docs/robustness.md, "Looks that grow".
#   jvs run configs/run_noisy_modern.yaml
trial:
  a_est: [[100, 0, 220], [0, 100, 340], [0, 0, 1]]
  start_rotvec_deg: [4.0, -6.0, 3.0]
  start_trans_m: [0.02, -0.015, 0.03]
  noise_px: 0.5
loop:
  estimator: vanishing_f
  samples_per_edge: 8
  stop_d_px: 1.0
  stop_theta_deg: 0.1
  stop_noise_factor: 1.4
  floor_samples: 16
  stop_hold: 3
  goal_frames: 1024
  dwell_frames: 32
  dwell_levels: 3
  dwell_growth: 4
  dwell_move_steps: 30
  dwell_rotation_steps: 4
  max_steps: 10000
output:
  dir: runs/run_noisy_modern
