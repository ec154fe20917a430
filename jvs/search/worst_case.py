"""Gradient search for the worst calibration error, through the whole closed loop.

The calibration error is a point ``z`` of a box (:class:`Bounds`): log focal-length scales, skew
and principal-point offset of A_est relative to A (eq 8), and the extrinsic error (R̃ as a
rotation vector, T̃; eq 11). The search works in box-normalised coordinates ``x = z / half``
(``x ∈ [−1, 1]¹⁰``) and *maximises* one of :data:`OBJECTIVES` from ``n_starts`` starts at once
(``vmap`` over starts), with an optax optimiser (:func:`optimizer`: projected ascent or Adam,
built from the transformations of :mod:`jvs.search.optim`).

Theorem 1 predicts convergence inside the positive-definite set ``m(z) = λmin(sym(R̃Ã)) > 0``.
``constraint="project"`` (the default) keeps every iterate in ``m ≥ margin_floor``: where the
iterate sits on the boundary the ascent direction loses its outward normal component (it slides
along the boundary: :func:`jvs.search.optim.tangent`), and after each step a closed-form Newton pull-back
``x ← x + (floor − m) ∇m / ‖∇m‖²`` (a few margin evaluations, no rollout) returns it to the set
(:func:`jvs.search.optim.projected`).
``"penalty"`` adds ``penalty_weight · max(floor − m, 0)²`` instead; ``"none"`` searches the whole
box. Starts are drawn uniformly in ``start_scale`` times the box and pulled back the same way.

One compiled step: :func:`search` calls a module-level ``jax.jit`` whose static arguments are the
loop settings and the :class:`SearchSettings` (its :func:`trace_key`); a second call with the same
settings (any seed, same shapes) reuses the executable (:func:`compile_count` counts traces), and
one call compiles it once (its per-call arrays are committed where the plant's are,
:func:`_committed_sharding`, else to the default device). Its traced program is stored on disk (:func:`_step_program`), so a
later process does not trace it again.

Starts from a forward screen and a cheaper plant's gradient (:func:`search`'s ``screen`` and
``proxy``): the starts are the best of random search's own draws, the screen goes on beside the
ascent and its best draws take over stalled or weaker starts (:class:`Screen`), and on a plant
whose reverse pass is costly (the MJX arm) another plant's gradient steers while every value
is the searched plant's own (docs/worst_case.md, "Screened, proxy-steered search").

Gradients: the stop rule must be off (thresholds 0) so the horizon is fixed and the objective is
smooth; feature loss ends a trial early (its state freezes). Non-finite gradients are zeroed for
the update (:func:`jvs.search.optim.zero_nonfinite`) *and counted* per start and iteration
(:attr:`SearchResult.nonfinite_grad`).

Precision: float32 gradients through long rollouts are wrong where the loop has converged;
``experiments/worst_case_precision.py`` measures the crossover (docs/worst_case.md) and
:func:`default_dtype` picks float64 from that horizon on.
"""

from __future__ import annotations

import dataclasses
import functools
import threading
import time
from collections.abc import Callable
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
import optax

from jvs import loop, outcomes
from jvs.outcomes import Outcome
from jvs.plants.base import Plant
from jvs.search.objective import (  # noqa: F401 - the search's objective, re-exported
    _TRACES,
    CONSTRAINTS,
    DTYPES,
    FLOAT64_FROM_STEPS,
    OBJECTIVES,
    OPTIMIZERS,
    PARAM_UNITS,
    PARAMS,
    Bounds,
    SearchSettings,
    _Aux,
    _constraints,
    _forward,
    _needs_trajectory,
    _project,
    _pull_back,
    _random_points,
    calibration_of,
    check_search_loop,
    compile_count,
    default_dtype,
    draw_in_set,
    evaluate,
    gamma_bound_of,
    margin_of,
    objective,
    optimizer,
    readable,
    run_config_of,
    search_loop_config,
    trace_key,
)


class _State(NamedTuple):
    """Per-start state of the search (S starts, normalised coordinates).

    cand: (S, 10) the candidate evaluated next. opt: the :func:`optimizer`'s state, batched over
    the S starts.
    """

    cand: jax.Array
    opt: Any


#: a start of "ascent" whose step length falls below ETA_MIN_FRACTION · learning_rate (or whose
#: gradient is flat) has stalled and restarts from a fresh draw (:func:`jvs.search.optim.ascent` grows and
#: shrinks the step).
ETA_MIN_FRACTION = 1.0 / 64


