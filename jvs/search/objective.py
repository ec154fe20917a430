"""The worst-case search's objective and its box: what a point ``z`` of calibration error is, what
it scores, and the forward evaluation every search shares.

A point ``z`` (10,) is a calibration error (:data:`PARAMS`: log focal-length scales, skew and
principal-point offset of A_est relative to A, eq 8; R̃ as a rotation vector and T̃, eq 11) in a
box (:class:`Bounds`); :func:`objective` rolls the closed loop out from it and scores it by one of
:data:`OBJECTIVES`; :func:`margin_of` is Theorem 1's margin λmin(sym(R̃Ã)) there. The gradient
search and random search of :mod:`jvs.search.worst_case` both evaluate points through
:func:`evaluate` (forward only) and draw them through :func:`draw_in_set`.
"""

from __future__ import annotations

import dataclasses
import functools
import math
from collections.abc import Callable
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
import optax

from jvs import loop
from jvs.batch import sampling
from jvs.control import stability, stopping
from jvs.geometry import camera as cam
from jvs.geometry import lie
from jvs.plants.base import Plant
from jvs.search import optim

#: Names of the 10 coordinates of ``z``, each an argument of :func:`jvs.batch.sampling.calibration` (the
#: one parameterisation of a calibration error): log focal scales, skew and principal-point offset
#: (px), R̃'s rotation vector (rad), T̃ across the optical axis (m).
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

#: the unit of each coordinate of :data:`PARAMS`
PARAM_UNITS = {
    "log_fx_scale": "ln(believed / true fx)",
    "log_fy_scale": "ln(believed / true fy)",
    "skew_px": "px",
    "pp_dx_px": "px",
    "pp_dy_px": "px",
    "r_tilde_x": "rad",
    "r_tilde_y": "rad",
    "r_tilde_z": "rad",
    "t_tilde_x_m": "m",
    "t_tilde_y_m": "m",
}


def readable(name: str, value: float) -> str:
    """A coordinate of :data:`PARAMS` in the unit a reader thinks in: a scale as ×, R̃ in degrees,
    T̃ in millimetres, pixels as they are."""
    unit = PARAM_UNITS[name]
    if unit.startswith("ln("):
        return f"×{math.exp(value):.4g}"
    if unit == "rad":
        return f"{math.degrees(value):.4g}°"
    if unit == "m":
        return f"{1e3 * value:.4g} mm"
    return f"{value:.4g} px"


#: Objectives (all *maximised*) and their units. ``w_r``, ``w_t``: :class:`SearchSettings`
#: ``rot_weight`` (per degree) and ``trans_weight`` (per millimetre).
OBJECTIVES = {
    "final_error": "w_r·° + w_t·mm of tool error after the horizon",
    "pose_integral": "∫ (w_r·° + w_t·mm) dt over the horizon (° s + mm s): a smooth surrogate of the time to converge",
    "lyapunov_growth": "max over steps of the relative growth rate (L_{k+1} − L_k)/(dt·L_k) of eq 12 (1/s)",
    "visibility": "−(smallest distance of a feature to the image border over the horizon) (px)",
}

CONSTRAINTS = ("project", "penalty", "none")

#: "ascent": normalised (tangent-projected) gradient steps with a per-start step length that grows
#: on success and halves on failure (:func:`jvs.search.optim.ascent`), and restarts of stalled starts;
#: "adam": optax Adam in normalised coordinates (its per-coordinate scaling undoes the tangent
#: projection: docs/worst_case.md).
OPTIMIZERS = ("ascent", "adam")

#: ``dtype`` of :class:`SearchSettings`: "auto" is :func:`default_dtype` of the horizon.
DTYPES = ("auto", "float32", "float64")

#: Horizon (control steps) from which float32 gradients are wrong enough that the search uses
#: float64 (:func:`default_dtype`); measured by ``experiments/worst_case_precision.py`` (oracle
#: estimator, kinematic plant, dt 0.04 s; docs/worst_case.md).
FLOAT64_FROM_STEPS = 100


