"""Control laws as pure functions ``law(gains, ctx, current, est) -> twist`` (paper eqs 9–10).

Every law has that one signature (single example): ``gains`` its own parameter pytree, ``ctx``
the trial's :class:`jvs.epipolar.Context` (``a_est``, the goal image), ``current`` the current
image's measurement and ``est`` the estimator's :class:`jvs.epipolar.Estimate`. :data:`LAWS` lists
them by name; a new law is one function plus one line there.

The commanded twist ``(ω_r, v_r)`` is a body twist of the frame the controller believes is the
camera, i.e. the robot's tool frame; the true camera moves by ``Ad(R̃, T̃)`` of it (eq 11).

Frames of eq 10. ``Ṫ = R v`` for a body velocity ``v`` (``docs/conventions.md``), so driving
``T → 0`` needs ``v ∝ −RᵀT``: the direction to the goal *in the current camera frame*, which the
current image's epipole gives (``t_current = ÃRᵀT/‖ÃRᵀT‖``). That is the default. Eq 10 as
printed uses ``ÃT/‖ÃT‖`` — a direction in the *target* frame, from the target image's epipole —
as a body velocity (``literal=True``). The two agree when R = I; for a rotated start the literal
law first moves off at the angle between T and RᵀT, and its Lyapunov cross term ``Tᵀ R R̃ Ã T``
is no longer sign-definite (see ``docs/control.md``).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp

from jvs import stability
from jvs.camera import Measurement
from jvs.epipolar import Context, Estimate


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class Gains:
    """Gains of eqs 9–10 (the paper's are 1; these make the units explicit).

    Attributes:
      k_omega: () rad/s per unit of ``sin θ``.
      k_v: () m/s per pixel of d(T).
      literal: static; use eq 10 as printed (target-frame direction) instead of the
        frame-consistent current-frame direction.
    """

    k_omega: jax.Array
    k_v: jax.Array
    literal: bool = dataclasses.field(default=False, metadata=dict(static=True))

    @staticmethod
    def default(dtype=jnp.float32, literal: bool = False) -> Gains:
        return Gains(jnp.asarray(2.0, dtype), jnp.asarray(3e-4, dtype), literal)


def pose_control(gains: Gains, ctx: Context, current: Measurement, est: Estimate) -> jax.Array:
    """Taylor–Ostrowski pose control.

    Args:
      gains: the gains.
      ctx, current: the trial's context and the current image (unused: the law reads the estimate).
      est: the relative-orientation estimate (pixels and ``a_est`` only).

    Returns:
      (6,) commanded body twist ``(ω_r, v_r)`` of the tool frame.
    """
    omega = -gains.k_omega * jnp.sin(est.theta) * est.axis  # eq 9
    direction = est.t_target if gains.literal else est.t_current
    v = -gains.k_v * est.d * direction  # eq 10
    return jnp.concatenate([omega, v])


# --------------------------------------------------------------------------- classic image-based visual servoing

INTERACTIONS = ("desired", "current", "mean")


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class IBVSGains:
    """Classic image-based visual servoing (Espiau, Chaumette & Rives 1992), for comparison.

    Attributes:
      k: () rate λ of the feature error (1/s).
      z_goal: () the depth the controller assumes for every feature (m): IBVS needs one, the
        Taylor–Ostrowski law does not.
      interaction: static; the interaction matrix at the "desired" features, the "current" ones,
        or their "mean" (Malis 2004), all at depth ``z_goal``.
    """

    k: jax.Array
    z_goal: jax.Array
    interaction: str = dataclasses.field(default="mean", metadata=dict(static=True))

    def __post_init__(self):
        if self.interaction not in INTERACTIONS:
            raise ValueError(f"interaction must be one of {INTERACTIONS}, got {self.interaction!r}")

    @staticmethod
    def default(dtype=jnp.float32, z_goal: float = 0.5) -> IBVSGains:
        return IBVSGains(jnp.asarray(1.0, dtype), jnp.asarray(z_goal, dtype))


def _interaction_matrix(m: jax.Array, z) -> jax.Array:
    """(2N, 6) image Jacobian of normalised points ``m`` (N, 2) at depth ``z`` for twist (v, ω)."""
    x, y = m[:, 0], m[:, 1]
    zero, one = jnp.zeros_like(x), jnp.ones_like(x)
    inv_z = one / z
    row_u = jnp.stack([-inv_z, zero, x * inv_z, x * y, -(1 + x * x), y], axis=1)
    row_v = jnp.stack([zero, -inv_z, y * inv_z, 1 + y * y, -x * y, -x], axis=1)
    return jnp.stack([row_u, row_v], axis=1).reshape(-1, 6)


def ibvs_control(gains: IBVSGains, ctx: Context, current: Measurement, est: Estimate) -> jax.Array:
    """``(v, ω) = −λ L⁺ (s − s*)`` on the corners, normalised by ``a_est``.

    Args:
      gains: IBVS gains.
      ctx: the trial's context: ``a_est⁻¹`` (affine: last row (0, 0, 1)) and the goal image's
        corners (the desired features s*).
      current: the current image; its (N, 2) corners are s.
      est: unused (IBVS needs no pose estimate).

    Returns:
      (6,) commanded body twist ``(ω, v)`` of the tool frame (jvs order: angular first).
    """
    a_inv = ctx.a_est_inv
    s = current.corners @ a_inv[:2, :2].T + a_inv[:2, 2]
    s_star = ctx.goal.corners @ a_inv[:2, :2].T + a_inv[:2, 2]
    if gains.interaction == "desired":
        lmat = _interaction_matrix(s_star, gains.z_goal)
    elif gains.interaction == "current":
        lmat = _interaction_matrix(s, gains.z_goal)
    else:
        lmat = 0.5 * (_interaction_matrix(s, gains.z_goal) + _interaction_matrix(s_star, gains.z_goal))
    err = (s - s_star).reshape(-1)
    # L⁺ e by the normal equations (L has full column rank for ≥ 3 non-collinear points).
    xi = -gains.k * jnp.linalg.solve(lmat.T @ lmat, lmat.T @ err)  # (v, ω)
    return jnp.concatenate([xi[3:], xi[:3]])


# --------------------------------------------------------------------------- registry


def _pose_gamma_bound(gains: Gains, a_true, a_est, r_tilde, t_tilde, points_goal) -> jax.Array:
    return stability.gamma_bound(a_true, a_est, r_tilde, t_tilde, points_goal, gains.k_omega, gains.k_v)


class Law(NamedTuple):
    """A control law: ``command(gains, ctx, current, est) -> (6,) twist`` on a single example.

    Attributes:
      command: the law.
      gains_type: the pytree type of its gains (checked when a trial is traced).
      default_gains: ``default_gains(dtype) -> gains``.
      gamma_bound: optional ``(gains, a_true, a_est, r_tilde, t_tilde, points_goal) -> ()``, the
        eq 14 bound on γ for this law; None where the law has no such theory (NaN in sweeps).
    """

    command: Callable[[Any, Context, Measurement, Estimate], jax.Array]
    gains_type: type
    default_gains: Callable[..., Any]
    gamma_bound: Callable[..., jax.Array] | None = None


#: Name → law. A new law is one function of the signature above plus one line here.
LAWS: dict[str, Law] = {
    "taylor_ostrowski": Law(pose_control, Gains, Gains.default, _pose_gamma_bound),
    "ibvs": Law(ibvs_control, IBVSGains, IBVSGains.default),
}