def _draw(key, n: int, scale, dtype, settings: SearchSettings, constraints) -> jax.Array:
    """(n, 10) normalised points uniform in scale · box, pulled into the set for "project"."""
    x = scale * jax.random.uniform(key, (n, len(PARAMS)), dtype, -1.0, 1.0)
    if settings.constraint == "project":
        x = jax.vmap(lambda x: _pull_back(x, constraints, iterations=8))(x)
    return x


@functools.partial(jax.jit, static_argnames=("gamma", "settings"))
def _init(key, scene, gains, scale, lr, *, gamma, settings) -> _State:
    """Uniform starts; lr: (S,) each start's learning rate."""
    constraints = _constraints(settings, scene, gains, gamma)
    x = _draw(key, settings.n_starts, scale, scene.camera.a.dtype, settings, constraints)
    return _State(cand=x, opt=jax.vmap(lambda x, lr: optimizer(settings, constraints, lr).init(x))(x, lr))


@functools.partial(jax.jit, static_argnames=("gamma", "settings"))
def _init_at(x, scene, gains, lr, *, gamma, settings) -> _State:
    """The state of starts at given normalised points x (S, 10), pulled into the set for "project";
    lr: (S,) each start's learning rate."""
    constraints = _constraints(settings, scene, gains, gamma)
    if settings.constraint == "project":
        x = jax.vmap(lambda x: _pull_back(x, constraints, iterations=8))(jnp.clip(x, -1.0, 1.0))
    return _State(cand=x, opt=jax.vmap(lambda x, lr: optimizer(settings, constraints, lr).init(x))(x, lr))


@functools.partial(jax.jit, static_argnames=("cfg", "settings"))
def _search_step(state: _State, key, learning_rate, scale, plant, scene, base, fine=None, *, cfg, settings):
    """Evaluate every start's candidate (value and gradient) and propose the next candidates.

    Args:
      learning_rate: (S,) each start's learning rate (:func:`optimizer`).
      plant: the plant whose gradient steers the ascent.
      fine: None (the value is ``plant``'s own), or ``(value, outcome)``, each (S,): the
        candidates' objective and outcome on the plant the search is about (a forward rollout of
        another plant than ``plant``: :func:`search`'s ``proxy``); the ascent accepts and rejects
        steps by that value, and it is the value recorded.

    Returns:
      ``(state, aux)``: the next :class:`_State` and the candidates' value, margin, outcome and
      non-finite gradient count, each (S,).
    """
    _TRACES["step"] += 1
    a_true = scene.camera.a
    dtype = a_true.dtype
    half = settings.bounds.half_widths(dtype)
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
    if fine is not None:  # the same penalty, on the searched plant's value
        sc, value, outcome = fine[0] - (value - sc), fine[0], fine[1]
    nonfinite = jnp.sum(~jnp.isfinite(g), axis=1).astype(jnp.int32)  # zeroed for the update, counted
    # in the set: margin > 0 (Theorem 1) and, with within_gamma_bound, γ below the bound
    feasible = jnp.all(cons[:, 1:] > 0, axis=1) & (margin > 0)
    feasible = feasible | (settings.constraint == "none")
    restart = jnp.zeros(x.shape[:1], bool)

    def update(g, s, x, v, lr):
        return optimizer(settings, constraints, lr).update(g, s, x, value=v)

    updates, opt_state = jax.vmap(update)(-g, state.opt, x, -sc, learning_rate)
    cand = optax.apply_updates(x, updates)
    if settings.optimizer == "ascent":
        # stalled starts (step too small, or a flat gradient) begin again from a fresh draw
        eta, cur_dir = optax.tree_utils.tree_get(opt_state, "eta"), optax.tree_utils.tree_get(opt_state, "cur_dir")
        restart = (eta < ETA_MIN_FRACTION * learning_rate) | (jnp.sum(cur_dir * cur_dir, axis=1) == 0)
        fresh = _draw(key, x.shape[0], scale, dtype, settings, constraints)
        cand = jnp.where(restart[:, None], fresh, cand)
        cur_value = optax.tree_utils.tree_get(opt_state, "cur_value")
        opt_state = optax.tree_utils.tree_set(
            opt_state,
            cur_value=jnp.where(restart, jnp.inf, cur_value),
            eta=jnp.where(restart, learning_rate, eta),
        )
    return _State(cand=cand, opt=opt_state), _Aux(value, margin, outcome, nonfinite, feasible, restart)