def default_dtype(max_steps: int):
    """The search's dtype for a horizon: float64 from :data:`FLOAT64_FROM_STEPS` steps on."""
    return jnp.float64 if max_steps >= FLOAT64_FROM_STEPS else jnp.float32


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
            if isinstance(v, bool) or not (isinstance(v, (int, float)) and np.isfinite(v) and v >= 0):
                raise ValueError(f"{f.name} must be a finite number ≥ 0 (Bounds), got {v!r}")
        if self.r_tilde_rad >= np.pi:
            raise ValueError(f"r_tilde_rad must be < π (a rotation vector's angle), got {self.r_tilde_rad!r}")

    def half_widths(self, dtype=jnp.float32) -> jax.Array:
        """(10,) half-width of each coordinate of :data:`PARAMS`."""
        b = self
        return jnp.array(
            [b.log_focal, b.log_focal, b.skew_px, b.pp_px, b.pp_px] + [b.r_tilde_rad] * 3 + [b.t_tilde_m] * 2,
            dtype,
        )


@dataclasses.dataclass(frozen=True)
class SearchSettings:
    """Settings of the worst-case studies (:func:`search`, :func:`random_search`, :func:`replay`,
    :mod:`jvs.search.sensitivity`, :mod:`jvs.search.design`); the ``worst_case:`` section of a config *is* this
    class (same names, same defaults). Hashable: :func:`trace_key` is the compiled step's cache key.

    Attributes:
      objective: a key of :data:`OBJECTIVES`.
      rot_weight: weight of one degree of tool rotation error (final_error, pose_integral).
      trans_weight: weight of one millimetre of tool translation error.
      n_starts: starts searched in parallel.
      iterations: iterations (one candidate per start evaluated with its gradient in each).
      learning_rate: initial step length ("ascent") or Adam step size, in box-normalised
        coordinates (1 = the half-width).
      constraint: one of :data:`CONSTRAINTS` (Theorem 1's set; see the module docstring).
      optimizer: one of :data:`OPTIMIZERS`.
      margin_floor: the set searched is ``λmin(sym(R̃Ã)) ≥ margin_floor`` (> 0 keeps it open).
      within_gamma_bound: also require the loop's γ (``cfg.gamma``) below the corrected eq-14
        bound (:func:`gamma_bound_of`, with a 5 % margin): the set where the local theorem
        promises L̇ < 0 for the L the loop measures.
      penalty_weight: weight of the squared violation for ``constraint="penalty"``.
      start_scale: starts are uniform in ``start_scale`` times the box, in (0, 1].
      dtype: one of :data:`DTYPES`: the dtype of the scene the search runs on ("auto": float64
        from :data:`FLOAT64_FROM_STEPS` steps on, where float32 gradients are wrong;
        :meth:`dtype_for`).
      replay_factor: the worst point is rolled out again over this many times the horizon with the
        loop's stop rule (:func:`replay`: does it converge, and when?), ≥ 1.
      screen_draws: 0: uniform starts; N ≥ 1: the starts are the best of at least N forward-screened
        draws of random search, and the screen goes on beside the ascent
        (:class:`jvs.search.worst_case.Screen`'s ``draws``).
      screen_batch: draws per screened batch (0: ``n_starts``; the Screen's ``batch``). The screen
        of a config runs a fixed number of batches (its draws, then one beside each iteration),
        so the result does not depend on the machine's speed; the Screen's time-based options
        (``while_compiling``, ``ascent_share`` below 1) are the library's.
      screen_scales: with a screen, starts per screened point, learning rates
        ``learning_rate · 4^-r`` (the Screen's ``scales``), ≥ 1.
      proxy: steer the ascent by the pure-JAX arm's gradient where the plant is the MJX arm
        (:func:`jvs.app.studies.worst_case.proxy_plant`; values stay the MJX arm's).
      bounds: the box.
    """

    objective: str = "final_error"
    rot_weight: float = 1.0
    trans_weight: float = 1.0
    n_starts: int = 16
    iterations: int = 60
    learning_rate: float = 0.3
    constraint: str = "project"
    optimizer: str = "ascent"
    margin_floor: float = 1e-3
    within_gamma_bound: bool = False
    penalty_weight: float = 1e3
    start_scale: float = 0.5
    dtype: str = "auto"
    replay_factor: int = 10
    screen_draws: int = 0
    screen_batch: int = 0
    screen_scales: int = 1
    proxy: bool = False
    bounds: Bounds = Bounds()

    def __post_init__(self):
        def need(name, ok, rule):
            if not ok:
                raise ValueError(f"{name} must be {rule}, got {getattr(self, name)!r}")

        def pos_int(v):
            return isinstance(v, int) and not isinstance(v, bool) and v >= 1

        def num(v):
            return isinstance(v, (int, float)) and not isinstance(v, bool) and np.isfinite(v)

        need("objective", self.objective in OBJECTIVES, f"one of {list(OBJECTIVES)}")
        need("constraint", self.constraint in CONSTRAINTS, f"one of {list(CONSTRAINTS)}")
        need("optimizer", self.optimizer in OPTIMIZERS, f"one of {list(OPTIMIZERS)}")
        need("n_starts", pos_int(self.n_starts), "an integer ≥ 1")
        need("iterations", pos_int(self.iterations), "an integer ≥ 1")
        need("learning_rate", num(self.learning_rate) and self.learning_rate > 0, "a number > 0")
        need("rot_weight", num(self.rot_weight) and self.rot_weight >= 0, "a number ≥ 0")
        need("trans_weight", num(self.trans_weight) and self.trans_weight >= 0, "a number ≥ 0")
        need("margin_floor", num(self.margin_floor) and 0 <= self.margin_floor < 1, "a number in [0, 1)")
        need("penalty_weight", num(self.penalty_weight) and self.penalty_weight > 0, "a number > 0")
        need("start_scale", num(self.start_scale) and 0 < self.start_scale <= 1, "a number in (0, 1]")
        need("within_gamma_bound", isinstance(self.within_gamma_bound, bool), "true or false")
        need("dtype", self.dtype in DTYPES, f"one of {list(DTYPES)}")
        need("replay_factor", pos_int(self.replay_factor), "an integer ≥ 1")
        for name in ("screen_draws", "screen_batch"):
            v = getattr(self, name)
            need(name, isinstance(v, int) and not isinstance(v, bool) and v >= 0, "an integer ≥ 0")
        need("screen_scales", pos_int(self.screen_scales), "an integer ≥ 1")
        need("proxy", isinstance(self.proxy, bool), "true or false")
        if not isinstance(self.bounds, Bounds):
            raise ValueError(f"bounds must be a Bounds, got {type(self.bounds).__name__}")

    def dtype_for(self, max_steps: int):
        """The search's dtype for a horizon of ``max_steps``: ``dtype``, or by the horizon for "auto"."""
        return default_dtype(max_steps) if self.dtype == "auto" else getattr(jnp, self.dtype)


