"""Gradient search for the worst calibration error, through the whole closed loop.

The calibration error is a point ``z`` of a box (:class:`Bounds`): log focal-length scales, skew
and principal-point offset of A_est relative to A (eq 8), and the extrinsic error (R̃ as a
rotation vector, T̃; eq 11). The objective is the loop's tool error after a fixed horizon,
``rot_err_deg + trans_err_mm`` by default, which :func:`search` *maximises* with optax from
many starts at once (``vmap`` over starts). ``z`` is kept in the box by a smooth map
``z = centre + half · tanh(u)``, so the optimiser is unconstrained in ``u``.

Theorem 1 predicts convergence inside the positive-definite set (``λmin(sym(R̃Ã)) > 0``); with
``pd_only=True`` a penalty keeps the search there, so that what it finds is the slowest or least
precise convergence the theorem allows in the horizon — or a counter-example to it.

Gradients: the stop rule is disabled (thresholds 0) so the horizon is fixed and the objective is
smooth; outcomes other than timeout (feature loss) end a trial early and flatten its gradient.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable

import jax
import jax.numpy as jnp
import numpy as np
import optax

from jvs import camera as cam
from jvs import lie, loop, stability
from jvs.plants.base import Plant

#: Names of the 10 coordinates of ``z``.
PARAMS = (
    "log_fx_scale",  # A_est fx = A fx · exp(·)
    "log_fy_scale",
    "skew_px",
    "pp_dx_px",
    "pp_dy_px",
    "r_tilde_x",  # R̃ rotation vector (rad)
    "r_tilde_y",
    "r_tilde_z",
    "t_tilde_x_m",  # T̃ (m)
    "t_tilde_y_m",
)


@dataclasses.dataclass(frozen=True)
class Bounds:
    """Half-widths of the search box around exact calibration (``z = 0``), per coordinate.

    ``t_tilde_z`` is not searched (T̃ along the optical axis mostly shifts the goal pose); the
    default box allows focal errors of ×/÷ 2, 50 px of principal point, 10 px skew, 80° of
    mount rotation and 10 cm of mount offset.
    """

    log_focal: float = float(np.log(2.0))
    skew_px: float = 10.0
    pp_px: float = 50.0
    r_tilde_rad: float = float(np.deg2rad(80.0))
    t_tilde_m: float = 0.1

    def __post_init__(self):
        for f in dataclasses.fields(self):
            v = getattr(self, f.name)
            if not (isinstance(v, (int, float)) and np.isfinite(v) and v >= 0):
                raise ValueError(f"Bounds.{f.name} must be a finite number ≥ 0, got {v!r}")

    def half_widths(self, dtype=jnp.float32) -> jax.Array:
        b = self
        return jnp.array(
            [b.log_focal, b.log_focal, b.skew_px, b.pp_px, b.pp_px] + [b.r_tilde_rad] * 3 + [b.t_tilde_m] * 2,
            dtype,
        )


def calibration_of(z: jax.Array, a_true: jax.Array) -> cam.Calibration:
    """The calibration of a search point.

    Args:
      z: (10,) coordinates named by :data:`PARAMS`.
      a_true: (3, 3) true intrinsics.
    """
    fx = a_true[0, 0] * jnp.exp(z[0])
    fy = a_true[1, 1] * jnp.exp(z[1])
    row0 = jnp.stack([fx, a_true[0, 1] + z[2], a_true[0, 2] + z[3]])
    row1 = jnp.stack([jnp.zeros_like(fx), fy, a_true[1, 2] + z[4]])
    a_est = jnp.stack([row0, row1, a_true[2]])
    t_tilde = jnp.stack([z[8], z[9], jnp.zeros_like(z[8])])
    return cam.Calibration(a_est=a_est, r_tilde=lie.so3_exp(z[5:8]), t_tilde=t_tilde)


def objective(
    z, plant: Plant, scene: loop.Scene, base: loop.Trial, cfg: loop.LoopConfig, rot_weight=1.0, trans_weight=1.0
):
    """Tool error after the horizon for calibration ``z`` (degrees·rot_weight + mm·trans_weight)."""
    trial = dataclasses.replace(base, calibration=calibration_of(z, scene.camera.a))
    res = loop.run_trial(plant, scene, trial, cfg)
    return rot_weight * res.rot_err_deg + trans_weight * res.trans_err_mm, res


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class SearchResult:
    """Attributes:
    z: (S, 10) best point of each start.
    value: (S,) objective there.
    margin: (S,) Theorem 1 margin there.
    outcome: (S,) loop outcome there.
    history: (iterations, S) objective per iteration.
    """

    z: jax.Array
    value: jax.Array
    margin: jax.Array
    outcome: jax.Array
    history: jax.Array


def search(
    plant: Plant,
    scene: loop.Scene,
    base: loop.Trial,
    cfg: loop.LoopConfig,
    n_starts: int = 8,
    iterations: int = 30,
    learning_rate: float = 0.1,
    bounds: Bounds = Bounds(),
    pd_only: bool = True,
    seed: int = 0,
    on_iteration: Callable[[int, jax.Array], None] | None = None,
) -> SearchResult:
    """Maximise the tool error over calibration errors by Adam from ``n_starts`` random starts.

    Args:
      plant, scene: as for :func:`jvs.loop.run_trial`.
      base: the trial whose calibration is searched (start pose, noise, key, gains kept).
      cfg: loop settings; its stop thresholds should be 0 (fixed horizon, smooth objective).
      n_starts: starts drawn uniformly in the box (``u ~ U(-1, 1)``), searched in parallel.
      iterations: Adam steps.
      learning_rate: Adam step size in ``u``.
      bounds: the search box.
      pd_only: penalise leaving the PD set of Theorem 1 (margin below 0.05).
      seed: seed of the starts.
      on_iteration: called as ``on_iteration(i, values)`` after Adam step i with the (S,)
        objective values (e.g. to print progress).

    Returns:
      :class:`SearchResult` (best iterate of each start).
    """
    if n_starts < 1 or iterations < 1 or not learning_rate > 0:
        raise ValueError(
            f"n_starts and iterations must be ≥ 1 and learning_rate > 0, got "
            f"{n_starts!r}, {iterations!r}, {learning_rate!r}"
        )
    if cfg.early_exit:
        raise ValueError("cfg.early_exit must be False: the search differentiates the rollout")
    dtype = scene.camera.a.dtype
    half = bounds.half_widths(dtype)
    a_true = scene.camera.a

    def to_z(u):
        return half * jnp.tanh(u)

    def loss(u):
        z = to_z(u)
        value, res = objective(z, plant, scene, base, cfg)
        cal = calibration_of(z, a_true)
        margin = stability.theorem1_margin(a_true, cal.a_est, cal.r_tilde)
        penalty = jnp.where(pd_only, 1e3 * jnp.maximum(0.05 - margin, 0.0) ** 2, 0.0)
        return -value + penalty, (value, margin, res.outcome)

    opt = optax.adam(learning_rate)
    grad_fn = jax.vmap(jax.value_and_grad(loss, has_aux=True))

    @jax.jit
    def step(u, state):
        (_, aux), g = grad_fn(u)
        g = jnp.where(jnp.isfinite(g), g, 0.0)
        with jax.numpy_dtype_promotion("standard"):  # optax mixes Python floats and int32 counts
            updates, state = opt.update(g, state, u)
        return optax.apply_updates(u, updates), state, aux

    u = jax.random.uniform(jax.random.PRNGKey(seed), (n_starts, len(PARAMS)), dtype, -1.0, 1.0) * 0.5
    state = opt.init(u)
    best_u, best_v = u, jnp.full((n_starts,), -jnp.inf, dtype)
    best_m = jnp.zeros((n_starts,), dtype)
    best_o = jnp.zeros((n_starts,), jnp.int32)
    history = []
    for it in range(iterations):
        new_u, state, (value, margin, outcome) = step(u, state)
        ok = ((margin > 0) | (not pd_only)) & (value > best_v)  # pd_only: keep iterates inside the PD set
        best_u = jnp.where(ok[:, None], u, best_u)
        best_v = jnp.where(ok, value, best_v)
        best_m = jnp.where(ok, margin, best_m)
        best_o = jnp.where(ok, outcome, best_o)
        history.append(value)
        if on_iteration is not None:
            on_iteration(it, value)
        u = new_u
    return SearchResult(to_z(best_u), best_v, best_m, best_o, jnp.stack(history))
