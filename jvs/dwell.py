"""Look-and-move near the goal: average the pixels of frames taken at rest (issue 12).

One frame cannot resolve the goal better than d(T)'s noise floor (≈ 6–7 mm of tool translation
at σ = 0.5 px with the default target, docs/robustness.md), and a filter that carries the
estimate forward by the commanded twist is biased under a large intrinsics error (it must predict
with ``a_est`` in place of the unknown A, :mod:`jvs.filtering`). At rest no prediction is needed:
the camera sees the same scene frame after frame, so the *mean* of K frames' corners and edge
samples is one measurement with noise σ/√K, exactly, and the estimator run on it has d(T)'s floor
at σ/√K.

So once the per-frame stop rule holds (the tool is within one frame's resolution of the goal), the
loop switches to a cycle of ``K + m − 1`` steps:

* **look**: K frames with a zero twist, their pixels summed (:func:`add`);
* on the K-th frame the estimator runs on the mean (:func:`mean`): if the stop rule holds with the
  thresholds of an average of K frames, the trial has converged; otherwise the paper's law
  (eq 10) is evaluated once on that estimate and
* **move**: its twist is held for m steps (a step of ``k m dt`` of the way: ``k_ω m dt`` of θ̂,
  which Theorem 1's margin must tolerate as a gain), then the next look begins.

With ``levels`` L > 1 the looks grow as the tool closes in: level j looks for ``K gʲ`` frames
(g = ``growth``), whose floor is ``g^(−j/2)`` of the first's (as long as the goal image's own
noise does not dominate, ``LoopConfig.goal_frames``). When a look's mean meets the stop rule of
its level below the last, the tool does not move (an estimate at the floor is noise) and the next
look is one level longer; only the last level's rule stops the trial. Short looks bring the tool
from the per-frame rule's reach (5–25 mm at σ = 0.5 px) to a few mm, long ones finish, so the
long looks are few (:func:`frames_of`, :func:`next_phase`).

How far a move of the paper's ``v = −k_v d t̂`` goes depends on the direction: d(T) changes by a
few px per mm of depth and several times that laterally. With ``adapt`` the translation's length
is set by a secant step on the signed parallax ``s = d · t_target`` (``t_target`` is in the goal
camera's frame, which does not move): the last move covered the share
``f = 1 − (s_now · s_prev)/|s_prev|²`` of the way (above 1 if it overshot, which turns
``t_target`` around), and the next one is scaled by ``aim / f`` (clipped), so that it covers about
``aim`` of what is left (:func:`adapt`).

Assumes what the ideal camera model has: noise independent from frame to frame (a real tracker's
frame-to-frame correlated error averages less) and a plant that is at rest when commanded zero
(the kinematic plant; an arm's lag shows as the first frames of a look still moving).

Nothing here reads the true pose. Single example; batch with ``jax.vmap``.
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp

from jvs import camera as cam

SERVO = -1
"""``Look.phase`` before the endgame: every frame is estimated and commanded, as in the paper."""


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class Look:
    """The look-and-move state of one trial.

    Attributes:
      phase: () int32, :data:`SERVO` before the endgame, else the step within the cycle:
        ``[0, K)`` look (``K − 1`` the estimate and the move's first step), ``[K, K + m − 1)``
        move.
      corners_sum: (N, 2) the sum of this look's corners so far (px).
      edges_sum: (E, S, 2) the sum of this look's edge samples so far (px).
      valid: () bool, every frame of this look was valid.
      twist: (6,) the twist held while moving (the law's, from the mean of the last look).
      s_prev: (3,) the signed parallax ``d · t_target`` of the last look's mean (px).
      v_gain: () the multiplier of the law's translation in the moves (:func:`adapt`).
      level: () int32, the look length's level j (``K gʲ`` frames, :func:`frames_of`).
    """

    phase: jax.Array
    corners_sum: jax.Array
    edges_sum: jax.Array
    valid: jax.Array
    twist: jax.Array
    s_prev: jax.Array
    v_gain: jax.Array
    level: jax.Array

    @staticmethod
    def empty(n_corners: int, edge_shape: tuple[int, int], dtype) -> Look:
        return Look(
            phase=jnp.int32(SERVO),
            corners_sum=jnp.zeros((n_corners, 2), dtype),
            edges_sum=jnp.zeros(tuple(edge_shape) + (2,), dtype),
            valid=jnp.array(True),
            twist=jnp.zeros(6, dtype),
            s_prev=jnp.zeros(3, dtype),
            v_gain=jnp.ones((), dtype),
            level=jnp.int32(0),
        )


def add(look: Look, meas: cam.Measurement) -> Look:
    """``look`` with one more frame in its sums (the sums restart at phase 0)."""
    first = look.phase <= 0
    return dataclasses.replace(
        look,
        corners_sum=jnp.where(first, 0.0, look.corners_sum) + meas.corners,
        edges_sum=jnp.where(first, 0.0, look.edges_sum) + meas.edge_samples,
        valid=jnp.where(first, True, look.valid) & meas.valid,
    )


def mean(look: Look, frames) -> cam.Measurement:
    """The mean of a complete look of ``frames`` (int or () int array) frames as one measurement."""
    n = jnp.asarray(frames, look.corners_sum.dtype)
    return cam.Measurement(look.corners_sum / n, look.edges_sum / n, look.valid)


def level_frames(frames: int, levels: int, growth: int) -> tuple[int, ...]:
    """The look length of each level: ``frames · growthʲ`` for j < ``levels``."""
    return tuple(frames * growth**j for j in range(levels))


def frames_of(level: jax.Array, frames: int, levels: int, growth: int) -> jax.Array:
    """() int32, the look length at ``level`` (:func:`level_frames`)."""
    return jnp.asarray(level_frames(frames, levels, growth), jnp.int32)[level]


def next_phase(phase: jax.Array, enter: jax.Array, frames, move_steps: int, skip_move=False) -> jax.Array:
    """The phase of the next step: :data:`SERVO` until ``enter``, then the look-and-move cycle of
    ``frames`` (int or () int array) looks; ``skip_move`` starts the next look at once."""
    cycle = frames + move_steps - 1
    cycling = jnp.where(skip_move, 0, (phase + 1) % cycle)
    return jnp.where(phase == SERVO, jnp.where(enter, 0, SERVO), cycling).astype(jnp.int32)


def adapt(look: Look, d: jax.Array, t_target: jax.Array, aim: float = 0.8) -> tuple[jax.Array, jax.Array]:
    """The next move's translation multiplier and this look's signed parallax (a secant step).

    Args:
      look: the state before this look's estimate (``s_prev``, ``v_gain`` of the last one).
      d: () this look's d(T) (px); t_target: (3,) its unit ``ÃT/‖ÃT‖`` (goal camera frame).
      aim: the share of the remaining way the next move should cover.

    Returns:
      ``(v_gain, s)``: the multiplier (in [1/4, 8]) and ``s = d · t_target``. The first look of a
      trial (``s_prev`` zero) keeps the multiplier.
    """
    s = d * t_target
    prev_sq = jnp.sum(look.s_prev**2)
    has_prev = prev_sq > 0
    covered = 1.0 - jnp.sum(s * look.s_prev) / jnp.where(has_prev, prev_sq, 1.0)
    gain = look.v_gain * aim / jnp.clip(covered, 0.25, 2.0)
    return jnp.where(has_prev, jnp.clip(gain, 0.25, 8.0), look.v_gain), s