def calibration_of(z: jax.Array, a_true: jax.Array) -> cam.Calibration:
    """The calibration of a search point, by :func:`jvs.batch.sampling.calibration`.

    Args:
      z: (10,) coordinates named by :data:`PARAMS` (T̃ along the optical axis is 0).
      a_true: (3, 3) true intrinsics.
    """
    t_tilde = jnp.stack([z[8], z[9], jnp.zeros_like(z[8])])
    return sampling.calibration(a_true, jnp.exp(z[0:2]), z[2], z[3:5], z[5:8], t_tilde)


def margin_of(z: jax.Array, a_true: jax.Array) -> jax.Array:
    """Theorem 1's margin ``λmin(sym(R̃Ã))`` of a search point (no rollout). z: (10,)."""
    cal = calibration_of(z, a_true)
    return stability.theorem1_margin(a_true, cal.a_est, cal.r_tilde)


def _needs_trajectory(settings: SearchSettings) -> bool:
    return settings.objective != "final_error"


def objective(
    z,
    plant: Plant,
    scene: loop.Scene,
    base: loop.Trial,
    cfg: loop.Loop,
    settings: SearchSettings = SearchSettings(),
):
    """The search objective (larger = worse calibration) of calibration ``z`` (10,).

    Returns:
      ``(value, result)``: () the objective in the units of :data:`OBJECTIVES`, and the
      :class:`jvs.loop.Result` of the rollout (trajectory kept when the objective needs it).
    """
    if _needs_trajectory(settings) and not cfg.save.trajectory:
        cfg = cfg.with_trajectory()
    trial = dataclasses.replace(base, calibration=calibration_of(z, scene.camera.a))
    res = loop.run_trial(plant, scene, trial, cfg)
    w_r, w_t = settings.rot_weight, settings.trans_weight
    name = settings.objective
    if name == "final_error":
        return w_r * res.rot_err_deg + w_t * res.trans_err_mm, res
    traj = res.trajectory
    if name == "pose_integral":
        goal = lie.Pose(traj["goal_tool_rot"], traj["goal_tool_trans"])
        tools = lie.Pose(traj["tool_rot"], traj["tool_trans"])
        rot, trans = jax.vmap(lambda r, t: lie.pose_error(goal, lie.Pose(r, t)))(tools.rot, tools.trans)
        per_step = w_r * jnp.rad2deg(rot) + w_t * 1e3 * trans
        return cfg.dt * jnp.sum(per_step), res
    if name == "lyapunov_growth":
        lyap = traj["lyapunov"]
        both = traj["active"][:-1] & traj["active"][1:]
        tiny = jnp.finfo(lyap.dtype).tiny
        rel = (lyap[1:] - lyap[:-1]) / (cfg.dt * jnp.maximum(lyap[:-1], tiny))
        return jnp.max(jnp.where(both, rel, -jnp.inf)), res
    # visibility: the nearest approach of a measured feature to the image border
    w, h = scene.camera.width, scene.camera.height
    c = traj["corners"]
    border = jnp.minimum(jnp.minimum(c[..., 0], w - c[..., 0]), jnp.minimum(c[..., 1], h - c[..., 1]))
    per_step = jnp.min(border, axis=-1)
    return -jnp.min(jnp.where(traj["active"], per_step, jnp.inf)), res


