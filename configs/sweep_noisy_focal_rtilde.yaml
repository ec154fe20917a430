# Noisy robustness map: A_est's focal length (scale of the true one) × the mount rotation R̃, at
# σ = 0.5 px pixel noise, with the hand-over recipe (`handover` of jvs.loop.recipes: the paper's law far
# from the goal, image-based servoing on the goal image near it; docs/robustness.md, "Precise and
# fast"), kinematic plant. The per-cell share within 0.3° and 3 mm comes from the run folder:
#   jvs sweep configs/sweep_noisy_focal_rtilde.yaml
#   python experiments/precision.py map runs/sweep_noisy_focal_rtilde --png docs/figures/noisy_focal_rtilde.png
sweep:
  seed: 0
  chunk_size: 1024
  workers: auto   # on a CPU, one process per core for a large map (jvs.batch.execution.Workers; the results of one process)
  distribution:
    noise_px: 0.5
    start_rot_deg: [2.0, 10.0]
    start_trans_mm: [10.0, 50.0]
  grid:
    x: {name: focal_scale, low: 0.25, high: 4.0, n: 6}
    y: {name: r_tilde_deg, low: 0.0, high: 75.0, n: 6}
    per_cell: 24
loop:
  preset: handover
  rollout: {kind: refill}   # a slot whose trial has stopped takes the next trial (no gradients)
output:
  dir: runs/sweep_noisy_focal_rtilde
