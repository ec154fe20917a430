"""Gradient search for the worst calibration error, through the whole closed loop.

The calibration error is a point ``z`` of a box (:class:`Bounds`): log focal-length scales, skew
and principal-point offset of A_est relative to A (eq 8), and the extrinsic error (R̃ as a
rotation vector, T̃; eq 11). The search works in box-normalised coordinates ``x = z / half``
(``x ∈ [−1, 1]¹⁰``) and *maximises* one of :data:`OBJECTIVES` from ``n_starts`` starts at once
(``vmap`` over starts), with optax Adam.

Theorem 1 predicts convergence inside the positive-definite set ``m(z) = λmin(sym(R̃Ã)) > 0``.
``constraint="project"`` (the default) keeps every iterate in ``m ≥ margin_floor``: where the
iterate sits on the boundary the ascent direction loses its outward normal component (it slides
along the boundary), and after each step a closed-form Newton pull-back
``x ← x + (floor − m) ∇m / ‖∇m‖²`` (a few margin evaluations, no rollout) returns it to the set.
``"penalty"`` adds ``penalty_weight · max(floor − m, 0)²`` instead; ``"none"`` searches the whole
box. Starts are drawn uniformly in ``start_scale`` times the box and pulled back the same way.

One compiled step: :func:`search` calls a module-level ``jax.jit`` whose static arguments are the
loop settings and the :class:`SearchSettings`; a second call with the same settings (any seed,
same shapes) reuses the executable (:func:`compile_count` counts traces).

Gradients: the stop rule must be off (thresholds 0) so the horizon is fixed and the objective is
smooth; feature loss ends a trial early (its state freezes). Non-finite gradients are zeroed for
the update *and counted* per start and iteration (:attr:`SearchResult.nonfinite_grad`).

Precision: float32 gradients through long rollouts are wrong where the loop has converged;
``experiments/worst_case_precision.py`` measures the crossover (docs/worst_case.md) and
:func:`default_dtype` picks float64 from that horizon on.
"""

from __future__ import annotations

import dataclasses
import functools
import time
from collections.abc import Callable
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from jvs import camera as cam
from jvs import lie, loop, stability
from jvs.outcomes import Outcome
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
#: on success and halves on failure, and restarts of stalled starts; "adam": Adam in normalised
#: coordinates (its per-coordinate scaling undoes the tangent projection: docs/worst_case.md).
OPTIMIZERS = ("ascent", "adam")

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
    """Static settings of :func:`search` (hashable: part of the compiled step's cache key).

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
      bounds: the box.
    """

    objective: str = "final_error"
    rot_weight: float = 1.0
    trans_weight: float = 1.0
    n_starts: int = 8
    iterations: int = 30
    learning_rate: float = 0.1
    constraint: str = "project"
    optimizer: str = "ascent"
    margin_floor: float = 1e-3
    within_gamma_bound: bool = False
    penalty_weight: float = 1e3
    start_scale: float = 0.5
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
        if not isinstance(self.bounds, Bounds):
            raise ValueError(f"bounds must be a Bounds, got {type(self.bounds).__name__}")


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
    cfg: loop.LoopConfig,
    settings: SearchSettings = SearchSettings(),
):
    """The search objective (larger = worse calibration) of calibration ``z`` (10,).

    Returns:
      ``(value, result)``: () the objective in the units of :data:`OBJECTIVES`, and the
      :class:`jvs.loop.Result` of the rollout (trajectory kept when the objective needs it).
    """
    if _needs_trajectory(settings) and not cfg.keep_trajectory:
        cfg = dataclasses.replace(cfg, keep_trajectory=True)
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


def _trace_key(settings: SearchSettings) -> SearchSettings:
    """The settings with the fields that do not change the traced step neutralised: the cache
    key of the compiled step (a new seed, learning rate, iteration count or start scale reuses it)."""
    return dataclasses.replace(settings, iterations=1, learning_rate=1.0, start_scale=1.0)


