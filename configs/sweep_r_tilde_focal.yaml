# Robustness map: extrinsic rotation angle × focal-length scale error, noise-free, oracle-free
# (the paper's vanishing-point estimator), kinematic plant.
#   jvs sweep configs/sweep_r_tilde_focal.yaml
sweep:
  seed: 0
  chunk_size: 1024
  distribution:
    start_rot_deg: [2.0, 10.0]
    start_trans_mm: [10.0, 50.0]
  grid:
    x: {name: r_tilde_deg, low: 0.0, high: 150.0, n: 16}
    y: {name: focal_scale, low: 0.25, high: 4.0, n: 12}
    per_cell: 16
loop:
  horizon: {max_steps: 300}
  rollout: {kind: refill}   # a slot whose trial has stopped takes the next trial (no gradients)
output:
  dir: runs/sweep_r_tilde_focal