# --------------------------------------------------------------------------- the compiled step


class _Aux(NamedTuple):
    value: jax.Array
    margin: jax.Array
    outcome: jax.Array
    nonfinite: jax.Array
    feasible: jax.Array
    restarted: jax.Array  # (S,) bool: the start stalled and its next candidate is a fresh draw


_TRACES = {"step": 0, "eval": 0}


def compile_count() -> dict:
    """How many times the search step and the batched evaluation were traced (compiled) so far."""
    return dict(_TRACES)


def _constraints(settings: SearchSettings, scene: loop.Scene, gains, gamma: float) -> list[tuple[Callable, float]]:
    """The searched set as functions ``c(x) ≥ 0`` of a normalised point x (10,), each with its
    "on the boundary" tolerance: Theorem 1's margin ``m − floor`` and, with
    ``within_gamma_bound``, ``log(γ bound / (1.05 γ))`` (eq 14, corrected, at the loop's γ)."""
    a_true = scene.camera.a
    half = settings.bounds.half_widths(a_true.dtype)
    floor = settings.margin_floor
    out = [(lambda x: margin_of(half * x, a_true) - floor, 0.5 * floor + 1e-6)]
    if settings.within_gamma_bound:
        tiny = jnp.finfo(a_true.dtype).tiny

        def log_bound(x):
            bound = gamma_bound_of(half * x, scene, gains)
            return jnp.log(jnp.maximum(bound, tiny)) - jnp.log(1.05 * gamma)

        out.append((log_bound, 0.02))
    return out


def _pull_back(x, constraints, iterations: int = 4):
    """Newton steps onto each violated ``c(x) ≥ 0`` in turn, then the box; x: (10,) normalised."""

    def body(_, x):
        for c, _tol in constraints:
            v, g = jax.value_and_grad(c)(x)
            gg = jnp.dot(g, g)
            ok = (v < 0) & (gg > 0) & jnp.isfinite(v) & jnp.all(jnp.isfinite(g))
            # 1.05 · the linearised gap (a little inside), only where violated
            step = jnp.where(ok, -1.05 * v / jnp.where(gg > 0, gg, 1.0), 0.0)
            x = jnp.clip(x + step * jnp.where(ok, g, 0.0), -1.0, 1.0)
        return x

    return jax.lax.fori_loop(0, iterations, body, x)