class _State(NamedTuple):
    """Per-start state of the search (S starts, normalised coordinates).

    cand: (S, 10) the candidate evaluated next. cur: (S, 10) the accepted point ("ascent").
    cur_score: (S,) its score (objective − penalty; −inf before the first). cur_dir: (S, 10) the
    (tangent-projected) ascent gradient there. eta: (S,) step length. adam_mu, adam_nu: (S, 10)
    Adam's moments; adam_t: (S,) its step counts ("adam").
    """

    cand: jax.Array
    cur: jax.Array
    cur_score: jax.Array
    cur_dir: jax.Array
    eta: jax.Array
    adam_mu: jax.Array
    adam_nu: jax.Array
    adam_t: jax.Array


#: step-length adaptation of "ascent": ×GROW on an accepted step, ×SHRINK on a rejected one, at
#: most ETA_MAX_FACTOR · learning_rate; a start whose step falls below ETA_MIN_FRACTION ·
#: learning_rate has stalled and restarts from a fresh draw.
GROW, SHRINK, ETA_MAX_FACTOR, ETA_MIN_FRACTION = 1.5, 0.5, 4.0, 1.0 / 64


def _draw(key, n: int, scale, dtype, settings: SearchSettings, constraints) -> jax.Array:
    """(n, 10) normalised points uniform in scale · box, pulled into the set for "project"."""
    x = scale * jax.random.uniform(key, (n, len(PARAMS)), dtype, -1.0, 1.0)
    if settings.constraint == "project":
        x = jax.vmap(lambda x: _pull_back(x, constraints, iterations=8))(x)
    return x


@functools.partial(jax.jit, static_argnames=("gamma", "settings"))
def _init(key, scene, gains, scale, lr, *, gamma, settings) -> _State:
    constraints = _constraints(settings, scene, gains, gamma)
    x = _draw(key, settings.n_starts, scale, scene.camera.a.dtype, settings, constraints)
    s = x.shape[0]
    zeros = jnp.zeros_like(x)
    return _State(
        cand=x,
        cur=x,
        cur_score=jnp.full((s,), -jnp.inf, x.dtype),
        cur_dir=zeros,
        eta=jnp.full((s,), lr, x.dtype),
        adam_mu=zeros,
        adam_nu=zeros,
        adam_t=jnp.zeros((s,), x.dtype),
    )


def _tangent(g, x, constraints):
    """The ascent direction g (10,) at x (10,) without the parts that leave the set: the outward
    normal component on each constraint's boundary, and outward components at the box faces."""
    for c, tol in constraints:
        v, n = jax.value_and_grad(c)(x)
        n = jnp.where(jnp.isfinite(n), n, 0.0)
        nn = jnp.dot(n, n)
        slide = (v < tol) & (jnp.dot(g, n) < 0) & (nn > 0)  # on the edge, and ascent would leave
        g = jnp.where(slide, g - jnp.dot(g, n) / jnp.where(nn > 0, nn, 1.0) * n, g)
    return jnp.where(((x >= 1.0) & (g > 0)) | ((x <= -1.0) & (g < 0)), 0.0, g)