def _step_program(args: tuple, cfg: loop.Loop, settings: SearchSettings):
    """The search step for arguments like ``args`` (``(state, key, learning_rate, scale, plant,
    scene, base, fine)``), its traced program stored on disk (:func:`jvs.batch.exported.cached`,
    keyed by the loop settings and :func:`trace_key`'s settings), so a later process neither
    traces nor, with the compile cache, compiles it; the jitted :func:`_search_step` where the
    cache is off. Its outputs are bitwise those of :func:`_search_step`."""
    from jvs.batch import exported

    step = functools.partial(_search_step, cfg=cfg, settings=settings)
    program = exported.cached(step, ("jvs.search.worst_case._search_step", repr(cfg), repr(settings)), *args)
    if isinstance(program, exported.Cached) and all(p is not program for p in _STEP_PROGRAMS):
        _STEP_PROGRAMS.append(program)
    return program


#: the stored step programs this process has run (:func:`step_compiles`)
_STEP_PROGRAMS: list = []


def step_compiles() -> int:
    """Executables of the search step compiled in this process so far, stored programs
    (:func:`_step_program`) and the plain jitted step together: a call of :func:`search` whose
    step compiles once adds 1 (or 0, when an earlier call compiled it for the same shapes)."""
    return _search_step._cache_size() + sum(p.cache_size() for p in _STEP_PROGRAMS)


