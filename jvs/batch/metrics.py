"""Per-trial metrics of a sweep: the loop's :class:`jvs.loop.Result` scalars and Theorem 1's numbers.

:data:`METRICS` is derived from :class:`jvs.loop.Result` (every field but the trajectory) plus
:data:`THEORY`, so a field added to ``Result`` appears in every sweep's output by itself.
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp

from jvs import loop
from jvs.control import laws as control
from jvs.control import stability
from jvs.loop import Loop, Scene, Trial
from jvs.plants.base import Plant

#: Theorem 1's numbers per trial, beside the loop's.
THEORY = ("margin", "gamma_bound")
#: Names of the per-trial metrics, in output order.
METRICS = tuple(f.name for f in dataclasses.fields(loop.Result) if f.name != "trajectory") + THEORY
#: A rise of L (eq 12) slower than this (1/s) counts as float32 round-off, not as an increase:
#: PD trials reach ~2e-5 /s at dt = 0.04 s from rounding alone (x64 runs of the same trials: ≤ 0).
LYAP_RISE_PER_S = 1e-4


def trial_metrics(plant: Plant, scene: Scene, trial: Trial, cfg: Loop) -> dict[str, jax.Array]:
    """Run one trial and return its scalar metrics (single example; vmap it).

    Args:
      plant: a :class:`jvs.plants.base.Plant`.
      scene: the shared scene.
      trial: one trial (no batch axis).
      cfg: loop settings.

    Returns:
      name -> () value for every name of :data:`METRICS`. ``margin`` is λmin(sym(R̃Ã)) (Theorem 1
      holds when > 0); ``gamma_bound`` the corrected eq 14 bound with the trial's gains and the
      target corners in the goal camera frame (inf when T̃ = 0, 0 when margin ≤ 0, NaN for a law
      without such a bound, e.g. IBVS).
    """
    return result_metrics(scene, trial, cfg, loop.run_trial(plant, scene, trial, cfg))


def result_metrics(scene: Scene, trial: Trial, cfg: Loop, r: loop.Result) -> dict[str, jax.Array]:
    """:func:`trial_metrics` of a trial already run (``r`` its :class:`jvs.loop.Result`)."""
    cal = trial.calibration
    a_true = scene.camera.a
    points_goal = scene.goal_camera.inverse().apply(scene.target.corners)
    bound = control.LAWS[cfg.law].gamma_bound
    out = {f.name: getattr(r, f.name) for f in dataclasses.fields(r) if f.name != "trajectory"}
    out["margin"] = stability.theorem1_margin(a_true, cal.a_est, cal.r_tilde)
    out["gamma_bound"] = (
        jnp.asarray(jnp.nan, a_true.dtype)
        if bound is None
        else bound(trial.gains, a_true, cal.a_est, cal.r_tilde, cal.t_tilde, points_goal)
    )
    return out


def queue_metrics(
    plant: Plant, scene: Scene, trials: Trial, cfg: Loop, slots: int, n, scene_per_trial: bool = False
) -> dict[str, jax.Array]:
    """:func:`trial_metrics` of a batch (Q,) run as a queue (:func:`jvs.loop.run_queue`, ``cfg.rollout``
    a :class:`jvs.loop.Refill`); only the first ``n`` trials run; with ``scene_per_trial`` the
    scene has the leading axis Q too. Returns name -> (Q,)."""
    r = loop.run_queue(plant, scene, trials, cfg, slots=slots, n=n, scene_per_trial=scene_per_trial)
    axes = (0 if scene_per_trial else None, 0, None, 0)
    return jax.vmap(result_metrics, in_axes=axes)(scene, trials, cfg, r)