@functools.partial(jax.jit, static_argnames=("cfg", "settings"))
def _search_step(state: _State, key, learning_rate, scale, plant, scene, base, *, cfg, settings):
    """Evaluate every start's candidate (value and gradient) and propose the next candidates.

    Returns:
      ``(state, aux)``: the next :class:`_State` and the candidates' value, margin, outcome and
      non-finite gradient count, each (S,).
    """
    _TRACES["step"] += 1
    a_true = scene.camera.a
    dtype = a_true.dtype
    half = settings.bounds.half_widths(dtype)
    project = settings.constraint == "project"
    constraints = _constraints(settings, scene, base.gains, cfg.gamma)

    def score(x):
        z = half * x
        value, res = objective(z, plant, scene, base, cfg, settings)
        cons = jnp.stack([c(x) for c, _ in constraints])
        out = value
        if settings.constraint == "penalty":
            out = out - settings.penalty_weight * jnp.sum(jnp.minimum(cons, 0.0) ** 2)
        return out, (value, margin_of(z, a_true), res.outcome, cons)

    x = state.cand
    (sc, (value, margin, outcome, cons)), g = jax.vmap(jax.value_and_grad(score, has_aux=True))(x)
    finite = jnp.isfinite(g)
    nonfinite = jnp.sum(~finite, axis=1).astype(jnp.int32)
    g = jnp.where(finite, g, 0.0)  # zeroed for the update, counted in the history
    g = jax.vmap(lambda g, x: _tangent(g, x, constraints))(g, x) if project else g
    # in the set: margin > 0 (Theorem 1) and, with within_gamma_bound, γ below the bound
    feasible = jnp.all(cons[:, 1:] > 0, axis=1) & (margin > 0)
    feasible = feasible | (settings.constraint == "none")
    aux = _Aux(value, margin, outcome, nonfinite, feasible)

    def finish(cand, **kw):
        cand = jnp.clip(cand, -1.0, 1.0)
        if project:
            cand = jax.vmap(lambda c: _pull_back(c, constraints))(cand)
        return state._replace(cand=cand, **kw)

    if settings.optimizer == "adam":
        b1, b2, eps = 0.9, 0.999, 1e-8
        t = state.adam_t + 1
        mu = b1 * state.adam_mu + (1 - b1) * g
        nu = b2 * state.adam_nu + (1 - b2) * g * g
        step = (mu / (1 - b1 ** t[:, None])) / (jnp.sqrt(nu / (1 - b2 ** t[:, None])) + eps)
        return finish(x + learning_rate * step, adam_mu=mu, adam_nu=nu, adam_t=t), aux

    # "ascent": accept the candidate if it scores at least the current point, else halve the step
    accept = jnp.isfinite(sc) & ((sc >= state.cur_score) | ~jnp.isfinite(state.cur_score))
    cur = jnp.where(accept[:, None], x, state.cur)
    cur_score = jnp.where(accept, sc, state.cur_score)
    cur_dir = jnp.where(accept[:, None], g, state.cur_dir)
    eta = jnp.where(accept, jnp.minimum(GROW * state.eta, ETA_MAX_FACTOR * learning_rate), SHRINK * state.eta)
    norm = jnp.sqrt(jnp.sum(cur_dir * cur_dir, axis=1, keepdims=True))
    cand = cur + eta[:, None] * cur_dir / jnp.where(norm > 0, norm, 1.0)
    # stalled starts (step too small, or a flat gradient) begin again from a fresh draw
    restart = (eta < ETA_MIN_FRACTION * learning_rate) | (norm[:, 0] == 0)
    fresh = _draw(key, x.shape[0], scale, dtype, settings, constraints)
    new = finish(cand, cur=cur, cur_score=cur_score, cur_dir=cur_dir, eta=eta)
    new = new._replace(
        cand=jnp.where(restart[:, None], fresh, new.cand),
        cur_score=jnp.where(restart, -jnp.inf, cur_score),
        eta=jnp.where(restart, learning_rate, eta),
    )
    return new, aux


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class SearchResult:
    """Attributes (S starts, I iterations):
    z: (S, 10) best feasible point of each start (its start point if none was feasible).
    value: (S,) objective there (−inf if no feasible iterate).
    margin: (S,) Theorem 1 margin there.
    outcome: (S,) loop outcome there (:class:`jvs.outcomes.Outcome`).
    history: (I, S) objective of each iterate (before each Adam step; row 0 the start).
    margin_history: (I, S) Theorem 1 margin of each iterate.
    feasible: (I, S) bool, the iterate is in the searched set (margin > 0 unless "none").
    nonfinite_grad: (I, S) int32 non-finite gradient entries (zeroed for that update).
    wall_s: (I,) seconds since the call began when each iteration's values were in hand
      (compilation included).
    """

    z: jax.Array
    value: jax.Array
    margin: jax.Array
    outcome: jax.Array
    history: jax.Array
    margin_history: jax.Array
    feasible: jax.Array
    nonfinite_grad: jax.Array
    wall_s: jax.Array


def _check_cfg(cfg: loop.LoopConfig) -> None:
    if cfg.early_exit:
        raise ValueError("cfg.early_exit must be False: the search differentiates the rollout")
    if cfg.stop_d_px != 0 or cfg.stop_theta_deg != 0:
        raise ValueError(
            f"cfg.stop_d_px and cfg.stop_theta_deg must be 0 (fixed horizon, smooth objective), got "
            f"{cfg.stop_d_px!r}, {cfg.stop_theta_deg!r}: use search_loop_config(cfg)"
        )


def search_loop_config(cfg: loop.LoopConfig) -> loop.LoopConfig:
    """``cfg`` with the stop rule off and no early exit: what :func:`search` rolls out."""
    return dataclasses.replace(cfg, stop_d_px=0.0, stop_theta_deg=0.0, stop_noise_factor=0.0, early_exit=False)


