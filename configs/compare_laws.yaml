# The same calibration errors for several laws:
#   jvs compare configs/compare_laws.yaml --laws taylor_ostrowski,ibvs,pbvs,vs_2_5d
# Each law runs with its default gains and its own stop rule; the paper's law with the paper's
# vanishing-point estimator, PBVS and 2.5-D with loop.estimator (essential: the calibrated
# pipeline's E), IBVS with none (`--estimators LAW=ESTIMATOR` changes one; the report names each).
loop:
  estimator: essential
  horizon: {max_steps: 400}
  rollout: {kind: refill}
sweep:
  n_trials: 512
  block_size: 256
  distribution:
    focal_scale_x: [0.5, 2.0]
    pp_offset_px: [0, 100]
    r_tilde_deg: [0, 45]
output:
  dir: runs/compare_laws