@functools.partial(jax.jit, static_argnames=("gamma", "settings"))
def _reseed(state: _State, x, take, scene, gains, lr, *, gamma, settings) -> _State:
    """``state`` with the starts where ``take`` (S,) begun again at x (S, 10) (normalised, in the
    set) with learning rates lr (S,)."""
    fresh = _init_at(x, scene, gains, lr, gamma=gamma, settings=settings)
    pick = lambda new, old: jnp.where(take.reshape(take.shape + (1,) * (new.ndim - 1)), new, old)
    return jax.tree.map(pick, fresh, state)


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class SearchResult:
    """Attributes (S starts, I iterations, K screened batches):
    z: (S, 10) best feasible point of each start (its start point if none was feasible).
    value: (S,) objective there (−inf if no feasible iterate).
    margin: (S,) Theorem 1 margin there.
    outcome: (S,) loop outcome there (:class:`jvs.outcomes.Outcome`).
    history: (I, S) objective of each iterate (before each Adam step; row 0 the start).
    margin_history: (I, S) Theorem 1 margin of each iterate.
    feasible: (I, S) bool, the iterate is in the searched set (margin > 0 unless "none").
    nonfinite_grad: (I, S) int32 non-finite gradient entries (zeroed for that update).
    wall_s: (I,) seconds since the call began when each iteration's values were in hand
      (compilation and the screen included).
    screen_wall_s: (K,) seconds since the call began when each batch of the screen
      (:class:`Screen`) was evaluated; K = 0 without a screen.
    screen_best: (K,) the best screened objective so far (−inf while none is finite).
    screen_draws: (K,) int32 draws evaluated by the screen so far.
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
    screen_wall_s: jax.Array
    screen_best: jax.Array
    screen_draws: jax.Array


@dataclasses.dataclass(frozen=True)
class Screen:
    """Starts taken from a forward screen, which goes on beside the ascent (:func:`search`'s ``screen``).

    Random calibration errors are drawn as :func:`random_search` draws them (uniform in the box,
    kept where Theorem 1's margin lies in ``band``: no rollout) and rolled out forward on the
    searched plant (:func:`evaluate`: no reverse pass) in batches of ``batch``. The ``n_starts``
    best become the starts of the ascent, in place of uniform draws. With ``interleave`` the
    screen goes on during the ascent, one batch per iteration: its best unused draws wait in a
    pool, and a start takes the best of them over when the draw is better than the start's
    current point, or when the start has stalled (in place of a uniform restart). The ascent then
    always climbs the best points known, and a draw that random search would have found enters
    the ascent as soon as it is drawn.

    With a ``proxy`` (:func:`search`) each iteration's candidates ride in the screened batch: one
    forward batch of ``max(batch, n_starts)`` rollouts on the searched plant holds the
    ``n_starts`` candidates and fresh draws, and the screen before the ascent uses the same
    batch (one compiled forward rollout for both).

    Attributes:
      draws: at least this many draws are evaluated before the ascent begins (whole batches; at
        least ``n_starts``).
      batch: draws per evaluated batch; None: ``n_starts``.
      band: ``(low, high)``: the margin band of the draws (default :func:`random_search`'s: the
        worst points lie near Theorem 1's boundary, docs/worst_case.md); ``low`` None is the
        search's ``margin_floor``. A draw below the floor starts the ascent pulled into the set.
      while_compiling: compile the search step in a background thread while the screen runs,
        and go on screening until it is ready: the compilation then costs the search little
        time on a machine whose rollouts do not need the host's cores (a GPU; XLA compiles
        outside Python's lock), but the number of draws depends on the machine. False: exactly
        ``draws`` (rounded up to batches), then the step compiles.
      min_s: go on screening before the ascent at least until this many seconds since the call began.
      interleave: go on screening during the ascent (above); False: the screen only chooses the
        starts, and stalled starts restart from uniform draws.
      ascent_share: with ``interleave``, the largest share of the time since the ascent began
        that its steps take (the gradient, the takeovers; a forward batch that carries
        candidates counts as the screen's): a round over that share screens one batch alone.
        1: an ascent step every round. Random search gains by its pace where draws are cheap
        (the MJX arm on a GPU); a share below 1 keeps the screen near it.
      scales: each screened point that becomes a start (at the beginning, or by a takeover) is
        climbed from this many starts, whose learning rates are ``learning_rate ·
        SCALE_RATIO^-r``, r = 0 … scales − 1 (each adapts its own step from there). Where the
        objective is smooth the long steps climb; where it is not, near an arm's singular
        configurations (docs/worst_case.md: values from 38 to 122 within 1e-3 of the box around
        one point on the MJX arm), the short ones search the point's neighbourhood.
    """

    draws: int = 0
    batch: int | None = None
    band: tuple[float | None, float] = (0.0, 0.02)
    while_compiling: bool = True
    min_s: float = 0.0
    interleave: bool = True
    ascent_share: float = 1.0
    scales: int = 1

    def __post_init__(self):
        d = self.draws
        if isinstance(d, bool) or not isinstance(d, (int, np.integer)) or d < 0:
            raise ValueError(f"draws must be an integer ≥ 0 (Screen), got {d!r}")
        b = self.batch
        if b is not None and (isinstance(b, bool) or not isinstance(b, (int, np.integer)) or b < 1):
            raise ValueError(f"batch must be an integer ≥ 1 or None (Screen), got {b!r}")
        low, high = self.band
        if not (low is None or low < high):
            raise ValueError(f"band must be (low, high) with low < high or low None (Screen), got {self.band!r}")
        if not (isinstance(self.min_s, (int, float)) and self.min_s >= 0):
            raise ValueError(f"min_s must be a number ≥ 0 (Screen), got {self.min_s!r}")
        if isinstance(self.scales, bool) or not isinstance(self.scales, (int, np.integer)) or self.scales < 1:
            raise ValueError(f"scales must be an integer ≥ 1 (Screen), got {self.scales!r}")
        if not (isinstance(self.ascent_share, (int, float)) and 0 < self.ascent_share <= 1):
            raise ValueError(f"ascent_share must be a number in (0, 1] (Screen), got {self.ascent_share!r}")


def _committed_sharding(*trees):
    """The sharding of the first array of ``trees`` committed to a device (``mjx.put_model``
    commits the MJX arm's model), or None if none is.

    jit keys its cache on whether an argument is committed, and the output of a computation
    that reads a committed array is committed: a state made without the plant (uncommitted)
    and the same state after one step through it (committed) are two compilations of the step.
    :func:`search` therefore commits every per-call array to this sharding.
    """
    for leaf in jax.tree.leaves(trees):
        if isinstance(leaf, jax.Array) and getattr(leaf, "_committed", False):
            return leaf.sharding
    return None


class _Pool:
    """The best unused screened points (host arrays, best first): ``z`` (n, 10), ``v`` (n,)."""

    def __init__(self, n: int):
        self.n, self.z, self.v = n, np.zeros((0, len(PARAMS))), np.zeros(0)

    def add(self, z, v) -> None:
        v = np.where(np.isfinite(v), v, -np.inf)
        z, v = np.concatenate([self.z, np.asarray(z)]), np.concatenate([self.v, v])
        keep = np.argsort(-v, kind="stable")[: self.n]
        self.z, self.v = z[keep], v[keep]

    def take(self, k: int) -> tuple[np.ndarray, np.ndarray]:
        """The k best (k ≤ len), removed from the pool."""
        z, v = self.z[:k], self.v[:k]
        self.z, self.v = self.z[k:], self.v[k:]
        return z, v


#: the learning rates of the starts that climb one screened point (:class:`Screen` ``scales``):
#: ``learning_rate · SCALE_RATIO^-r``, r = 0 … scales − 1
SCALE_RATIO = 4.0


def _takeovers(pool: _Pool, slot_v: np.ndarray, stalled: np.ndarray, scales: int = 1):
    """Which starts the pool's best draws take over, best draws to the weakest starts: every
    stalled start, then every start whose current value is below the draw's; each draw takes up
    to ``scales`` starts.

    Returns:
      ``(take, src, rank, used)``: (S,) bool, the start is taken over; (S,) int, by which pool
      entry; (S,) int, its rank among that draw's starts (its learning rate's scale); and the
      number of pool entries used (the first ones).
    """
    n = len(slot_v)
    order = np.concatenate([np.flatnonzero(stalled), np.flatnonzero(~stalled)[np.argsort(slot_v[~stalled])]])
    take, src, rank = np.zeros(n, bool), np.zeros(n, int), np.zeros(n, int)
    k = used = 0
    for j in range(len(pool.v)):
        if not np.isfinite(pool.v[j]):
            break
        placed = 0
        while placed < scales and k < n and (stalled[order[k]] or pool.v[j] > slot_v[order[k]]):
            i = order[k]
            take[i], src[i], rank[i] = True, j, placed
            placed, k = placed + 1, k + 1
        if placed == 0:
            break
        used = j + 1
    return take, src, rank, used


class _Screener:
    """The screen of :func:`search`: :func:`random_search`'s draws in its order (whole batches from
    its key, used as they are needed), rolled out forward on the searched plant, the best unused
    ones in a pool, and the trace (wall time, best value, draws so far).

    Args:
      screen: the :class:`Screen`.
      settings: the search's settings (box, floor, ``n_starts``).
      a_true: (3, 3) true intrinsics.
      seed: :func:`random_search`'s seed.
      carries: the forward batch also carries the ``n_starts`` candidates (a proxy steers).
      forward: ``z (B, 10) -> (value, outcome)``, each (B,), on the searched plant.
      t0: the call's start (``time.perf_counter``).
    """

    def __init__(self, screen: Screen, settings: SearchSettings, a_true, seed: int, carries: bool, forward, t0):
        s = settings.n_starts
        self.screen, self.settings, self.a_true, self.forward, self.t0 = screen, settings, a_true, forward, t0
        self.batch = s if screen.batch is None else screen.batch
        if carries:
            self.batch = max(self.batch, s)
        fresh = self.batch - s if carries else self.batch
        #: fresh draws evaluated beside each ascent iteration
        self.fresh_per_iteration = fresh if screen.interleave else 0
        low, high = screen.band
        self.band = (settings.margin_floor if low is None else low, high)
        self.key, self.queue = jax.random.PRNGKey(seed), np.zeros((0, len(PARAMS)))
        self.pool = _Pool(s)
        self.rows: list[tuple[float, float, int]] = []
        self.best, self.drawn = -np.inf, 0

    def draws(self, n: int) -> np.ndarray:
        """The next n draws (n, 10)."""
        while len(self.queue) < n:
            b = self.batch
            z, self.key = draw_in_set(self.key, b, self.a_true, self.settings, band=self.band, per_round=64 * b)
            self.queue = np.concatenate([self.queue, np.asarray(z)])
        z, self.queue = self.queue[:n], self.queue[n:]
        return z

    def record(self, z: np.ndarray, v) -> float:
        """Draws z (n, 10) and their values (n,) into the pool and the trace; returns the wall time."""
        v = np.asarray(v)
        self.pool.add(z, v)
        self.drawn += len(z)
        finite = np.isfinite(v)
        if finite.any():
            self.best = max(self.best, float(np.max(v[finite])))
        self.rows.append((time.perf_counter() - self.t0, self.best, self.drawn))
        return self.rows[-1][0]

    def batch_alone(self) -> float:
        """One batch of fresh draws, rolled out; returns the wall time."""
        z = self.draws(self.batch)
        return self.record(z, self.forward(z)[0])


def search(
    plant: Plant,
    scene: loop.Scene,
    base: loop.Trial,
    cfg: loop.Loop,
    settings: SearchSettings = SearchSettings(),
    seed: int = 0,
    on_iteration: Callable[[int, jax.Array, jax.Array], None] | None = None,
    budget_s: float | None = None,
    *,
    screen: Screen | None = None,
    proxy: Plant | None = None,
) -> SearchResult:
    """Maximise ``settings.objective`` over calibration errors from ``n_starts`` starts at once.

    Each iteration evaluates one candidate per start (value and gradient: S rollouts) with the
    compiled step, which is reused by every later call with the same loop settings, settings
    (up to seed, learning rate, iterations and start scale) and shapes, and compiles once per
    call (every per-call array is committed where the plant's are: :func:`_committed_sharding`).

    Args:
      plant, scene: as for :func:`jvs.loop.run_trial`.
      base: the trial whose calibration is searched (start pose, noise, key, gains kept).
      cfg: loop settings with the stop rule off (:func:`search_loop_config`).
      settings: objective, constraint, optimiser and box (:class:`SearchSettings`).
      seed: seed of the starts and restarts.
      on_iteration: called as ``on_iteration(i, values, feasible)`` after iteration i with the
        (S,) objective of the candidates and their feasibility (e.g. to print progress).
      budget_s: stop after the iteration that passes this many seconds (compilation and the
        screen included; at least one iteration); None: run every iteration. The history then
        has fewer rows than ``settings.iterations``.
      screen: None: uniform starts in ``start_scale`` × the box; a :class:`Screen`: starts from
        a forward screen, which can go on beside the ascent (its draws count towards the budget;
        the screen draws as :func:`random_search` draws with the same seed, so at equal seeds the
        two see the same draws in the same order).
      proxy: None: the gradient is ``plant``'s own. A plant whose gradient steers the ascent in
        place of ``plant``'s (a cheaper model of it: the pure-JAX arm for the MJX arm, whose
        reverse pass compiles for minutes): each iteration then rolls every candidate out
        forward on ``plant`` (:func:`evaluate`'s objective) and differentiates ``proxy``'s rollout; the
        ascent accepts and rejects steps by ``plant``'s value, and every value recorded
        (history, ``value``, the screen) is ``plant``'s own.

    Returns:
      :class:`SearchResult` (best feasible candidate of each start slot, restarts and takeovers
      included).
    """
    if not isinstance(settings, SearchSettings):
        raise ValueError(f"settings must be a SearchSettings, got {type(settings).__name__}")
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise ValueError(f"seed must be a non-negative integer, got {seed!r}")
    if screen is not None and not isinstance(screen, Screen):
        raise ValueError(f"screen must be a Screen or None, got {type(screen).__name__}")
    check_search_loop(cfg)
    if settings.within_gamma_bound and not all(hasattr(base.gains, k) for k in ("k_omega", "k_v")):
        raise ValueError(
            f"within_gamma_bound needs gains with k_omega and k_v (eq 14), got {type(base.gains).__name__}"
        )
    t0 = time.perf_counter()
    a_true = scene.camera.a
    dtype = a_true.dtype
    half = settings.bounds.half_widths(dtype)
    key = trace_key(settings)
    s = settings.n_starts
    # committed, so that every iteration's state is as the first one's (the stored program's
    # outputs are committed even where nothing it reads is)
    sharding = _committed_sharding(plant, proxy, scene, base) or jax.sharding.SingleDeviceSharding(jax.devices()[0])

    def put(tree):
        return jax.device_put(tree, sharding)

    steer = plant if proxy is None else proxy
    lr = put(jnp.full((s,), settings.learning_rate, dtype))
    scale = put(jnp.asarray(settings.start_scale, dtype))
    k_init, k_run = jax.random.split(jax.random.PRNGKey(seed))

    program: list = []  # the step's program (_step_program), made from the first arguments

    def step(state, it, fine, lr):
        args = (state, put(jax.random.fold_in(k_run, it)), lr, scale, steer, scene, base, fine)
        if not program:
            program.append(_step_program(args, cfg, key))
        return program[0](*args)

    def forward(z):  # value and outcome on `plant`, (B, 10) -> 2 × (B,)
        return _forward(put(jnp.asarray(z, dtype)), plant, scene, base, cfg=cfg, settings=key)

    scr = None if screen is None else _Screener(screen, settings, a_true, seed, proxy is not None, forward, t0)
    if scr is None:
        state = put(_init(k_init, scene, base.gains, scale, lr, gamma=cfg.gamma, settings=key))
    else:
        compiling, failed = None, []
        if scr.screen.while_compiling:
            probe = put(
                _init_at(jnp.zeros((s, len(PARAMS)), dtype), scene, base.gains, lr, gamma=cfg.gamma, settings=key)
            )
            fine0 = None if proxy is None else put((jnp.zeros((s,), dtype), jnp.zeros((s,), jnp.int32)))

            def compile_step():
                try:
                    args = (probe, put(jax.random.fold_in(k_run, 0)), lr, scale, steer, scene, base, fine0)
                    program.append(_step_program(args, cfg, key))
                    program[0].lower(*args).compile()
                    take = put(jnp.zeros((s,), bool))
                    reseed = (probe, probe.cand, take, scene, base.gains, lr)
                    _reseed.lower(*reseed, gamma=cfg.gamma, settings=key).compile()
                except Exception as e:  # noqa: BLE001 - raised again on the caller's thread
                    failed.append(e)

            # from the start: on a GPU host XLA compiles the step and the screen's forward rollout
            # side by side (measured: the step was ready 40 s into a 90 s budget; started after
            # the first batch, at 78 s)
            compiling = threading.Thread(target=compile_step, name="jvs-search-compile", daemon=True)
            compiling.start()
        while True:
            now = scr.batch_alone()
            if budget_s is not None and now >= budget_s:
                break
            if scr.drawn >= max(scr.screen.draws, s) and now >= scr.screen.min_s:
                if compiling is None or not compiling.is_alive():
                    break
        if compiling is not None:
            compiling.join()
            if failed:
                raise failed[0]
        k = scr.screen.scales  # each of the best draws from `k` starts, learning rates lr · 4^-r
        z0, _ = scr.pool.take(-(-s // k))
        lr = put(jnp.asarray(settings.learning_rate * SCALE_RATIO ** -(np.arange(s) % k), dtype))
        z0 = np.repeat(z0, k, axis=0)[:s]
        state = put(_init_at(put(jnp.asarray(z0, dtype) / half), scene, base.gains, lr, gamma=cfg.gamma, settings=key))
    best = dict(x=state.cand, v=jnp.full((s,), -jnp.inf, dtype), m=jnp.zeros((s,), dtype))
    best["o"] = jnp.full((s,), Outcome.TIMEOUT, jnp.int32)
    slot_v = np.full(s, -np.inf)  # the best value of each start's current climb (takeovers)
    share = 1.0 if scr is None or not scr.fresh_per_iteration else scr.screen.ascent_share
    t_begin, t_ascent = time.perf_counter(), 0.0  # the ascent's own seconds, for `share`
    rows: list[Any] = []
    wall = []
    it = 0
    while it < settings.iterations:
        if scr is not None and share < 1.0 and t_ascent > share * (time.perf_counter() - t_begin):
            if budget_s is not None and scr.batch_alone() >= budget_s:  # the screen alone this round
                break
            continue
        x = state.cand
        fresh = scr.draws(scr.fresh_per_iteration) if scr is not None and scr.fresh_per_iteration else None
        fine = None
        if proxy is not None:  # one forward batch: the candidates, then the fresh draws
            zs = np.asarray(half * x) if fresh is None else np.concatenate([np.asarray(half * x), fresh])
            v, o = forward(zs)
            fine = put((v[:s], o[:s]))
            if scr is not None and fresh is not None:
                scr.record(fresh, v[s:])
        elif scr is not None and fresh is not None:
            scr.record(fresh, forward(fresh)[0])
        t_step = time.perf_counter()
        state, aux = step(state, it, fine, lr)
        feasible = aux.feasible
        ok = feasible & jnp.isfinite(aux.value) & (aux.value > best["v"])
        best = dict(
            x=jnp.where(ok[:, None], x, best["x"]),
            v=jnp.where(ok, aux.value, best["v"]),
            m=jnp.where(ok, aux.margin, best["m"]),
            o=jnp.where(ok, aux.outcome, best["o"]),
        )
        rows.append((aux.value, aux.margin, feasible, aux.nonfinite))
        if scr is not None:  # the pool's best draws take over stalled and weaker starts
            value = np.where(np.asarray(feasible) & np.isfinite(np.asarray(aux.value)), np.asarray(aux.value), -np.inf)
            stalled = np.asarray(aux.restarted)
            slot_v = np.where(stalled, -np.inf, np.maximum(slot_v, value))
            take, src, rank, used = _takeovers(scr.pool, slot_v, stalled, scr.screen.scales)
            if take.any():
                z_new = np.zeros((s, len(PARAMS)))
                z_new[take] = scr.pool.z[src[take]]
                slot_v[take] = scr.pool.v[src[take]]
                scr.pool.take(used)
                lr_s = np.asarray(lr).copy()
                lr_s[take] = settings.learning_rate * SCALE_RATIO ** -rank[take]
                lr = put(jnp.asarray(lr_s, dtype))
                x_new, take_d = put(jnp.asarray(z_new, dtype) / half), put(jnp.asarray(take))
                state = _reseed(state, x_new, take_d, scene, base.gains, lr, gamma=cfg.gamma, settings=key)
        jax.block_until_ready((best["v"], state))
        t_ascent += time.perf_counter() - t_step
        wall.append(time.perf_counter() - t0)
        if on_iteration is not None:
            on_iteration(it, aux.value, feasible)
        it += 1
        if budget_s is not None and wall[-1] >= budget_s:
            break
    # on the host: a jnp.stack of thousands of rows compiles for minutes
    cols = [jnp.asarray(np.stack([np.asarray(r) for r in c])) for c in zip(*rows)]
    sw, sb, sn = (np.asarray(c) for c in zip(*scr.rows)) if scr is not None and scr.rows else (np.zeros(0),) * 3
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
        screen_wall_s=jnp.asarray(sw),
        screen_best=jnp.asarray(sb, dtype),
        screen_draws=jnp.asarray(sn, jnp.int32),
    )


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
    cfg: loop.Loop,
    settings: SearchSettings = SearchSettings(),
    *,
    budget_s: float,
    batch: int = 512,
    margin_band: tuple[float, float] | None = (0.0, 0.02),
    seed: int = 0,
) -> RandomTrace:
    """The baseline: uniform draws in the box, kept when their margin lies in ``margin_band``
    (free to compute: no rollout), evaluated forward in batches of ``batch`` until ``budget_s``
    (at least one batch).

    ``margin_band=None`` keeps every draw (plain uniform random search). Draws are made by
    :func:`draw_in_set` in rounds of 64·batch candidates until a batch of kept ones is full.
    """
    check_search_loop(cfg)
    if not (isinstance(batch, int) and batch >= 1):
        raise ValueError(f"batch must be an integer ≥ 1, got {batch!r}")
    if not budget_s > 0:
        raise ValueError(f"budget_s must be > 0, got {budget_s!r}")
    t0 = time.perf_counter()
    a_true = scene.camera.a
    key = jax.random.PRNGKey(seed)
    band = (-np.inf, np.inf) if margin_band is None else margin_band
    wall, rollouts, best = [], [], []
    best_v, best_z, best_m, n = -np.inf, np.zeros(len(PARAMS)), np.nan, 0
    while not wall or time.perf_counter() - t0 < budget_s:  # at least one batch, whatever the budget
        zb, key = draw_in_set(key, batch, a_true, settings, band=band, per_round=64 * batch)
        v, m, _ = evaluate(zb, plant, scene, base, cfg=cfg, settings=trace_key(settings))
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
    cfg: loop.Loop,
    horizon_factor: int = 10,
) -> loop.Result:
    """Roll the calibration ``z`` (10,) out again over ``horizon_factor`` × the horizon with the
    stop rule of ``cfg`` and the trajectory kept: does the worst point converge, and when?"""
    if not (isinstance(horizon_factor, int) and horizon_factor >= 1):
        raise ValueError(f"horizon_factor must be an integer ≥ 1, got {horizon_factor!r}")
    long = cfg.with_horizon(cfg.max_steps * horizon_factor, rollout=loop.Scan()).with_trajectory()
    trial = dataclasses.replace(base, calibration=calibration_of(jnp.asarray(z, scene.camera.a.dtype), scene.camera.a))
    return jax.jit(loop.run_trial)(plant, scene, trial, long)


def ranked_starts(res: SearchResult) -> list[dict]:
    """The starts of a search, worst first (a non-finite value last): each its ``value``,
    Theorem 1 ``margin``, ``outcome`` name, ``failed`` (the trial lost its features and froze
    there: its value is not a convergence error) and the point, one entry per name of :data:`PARAMS`."""
    value = np.asarray(res.value)
    order = np.argsort(-np.where(np.isfinite(value), value, -np.inf))
    return [
        dict(
            value=float(res.value[i]),
            margin=float(res.margin[i]),
            outcome=outcomes.NAMES[int(res.outcome[i])],
            failed=int(res.outcome[i]) != Outcome.TIMEOUT,
            **{name: float(res.z[i, j]) for j, name in enumerate(PARAMS)},
        )
        for i in order
    ]