def search(
    plant: Plant,
    scene: loop.Scene,
    base: loop.Trial,
    cfg: loop.LoopConfig,
    settings: SearchSettings = SearchSettings(),
    seed: int = 0,
    on_iteration: Callable[[int, jax.Array, jax.Array], None] | None = None,
    budget_s: float | None = None,
) -> SearchResult:
    """Maximise ``settings.objective`` over calibration errors from ``n_starts`` starts at once.

    Each iteration evaluates one candidate per start (value and gradient: S rollouts) with the
    compiled step, which is reused by every later call with the same loop settings, settings
    (up to seed, learning rate, iterations and start scale) and shapes.

    Args:
      plant, scene: as for :func:`jvs.loop.run_trial`.
      base: the trial whose calibration is searched (start pose, noise, key, gains kept).
      cfg: loop settings with the stop rule off (:func:`search_loop_config`).
      settings: objective, constraint, optimiser and box (:class:`SearchSettings`).
      seed: seed of the starts and restarts.
      on_iteration: called as ``on_iteration(i, values, feasible)`` after iteration i with the
        (S,) objective of the candidates and their feasibility (e.g. to print progress).
      budget_s: stop after the iteration that passes this many seconds (compilation included);
        None: run every iteration. The history then has fewer rows than ``settings.iterations``.

    Returns:
      :class:`SearchResult` (best feasible candidate of each start slot, restarts included).
    """
    if not isinstance(settings, SearchSettings):
        raise ValueError(f"settings must be a SearchSettings, got {type(settings).__name__}")
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise ValueError(f"seed must be a non-negative integer, got {seed!r}")
    _check_cfg(cfg)
    if settings.within_gamma_bound and not all(hasattr(base.gains, k) for k in ("k_omega", "k_v")):
        raise ValueError(
            f"within_gamma_bound needs gains with k_omega and k_v (eq 14), got {type(base.gains).__name__}"
        )
    t0 = time.perf_counter()
    a_true = scene.camera.a
    dtype = a_true.dtype
    half = settings.bounds.half_widths(dtype)
    key = _trace_key(settings)
    lr = jnp.asarray(settings.learning_rate, dtype)
    scale = jnp.asarray(settings.start_scale, dtype)
    k_init, k_run = jax.random.split(jax.random.PRNGKey(seed))
    state = _init(k_init, scene, base.gains, scale, lr, gamma=cfg.gamma, settings=key)
    s = settings.n_starts
    best = dict(x=state.cand, v=jnp.full((s,), -jnp.inf, dtype), m=jnp.zeros((s,), dtype))
    best["o"] = jnp.full((s,), Outcome.TIMEOUT, jnp.int32)
    rows: list[Any] = []
    wall = []
    for it in range(settings.iterations):
        x = state.cand
        state, aux = _search_step(
            state, jax.random.fold_in(k_run, it), lr, scale, plant, scene, base, cfg=cfg, settings=key
        )
        feasible = aux.feasible
        ok = feasible & jnp.isfinite(aux.value) & (aux.value > best["v"])
        best = dict(
            x=jnp.where(ok[:, None], x, best["x"]),
            v=jnp.where(ok, aux.value, best["v"]),
            m=jnp.where(ok, aux.margin, best["m"]),
            o=jnp.where(ok, aux.outcome, best["o"]),
        )
        rows.append((aux.value, aux.margin, feasible, aux.nonfinite))
        jax.block_until_ready(best["v"])
        wall.append(time.perf_counter() - t0)
        if on_iteration is not None:
            on_iteration(it, aux.value, feasible)
        if budget_s is not None and wall[-1] >= budget_s:
            break
    cols = [jnp.stack(c) for c in zip(*rows)]
    return SearchResult(
        z=half * best["x"],
        value=best["v"],
        margin=best["m"],
        outcome=best["o"],
        history=cols[0],
        margin_history=cols[1],
        feasible=cols[2],
        nonfinite_grad=cols[3],
        wall_s=jnp.asarray(wall),
    )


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
def _random_points(key, a_true, *, n, settings):
    half = settings.bounds.half_widths(a_true.dtype)
    z = half * jax.random.uniform(key, (n, len(PARAMS)), a_true.dtype, -1.0, 1.0)
    return z, jax.vmap(lambda z: margin_of(z, a_true))(z)


