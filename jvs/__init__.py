"""jvs: robust vision-based pose control (Taylor & Ostrowski), batched and differentiable in JAX.

Importing jvs changes no process-wide setting. Full-precision float32 matrix products, which the
eight-point and DLT Grams need (on GPUs JAX's default lets XLA use TF32, a 10-bit mantissa:
5.5 % of kinematic-plant trials converged against 99.6 % on an H100,
``experiments/gpu_precision_check.py``), are requested where jvs traces its entry points
(:func:`jvs.geometry.lie.full_precision` around :func:`jvs.loop.run_trial`).
"""

#: where the modules of the flat layout live now: ``from jvs import camera`` still works, with a
#: DeprecationWarning, for one release
MOVED = {
    "xla": "runtime",
    **{m: f"geometry.{m}" for m in ("lie", "linalg", "camera", "targets")},
    **{
        m: f"vision.{m}"
        for m in ("nullspace", "fundamental", "homography", "epipolar", "render", "tracking", "filtering")
    },
    **{m: f"control.{m}" for m in ("stability", "stopping", "dwell")},
    **{m: f"loop.{m}" for m in ("recipes", "handover")},
    **{m: f"batch.{m}" for m in ("metrics", "sampling", "store", "summary", "stats", "sweep")},
    **{m: "batch.execution" for m in ("distributed", "workers")},
    **{m: f"search.{m}" for m in ("worst_case", "sensitivity", "design", "optim")},
    **{m: f"app.{m}" for m in ("config", "factory", "plotting", "report", "calibfiles", "paper", "studies")},
    "certify": "app.studies.certify",
}


def __getattr__(name: str):
    if name in MOVED:
        import importlib
        import warnings

        warnings.warn(f"jvs.{name} moved to jvs.{MOVED[name]}", DeprecationWarning, stacklevel=2)
        return importlib.import_module(f"jvs.{MOVED[name]}")
    raise AttributeError(f"module 'jvs' has no attribute {name!r}")