def trace_key(settings: SearchSettings) -> SearchSettings:
    """The settings with the fields that do not change a traced computation neutralised: the cache
    key of the compiled step and evaluation (a new learning rate, iteration count, start scale,
    dtype choice, replay factor or screen reuses them; the seed is an argument)."""
    return dataclasses.replace(
        settings,
        iterations=1,
        learning_rate=1.0,
        start_scale=1.0,
        dtype="auto",
        replay_factor=1,
        screen_draws=0,
        screen_batch=0,
        screen_scales=1,
        proxy=False,
    )


def _project(constraints, project: bool, iterations: int = 4):
    """The map back onto the searched set: the box, then (``project``) the Newton pull-back."""

    def f(x):
        x = jnp.clip(x, -1.0, 1.0)
        return _pull_back(x, constraints, iterations) if project else x

    return f


def optimizer(settings: SearchSettings, constraints, learning_rate) -> optax.GradientTransformationExtraArgs:
    """The optax optimiser of one start (vmap over starts), in box-normalised coordinates.

    ``optax.chain`` of :func:`jvs.search.optim.zero_nonfinite`, with ``constraint="project"``
    :func:`jvs.search.optim.tangent` (slide along the set's boundary), then :func:`jvs.search.optim.ascent` or
    ``optax.adam`` (``settings.optimizer``), then :func:`jvs.search.optim.projected` onto the box and
    (``"project"``) the set. It minimises: the search feeds it the negated score and its gradient
    (``value`` = −score, read by the ascent).

    Args:
      settings: the search settings.
      constraints: the searched set, ``(c, tol)`` pairs (:func:`_constraints`).
      learning_rate: () the step length (a traced scalar).
    """
    project = settings.constraint == "project"
    core = (
        optim.standard_promotion(optax.adam(learning_rate))
        if settings.optimizer == "adam"
        else optim.ascent(learning_rate)
    )
    parts = [optim.zero_nonfinite()] + ([optim.tangent(constraints)] if project else [])
    return optax.chain(*parts, core, optim.projected(_project(constraints, project)))


def check_search_loop(cfg: loop.Loop) -> None:
    """Raise ``ValueError`` unless ``cfg`` rolls out a fixed horizon with the stop rule off (what
    the gradient studies differentiate: :func:`search_loop_config` makes one)."""
    if not cfg.rollout.differentiable:
        raise ValueError("cfg.rollout must be Scan(): the search differentiates the rollout")
    if not isinstance(cfg.stop, stopping.NeverStop):
        raise ValueError(
            f"cfg.stop must be NeverStop() (fixed horizon, smooth objective), got {cfg.stop!r}: "
            "use search_loop_config(cfg)"
        )


def search_loop_config(cfg: loop.Loop) -> loop.Loop:
    """``cfg`` with the stop rule off and no early exit: what :func:`search` rolls out."""
    stop = cfg.stop if isinstance(cfg.stop, stopping.NeverStop) else stopping.NeverStop(measure=cfg.stop)
    return dataclasses.replace(cfg, stop=stop, rollout=loop.Scan())


@functools.partial(jax.jit, static_argnames=("cfg", "settings"))
def _forward(z, plant, scene, base, *, cfg, settings):
    """The objective and outcome of a batch of points, forward only (z: (B, 10) → 2 × (B,)): the
    search's screen and its candidates on the searched plant. :func:`evaluate`'s rollout, but a
    program of its own, so that the search and :func:`random_search` share no executable and each
    pays its own compilation."""
    _TRACES["eval"] += 1

    def one(z):
        value, res = objective(z, plant, scene, base, cfg, settings)
        return value, res.outcome

    return jax.vmap(one)(z)


# --------------------------------------------------------------------------- the random baseline


@functools.partial(jax.jit, static_argnames=("cfg", "settings"))
def evaluate(z, plant, scene, base, *, cfg, settings):
    """Objective, margin and outcome of a batch of points, forward only. z: (B, 10) → 3 × (B,)."""
    _TRACES["eval"] += 1

    def one(z):
        value, res = objective(z, plant, scene, base, cfg, settings)
        return value, margin_of(z, scene.camera.a), res.outcome

    return jax.vmap(one)(z)


