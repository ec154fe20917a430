"""Does matmul precision change closed-loop outcomes? (TF32 on GPUs; see jvs/__init__.py)

    python experiments/gpu_precision_check.py
"""

from __future__ import annotations

import jax
import numpy as np

from jvs import config as cfgmod
from jvs import loop, sampling


def run(precision: str, kind: str) -> float:
    with jax.default_matmul_precision(precision):
        cfg = cfgmod.from_dict(dict(plant=dict(kind=kind), stop=dict(max_steps=500)))
        scene = cfgmod.build_scene(cfg)
        plant = cfgmod.build_plant(cfg, scene)
        dist = sampling.TrialDistribution(focal_scale_x=(0.5, 2.0), r_tilde_deg=(0.0, 60.0), t_tilde_mm=(0.0, 50.0))
        trials, _ = sampling.sample(dist, scene, 256, seed=0, gains=cfgmod.build_gains(cfg))
        out = jax.jit(lambda t: loop.run_batch(plant, scene, t, cfgmod.build_loop_config(cfg)).outcome)(trials)
        return float(np.mean(np.asarray(out) == 0))


if __name__ == "__main__":
    print(f"JAX {jax.__version__} on {jax.devices()[0].device_kind}; default precision setting: "
          f"{jax.config.jax_default_matmul_precision}")
    for kind in ("kinematic", "mjx_arm"):
        for precision in ("default", "highest"):
            print(f"{kind:10s} matmul precision {precision:8s}: converged {run(precision, kind):.3f} of 256")