class RandomTrace(NamedTuple):
    """Progress of :func:`random_search`, one row per evaluated batch.

    Attributes:
      wall_s: (K,) seconds since the call began (compilation included).
      rollouts: (K,) rollouts evaluated so far.
      best: (K,) best objective so far among the kept draws.
      best_z: (10,) the best draw.
      best_margin: () its margin.
    """

    wall_s: np.ndarray
    rollouts: np.ndarray
    best: np.ndarray
    best_z: np.ndarray
    best_margin: float


def random_search(
    plant: Plant,
    scene: loop.Scene,
    base: loop.Trial,
    cfg: loop.LoopConfig,
    settings: SearchSettings = SearchSettings(),
    *,
    budget_s: float,
    batch: int = 512,
    margin_band: tuple[float, float] | None = (0.0, 0.02),
    seed: int = 0,
) -> RandomTrace:
    """The baseline: uniform draws in the box, kept when their margin lies in ``margin_band``
    (free to compute: no rollout), evaluated forward in batches of ``batch`` until ``budget_s``.

    ``margin_band=None`` keeps every draw (plain uniform random search). Draws are made in
    rounds of 64·batch candidates until a batch of kept ones is full.
    """
    _check_cfg(cfg)
    if not (isinstance(batch, int) and batch >= 1):
        raise ValueError(f"batch must be an integer ≥ 1, got {batch!r}")
    if not budget_s > 0:
        raise ValueError(f"budget_s must be > 0, got {budget_s!r}")
    t0 = time.perf_counter()
    a_true = scene.camera.a
    key = jax.random.PRNGKey(seed)
    wall, rollouts, best = [], [], []
    best_v, best_z, best_m, n = -np.inf, np.zeros(len(PARAMS)), np.nan, 0
    while time.perf_counter() - t0 < budget_s:
        kept_z, kept = [], 0
        while kept < batch:
            key, sub = jax.random.split(key)
            z, m = _random_points(sub, a_true, n=64 * batch, settings=_trace_key(settings))
            z, m = np.asarray(z), np.asarray(m)
            sel = np.ones(len(m), bool) if margin_band is None else (m > margin_band[0]) & (m < margin_band[1])
            kept_z.append(z[sel])
            kept += int(sel.sum())
        zb = jnp.asarray(np.concatenate(kept_z)[:batch], a_true.dtype)
        v, m, _ = evaluate(zb, plant, scene, base, cfg=cfg, settings=_trace_key(settings))
        v = np.asarray(v)
        n += batch
        v = np.where(np.isfinite(v), v, -np.inf)
        i = int(np.argmax(v))
        if v[i] > best_v:
            best_v, best_z, best_m = float(v[i]), np.asarray(zb[i]), float(m[i])
        wall.append(time.perf_counter() - t0)
        rollouts.append(n)
        best.append(best_v)
    return RandomTrace(np.asarray(wall), np.asarray(rollouts), np.asarray(best), best_z, best_m)


# --------------------------------------------------------------------------- reporting the worst point


def replay(
    z,
    plant: Plant,
    scene: loop.Scene,
    base: loop.Trial,
    cfg: loop.LoopConfig,
    horizon_factor: int = 10,
) -> loop.Result:
    """Roll the calibration ``z`` (10,) out again over ``horizon_factor`` × the horizon with the
    stop rule of ``cfg`` and the trajectory kept: does the worst point converge, and when?"""
    if not (isinstance(horizon_factor, int) and horizon_factor >= 1):
        raise ValueError(f"horizon_factor must be an integer ≥ 1, got {horizon_factor!r}")
    long = dataclasses.replace(cfg, max_steps=cfg.max_steps * horizon_factor, keep_trajectory=True, early_exit=False)
    trial = dataclasses.replace(base, calibration=calibration_of(jnp.asarray(z, scene.camera.a.dtype), scene.camera.a))
    return jax.jit(loop.run_trial, static_argnames=("cfg",))(plant, scene, trial, cfg=long)


def gamma_bound_of(z, scene: loop.Scene, gains) -> jax.Array:
    """The corrected eq-14 γ bound (:func:`jvs.stability.gamma_bound`) at a search point (10,)."""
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