@functools.partial(jax.jit, static_argnames=("n", "settings"))
def _random_points(key, a_true, scale, *, n, settings):
    half = settings.bounds.half_widths(a_true.dtype)
    z = half * jax.random.uniform(key, (n, len(PARAMS)), a_true.dtype, -1.0, 1.0) * scale
    return z, jax.vmap(lambda z: margin_of(z, a_true))(z)


def draw_in_set(
    key,
    n: int,
    a_true,
    settings: SearchSettings = SearchSettings(),
    *,
    band: tuple[float, float] | None = None,
    scale: float = 1.0,
    per_round: int | None = None,
    max_rounds: int = 1000,
) -> tuple[jax.Array, jax.Array]:
    """(n, 10) calibration errors uniform in ``scale`` × the box of ``settings``, kept where
    Theorem 1's margin (:func:`margin_of`, no rollout) lies in the open interval ``band``.

    Draws are made in rounds of ``per_round`` points (default 8 n), each from the next split of
    ``key``, until n are kept.

    Args:
      key: PRNG key.
      n: points wanted, ≥ 1.
      a_true: (3, 3) true intrinsics (its dtype is the points').
      settings: the box (``bounds``) and, for the default band, ``margin_floor``.
      band: ``(low, high)``: keep ``low < margin < high``; default ``(margin_floor, ∞)``, inside
        Theorem 1's set; ``(−∞, ∞)`` keeps every finite margin.
      scale: the fraction of the box, in (0, 1].
      per_round: points drawn per round.
      max_rounds: rounds before giving up (``ValueError``).

    Returns:
      ``(z, key)``: the (n, 10) points in draw order and the key after the last round (to draw on).
    """
    if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 1:
        raise ValueError(f"n must be an integer ≥ 1, got {n!r}")
    if isinstance(scale, bool) or not isinstance(scale, (int, float)) or not 0 < scale <= 1:
        raise ValueError(f"scale must be a number in (0, 1], got {scale!r}")
    low, high = (settings.margin_floor, np.inf) if band is None else band
    per_round = 8 * n if per_round is None else per_round
    kept, have = [], 0
    for _ in range(max_rounds):
        key, sub = jax.random.split(key)
        z, m = _random_points(sub, a_true, jnp.asarray(scale, a_true.dtype), n=per_round, settings=trace_key(settings))
        z, m = np.asarray(z), np.asarray(m)
        sel = (m > low) & (m < high)
        kept.append(z[sel])
        have += int(sel.sum())
        if have >= n:
            return jnp.asarray(np.concatenate(kept)[:n], a_true.dtype), key
    raise ValueError(
        f"could not draw {n} calibrations with Theorem 1's margin in ({low}, {high}) in {max_rounds} rounds of {per_round}"
    )


def gamma_bound_of(z, scene: loop.Scene, gains) -> jax.Array:
    """The corrected eq-14 γ bound (:func:`jvs.control.stability.gamma_bound`) at a search point (10,)."""
    a_true = scene.camera.a
    cal = calibration_of(jnp.asarray(z, a_true.dtype), a_true)
    points = scene.goal_camera.inverse().apply(scene.target.corners)
    return stability.gamma_bound(a_true, cal.a_est, cal.r_tilde, cal.t_tilde, points, gains.k_omega, gains.k_v)


def run_config_of(z, a_true, trial_section: dict) -> dict:
    """The ``trial`` section of a replayable ``jvs run`` config for search point ``z``.

    Args:
      z: (10,) search point.
      a_true: (3, 3) true intrinsics.
      trial_section: the searched trial's ``start_rotvec_deg``, ``start_trans_m``, ``noise_px``
        and ``seed``, kept.
    """
    z = np.asarray(z, np.float64)
    cal = calibration_of(jnp.asarray(z, jnp.asarray(a_true).dtype), jnp.asarray(a_true))
    a_est = np.asarray(cal.a_est, np.float64)
    return dict(
        trial_section,
        a_est=[[float(v) for v in row] for row in a_est],
        r_tilde_rotvec_deg=[float(v) for v in np.rad2deg(z[5:8])],
        t_tilde_m=[float(z[8]), float(z[9]), 0.0],
    )
