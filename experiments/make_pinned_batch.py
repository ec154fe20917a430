"""Make tests/data/pinned_64.npz with the pre-refactor code (session 3, before issue 11).

It uses the API of commit 6b3a94e (check that out to rerun it: ``git worktree add /tmp/before
6b3a94e && cd /tmp/before && python experiments/make_pinned_batch.py``); tests/test_pinned.py
holds today's code to its output.
"""

import jax

jax.config.update("jax_enable_x64", True)
import jax.numpy as jnp
import numpy as np

from jvs import loop, sampling
from jvs.plants import arm
from jvs.plants.kinematic import KinematicPlant

scene = loop.default_scene(dtype=jnp.float64)
dist = sampling.TrialDistribution(
    focal_scale_x=(0.7, 1.4),
    skew_px=(-5, 5),
    pp_offset_px=(0, 40),
    ext_rot_deg=(0, 30),
    ext_trans_mm=(0, 20),
    start_rot_deg=(2, 15),
    start_trans_mm=(10, 60),
    noise_px=(0.0, 0.2),
)
trials, params = sampling.sample(dist, scene, 64, seed=7)
out = {}
c = trials.calibration
out.update(
    {
        "in/a_est": np.asarray(c.a_est),
        "in/r_tilde": np.asarray(c.r_tilde),
        "in/t_tilde": np.asarray(c.t_tilde),
        "in/start_rot": np.asarray(trials.start.rot),
        "in/start_trans": np.asarray(trials.start.trans),
        "in/noise_px": np.asarray(trials.noise_px),
        "in/key": np.asarray(trials.key),
    }
)
plants = dict(kinematic=KinematicPlant(), arm=arm.make_kinematic_arm(scene.goal_camera, dtype=jnp.float64))
for pname, plant in plants.items():
    for est in ("vanishing", "essential", "oracle"):
        cfg = loop.LoopConfig(estimator=est, max_steps=120, oracle_noise=0.01)
        r = jax.jit(loop.run_batch, static_argnums=3)(plant, scene, trials, cfg)
        for k in ("outcome", "steps", "rot_err_deg", "trans_err_mm", "d_final", "lyap_rate_max"):
            out[f"{pname}/{est}/{k}"] = np.asarray(getattr(r, k))
        print(pname, est, np.bincount(np.asarray(r.outcome), minlength=8), float(np.median(r.rot_err_deg)))
np.savez("/work/main/tests/data/pinned_64.npz", **out)
