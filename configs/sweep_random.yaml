# Monte Carlo over random intrinsic and extrinsic errors (no grid).
#   jvs sweep configs/sweep_random.yaml sweep.n_trials=10000
sweep:
  n_trials: 2000
  seed: 1
  distribution:
    focal_scale_x: [0.5, 2.0]
    focal_scale_y: [0.5, 2.0]
    skew_px: [-20.0, 20.0]
    pp_offset_px: [0.0, 100.0]
    r_tilde_deg: [0.0, 120.0]
    t_tilde_mm: [0.0, 100.0]
loop:
  horizon: {max_steps: 300}
  rollout: {kind: refill}   # a slot whose trial has stopped takes the next trial (no gradients)
output:
  dir: runs/sweep_random
