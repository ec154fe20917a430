"""The paper's law far from the goal, a law on the goal image's own error near it: the
``handover`` control law, its stop rule and its recipe (``docs/robustness.md``, "Precise and fast").

Far from the goal the twist is the paper's (eqs 9–10, :func:`jvs.control.laws.pose_control`): its
robustness to calibration error is global (Theorem 1). Near the goal the paper's features are at
their worst: F is undefined as T → 0, d(T) reads depth weakly and θ̂ has a dead zone
(``docs/estimation.md``). There the law hands over to a law on the error that the goal image
itself defines, ``e = s − s*`` (px), with the interaction matrix L̂ at the *goal image's*
features, normalised by ``a_est`` and at an assumed depth Ẑ (a constant of the trial):

* ``rotation: image``: ``(v, ω) = −λ L̂⁺ e``, classic IBVS (Chaumette & Hutchinson 2006, eqs 3–5)
  at the desired features: at the exact calibration and the true depths its least squares
  reach the Cramér–Rao bound of the image; at the recipe's constant Ẑ they are 3–6× the bound,
  about 2× in spread and the rest a bias of the wrong depths (docs/estimation.md); and L̂
  reads the image's weakest mode, a rotation about the target with the translation that keeps
  the target in place, through the perspective terms of the interaction matrix, which a wrong
  ``a_est`` scales: with the paper's set 1 (focal length
  5× off, principal point 100 px off) that mode's rate is 0.03λ (docs/robustness.md).
* ``rotation: h_inf`` (default): the same, plus ``ω −= k_rot vee((M − Mᵀ)/2)`` with
  ``M = a_est⁻¹ H∞ a_est`` from the loop's estimate (:func:`rotation_signal`): the skew part of M
  is ``sin θ μ`` at the exact calibration and ``B(Ã) θu`` to first order otherwise, linear in
  H∞'s noise at θ = 0 (where θ̂ = arccos((tr M − 1)/2) has a dead zone), and H∞ sees rotation
  alone, whatever the translation. It gives the weak mode a rate of its own (the linearised
  loop's slowest rate with set 1's calibration: 1.4 /s at λ = 3.5 /s and k_rot = 0.5 /s,
  against 0.06 /s without); one frame's H∞ is about ten times noisier than the image's least
  squares (docs/estimation.md), so k_rot is small.

The image's fixed point is s = s*, the goal pose, whatever ``a_est`` and Ẑ, and H∞'s is R = I
there too: a calibration error changes the path and the rates, not where the loop ends. ``features: edges`` adds one row
per edge sample, its distance (px) to the goal image's fitted line (the component a line tracker
measures), to the corners' 2N rows; a corner's rows are ``K L(m, Ẑ)`` with ``K = a_est[:2, :2]``
and m its ``a_est``-normalised goal position, an edge sample's ``nᵀ K L(m, Ẑ)`` with n its goal
line's unit normal: every row in pixels, so the least squares weigh every pixel alike.

The blend: with ε the RMS corner error ‖s − s*‖/√N (px), the twist is
``(1 − w) ξ_paper + w ξ_near``, ``w = clip((near_px + blend_px − ε) / blend_px, 0, 1)``: a
function of the current image alone; nothing is carried between frames. Near the goal the gains'
``λ dt`` per step average the pixel noise through the motion itself: the pose is a first-order
filter of each frame's step, its steady spread ``√(λ dt / 2)`` times one frame's.

The stop rule (:class:`HandoverStop`): the corner error ‖s − s*‖ below a multiple of its noise
floor, held for long enough that the weak mode, which the corner error cannot see, has settled
too (optionally also the rotation signal below a multiple of its own floor).

The controller reads pixels (the current and the goal image), ``a_est`` and its gains; the true
pose never (``tests/test_handover.py`` runs it with a NaN-poisoned truth).
"""

from __future__ import annotations

import dataclasses
import math
from typing import ClassVar

import jax
import jax.numpy as jnp
import numpy as np

from jvs.control import laws as control
from jvs.control import stopping
from jvs.geometry import lie
from jvs.geometry.camera import Measurement
from jvs.vision import epipolar
from jvs.vision.epipolar import Context, Estimate

#: Feature sets of the near law: the corners' 2-D errors, or those plus each edge sample's
#: distance to its goal line.
FEATURES = ("corners", "edges")
#: Where the near law takes its rotation from: H∞ (the skew part of ``a_est⁻¹ H∞ a_est``, the
#: translation from the image), or the image (IBVS).
ROTATIONS = ("h_inf", "image")


def _check_positive(values: dict) -> None:
    for name, v in values.items():
        if (
            isinstance(v, bool)
            or not isinstance(v, (int, float, np.integer, np.floating))
            or not (math.isfinite(v) and v > 0)
        ):
            raise ValueError(f"{name} must be a finite number > 0, got {v!r}")


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class HandoverGains:
    """Gains of the ``handover`` law.

    Attributes:
      k_omega: () rad/s per unit of ``sin θ``: the paper's law far from the goal (eq 9).
      k_v: () m/s per pixel of d(T): the paper's law far from the goal (eq 10).
      k: () rate λ (1/s) of the near law's image error.
      k_rot: () rate (1/s) of the near law's rotation from H∞ (``rotation: h_inf``).
      z_goal: () assumed depth Ẑ (m) of every goal feature, goal camera frame.
      near_px: () RMS corner error ε (px) below which the near law alone commands.
      blend_px: () width (px) of the blend: beyond ``near_px + blend_px`` the paper's law alone.
      features: static; "corners" or "edges" (corners plus edge samples' distances to their lines).
      rotation: static; "h_inf" or "image" (see the module docstring).
    """

    k_omega: jax.Array
    k_v: jax.Array
    k: jax.Array
    k_rot: jax.Array
    z_goal: jax.Array
    near_px: jax.Array
    blend_px: jax.Array
    features: str = dataclasses.field(default="edges", metadata=dict(static=True))
    rotation: str = dataclasses.field(default="h_inf", metadata=dict(static=True))

    def __post_init__(self):
        if self.features not in FEATURES:
            raise ValueError(f"features must be one of {FEATURES}, got {self.features!r}")
        if self.rotation not in ROTATIONS:
            raise ValueError(f"rotation must be one of {ROTATIONS}, got {self.rotation!r}")

    @staticmethod
    def default(dtype=jnp.float32, features: str = "edges", rotation: str = "h_inf") -> HandoverGains:
        return HandoverGains.create(dtype=dtype, features=features, rotation=rotation)

    @staticmethod
    def create(
        k_omega: float = 2.0,
        k_v: float = 3e-4,
        k: float = 3.5,
        k_rot: float = 0.5,
        z_goal: float = 0.5,
        near_px: float = 20.0,
        blend_px: float = 10.0,
        features: str = "edges",
        rotation: str = "h_inf",
        dtype=jnp.float32,
    ) -> HandoverGains:
        """Gains from plain numbers, each checked (API boundary): finite and > 0.

        Raises:
          ValueError: naming the field and the value.
        """
        values = dict(k_omega=k_omega, k_v=k_v, k=k, k_rot=k_rot, z_goal=z_goal, near_px=near_px, blend_px=blend_px)
        _check_positive(values)
        arrays = {name: jnp.asarray(v, dtype) for name, v in values.items()}
        return HandoverGains(**arrays, features=features, rotation=rotation)


# --------------------------------------------------------------------------- the goal image's error


def _pixel_interaction(k2: jax.Array, m: jax.Array, z) -> jax.Array:
    """(N, 2, 6) pixel-space interaction ``K L(m, z)`` of normalised points m (N, 2) at depth(s)
    z, for the camera twist (v, ω) (Chaumette & Hutchinson 2006, eq 11)."""
    return jnp.einsum("ij,njk->nik", k2, control.interaction_matrix(m, z).reshape(-1, 2, 6))


def _normalised(ctx: Context, pixels: jax.Array) -> jax.Array:
    """(..., 2) pixels → (..., 2) ``a_est``-normalised coordinates."""
    a_inv = ctx.a_est_inv
    return pixels @ a_inv[:2, :2].T + a_inv[:2, 2]


def goal_lines(goal: Measurement) -> jax.Array:
    """(E, 3) total-least-squares lines of the goal image's edges (pixels, unit normals)."""
    return jax.vmap(epipolar.fit_line)(goal.edge_samples)


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class NearLaw:
    """The near law's constants of a trial, from the goal image, ``a_est`` and Ẑ alone
    (:func:`prepare`; the loop computes them once, into ``ctx.law_data``).

    Attributes:
      pinv: (6, M) ``L̂⁺ = (L̂ᵀL̂)⁻¹L̂ᵀ``, the least squares of the goal image's interaction L̂
        (full column rank for ≥ 3 non-collinear points); rows (v, ω) of the camera twist.
      lines: (E, 3) the goal image's edge lines (pixels, unit normals), or None for "corners".
    """

    pinv: jax.Array
    lines: jax.Array | None


def goal_interaction(ctx: Context, z_goal, features: str = "edges") -> tuple[jax.Array, jax.Array | None]:
    """The interaction L̂ (px per unit twist) of the goal image's features, and its edge lines.

    Args:
      ctx: the trial's context (``a_est``, the goal image).
      z_goal: () assumed depth Ẑ (m) of every goal feature (L̂'s translation columns scale as 1/Ẑ),
        or (N + E·S,) one per corner and then per edge sample (analysis: the true depths).
      features: "corners" or "edges".

    Returns:
      ``(l_hat, lines)``: (M, 6), columns (v, ω) of the camera twist, M = 2N for "corners",
      2N + E·S for "edges" (N corners, E edges of S samples); and the (E, 3) goal lines
      (:func:`goal_lines`), None for "corners" or a target without edges.
    """
    k2 = ctx.a_est[:2, :2]
    corners, goal_pts = ctx.goal.corners, ctx.goal.edge_samples  # (N, 2), (E, S, 2)
    n, (n_e, n_s) = corners.shape[0], goal_pts.shape[:2]
    z = jnp.broadcast_to(z_goal, (n + n_e * n_s,))
    l_hat = _pixel_interaction(k2, _normalised(ctx, corners), z[:n]).reshape(-1, 6)
    if features != "edges" or n_e == 0:
        return l_hat, None
    lines = goal_lines(ctx.goal)  # (E, 3), ‖l[:2]‖ = 1
    l_pts = _pixel_interaction(k2, _normalised(ctx, goal_pts.reshape(-1, 2)), z[n:]).reshape(n_e, n_s, 2, 6)
    rows = jnp.einsum("ek,eskc->esc", lines[:, :2], l_pts)
    return jnp.concatenate([l_hat, rows.reshape(-1, 6)]), lines


def feature_error(ctx: Context, current: Measurement, lines: jax.Array | None) -> jax.Array:
    """(M,) the error e (px) of the current image against the goal image: the corners'
    ``s − s*`` (2N,), then with ``lines`` (E, 3) each edge sample's distance to its goal line."""
    e = (current.corners - ctx.goal.corners).reshape(-1)
    if lines is None:
        return e
    pts = current.edge_samples  # n·p + c of every sample p against its line's (n, c), as multiply-adds
    dist = pts[..., 0] * lines[:, None, 0] + pts[..., 1] * lines[:, None, 1] + lines[:, None, 2]
    return jnp.concatenate([e, dist.reshape(-1)])


def error_and_interaction(
    ctx: Context, current: Measurement, z_goal, features: str = "edges"
) -> tuple[jax.Array, jax.Array]:
    """The feature error e (px) against the goal image (:func:`feature_error`) and its
    interaction L̂ at the goal image (:func:`goal_interaction`): (M,) and (M, 6)."""
    l_hat, lines = goal_interaction(ctx, z_goal, features)
    return feature_error(ctx, current, lines), l_hat


def prepare(gains: HandoverGains, ctx: Context) -> NearLaw:
    """The near law's per-trial constants (:class:`NearLaw`): L̂⁺ by the normal equations."""
    l_hat, lines = goal_interaction(ctx, gains.z_goal, gains.features)
    return NearLaw(pinv=jnp.linalg.solve(l_hat.T @ l_hat, l_hat.T), lines=lines)


def rms_corner_error(ctx: Context, current: Measurement) -> jax.Array:
    """() ε = ‖s − s*‖/√N: the RMS distance (px) of the current corners from the goal's."""
    n = ctx.goal.corners.shape[0]
    return stopping.feature_error_px(ctx, current) / jnp.sqrt(jnp.asarray(n, ctx.goal.corners.dtype))


def near_weight(gains: HandoverGains, ctx: Context, current: Measurement) -> jax.Array:
    """() w ∈ [0, 1], the near law's share of the twist: 1 for ε ≤ near_px, 0 beyond
    near_px + blend_px, linear between."""
    eps = rms_corner_error(ctx, current)
    return jnp.clip((gains.near_px + gains.blend_px - eps) / gains.blend_px, 0.0, 1.0)


def rotation_signal(ctx: Context, est: Estimate) -> jax.Array:
    """(3,) ``vee((M − Mᵀ)/2)`` of ``M = a_est⁻¹ H∞ a_est``: ``sin θ μ`` at the exact
    calibration, ``B(Ã) θu`` to first order otherwise (B(I) = I); linear in H∞'s noise at θ = 0."""
    m = ctx.a_est_inv @ est.h_inf @ ctx.a_est
    return 0.5 * jnp.stack([m[2, 1] - m[1, 2], m[0, 2] - m[2, 0], m[1, 0] - m[0, 1]])


def near_control(gains: HandoverGains, ctx: Context, current: Measurement, est: Estimate) -> jax.Array:
    """(6,) the near law's body twist ``(ω, v)``: ``(v, ω) = −λ L̂⁺ e``, and with ``rotation: h_inf``
    also ``ω −= k_rot vee((M − Mᵀ)/2)`` (see the module docstring)."""
    near = ctx.law_data if isinstance(ctx.law_data, NearLaw) else prepare(gains, ctx)
    xi = near.pinv @ feature_error(ctx, current, near.lines)  # (v, ω) = L̂⁺ e
    omega = -gains.k * xi[3:]
    if gains.rotation == "h_inf":
        omega = omega - gains.k_rot * rotation_signal(ctx, est)
    return jnp.concatenate([omega, -gains.k * xi[:3]])


def handover_control(gains: HandoverGains, ctx: Context, current: Measurement, est: Estimate) -> jax.Array:
    """The paper's law far from the goal, blended into the near law on the goal image's error.

    Args:
      gains: :class:`HandoverGains`.
      ctx: the trial's context (``a_est``, the goal image).
      current: the current image.
      est: the relative-orientation estimate (pixels and ``a_est`` only).

    Returns:
      (6,) commanded body twist ``(ω, v)`` of the tool frame.
    """
    far = control.pose_control(control.Gains(gains.k_omega, gains.k_v), ctx, current, est)  # eqs 9–10
    w = near_weight(gains, ctx, current)
    return (1.0 - w) * far + w * near_control(gains, ctx, current, est)


# --------------------------------------------------------------------------- the stop rule


@dataclasses.dataclass(frozen=True)
class HandoverStop:
    """Stop when the goal image's corner error ``‖s − s*‖`` (stacked, px) is below
    ``max(px, factor · √(2N) σ_pair)`` and, with ``floor_samples`` > 0, the rotation signal
    ``ρ = ‖vee((M − Mᵀ)/2)‖`` (:func:`rotation_signal`) is below
    ``max(sin(theta_deg), rotation_factor · ρ₀)``, on ``hold`` frames in a row.

    Floors, from the goal image alone: ``√(2N) σ_pair`` is ‖s − s*‖'s RMS at the goal under pixel
    noise (2N coordinates), σ_pair the noise of a current image (the mean of ``frames`` frames)
    minus the goal image, ``σ̂ √(goal_frames (1/frames + 1/goal_frames))`` with σ̂ the goal
    image's line-fit noise (:func:`jvs.control.stopping.noise_floor`'s convention); ρ₀ is ρ's RMS over
    ``floor_samples`` synthetic goal frames (the goal image plus white noise of σ_pair) through
    the trial's own estimator, times the smoother's ``√variance_scale``.

    The corner error is blind to the image's weakest mode, a rotation about the target (which
    moves its image least); one frame's ρ sees it, but at σ = 0.5 px its noise is about as large
    as the 0.3° a trial must reach, and a rule that asks every one of ``hold`` frames to pass
    cannot average that away. So the defaults let ``hold`` do it: 100 frames (4 s at 40 ms) are
    about four time constants of the hand-over's slowest mode (its linearised rate is ≥ 1.4 /s
    with the paper's three calibrations, docs/robustness.md), and the rotation condition is off.

    Attributes:
      px: the lowest corner-error threshold (px): the rule noise-free.
      factor: k > 0, the multiple of the corner error's floor.
      rotation_factor: k_ρ > 0, the multiple of ρ₀.
      theta_deg: the lowest ρ threshold (ρ is ``sin θ`` at the exact calibration; degrees).
      floor_samples: K ≥ 0 synthetic frames for ρ₀ (static); 0 (default): no rotation condition.
      hold: consecutive steps the rule must hold.
    """

    kind: ClassVar[str] = "handover"
    px: float = 6.0
    factor: float = 2.5
    rotation_factor: float = 3.0
    theta_deg: float = 0.05
    floor_samples: int = 0
    hold: int = 100

    @property
    def reads_estimate(self) -> bool:
        """Its ρ test reads the trial's estimate when it has a floor (``floor_samples`` > 0)."""
        return self.floor_samples > 0

    def __post_init__(self):
        def is_int(v):
            return isinstance(v, (int, np.integer)) and not isinstance(v, bool)

        stopping.check_fields(
            self,
            (
                ("px", lambda v: v >= 0, "≥ 0"),
                ("factor", lambda v: v > 0, "> 0"),
                ("rotation_factor", lambda v: v > 0, "> 0"),
                ("theta_deg", lambda v: 0 <= v <= 90, "in [0, 90]"),
                ("floor_samples", lambda v: is_int(v) and v >= 0, "an integer ≥ 0"),
                ("hold", lambda v: is_int(v) and v >= 1, "an integer ≥ 1"),
            ),
        )

    @staticmethod
    def pair_noise_px(floor: stopping.NoiseFloor, frames: int = 1) -> jax.Array:
        """() σ_pair (px): the noise of a current image (a mean of ``frames``) minus the goal image."""
        return floor.ctx.noise_px * float(np.sqrt(floor.goal_frames * (1.0 / frames + 1.0 / floor.goal_frames)))

    def describe(self) -> str:
        """The rule in words, for reports."""
        rot = (
            f" and the rotation signal below {self.rotation_factor:g} times its floor (at least {self.theta_deg:g}°)"
            if self.floor_samples > 0
            else ""
        )
        return (
            f"stop when ‖s − s*‖ < {self.factor:g} times its noise floor (at least {self.px:g} px){rot}, "
            f"held {self.hold} frames"
        )

    def floors(self, floor: stopping.NoiseFloor, frames: int = 1) -> tuple[jax.Array, jax.Array]:
        """``(e₀, ρ₀)``: ‖s − s*‖'s RMS ``√(2N) σ_pair`` (px) and ρ's RMS over the synthetic goal
        frames (0 with ``floor_samples`` 0 or without an estimator)."""
        sigma = self.pair_noise_px(floor, frames)
        e0 = float(np.sqrt(2.0 * floor.n_corners)) * sigma
        if self.floor_samples == 0 or floor.estimator is None:
            return e0, jnp.zeros_like(e0)
        ctx, goal, estimator = floor.ctx, floor.ctx.goal, floor.estimator

        def rho_of(key):
            k1, k2, k3 = jax.random.split(key, 3)
            frame = Measurement(
                goal.corners + sigma * jax.random.normal(k1, goal.corners.shape, goal.corners.dtype),
                goal.edge_samples + sigma * jax.random.normal(k2, goal.edge_samples.shape, goal.corners.dtype),
                goal.valid,
            )
            est = estimator.estimate(ctx, frame, k3)
            return jnp.where(est.ok, jnp.sum(rotation_signal(ctx, est) ** 2), 0.0)

        keys = jax.random.split(jax.random.fold_in(floor.key, 0x0F1A7), self.floor_samples)
        # a smoother averages: its variance factor at a standstill scales the single-frame floor
        return e0, float(np.sqrt(floor.variance_scale)) * jnp.sqrt(jnp.mean(jax.vmap(rho_of)(keys)))

    def thresholds(self, floor: stopping.NoiseFloor, frames: int = 1) -> stopping.StopThresholds:
        dtype = floor.ctx.a_est.dtype
        e0, rho0 = self.floors(floor, frames)
        rho_min = jnp.sin(jnp.deg2rad(jnp.asarray(self.theta_deg, dtype)))
        return stopping.StopThresholds(
            jnp.zeros((), dtype),
            jnp.maximum(rho_min, self.rotation_factor * rho0),
            jnp.maximum(jnp.asarray(self.px, dtype), self.factor * e0),
        )

    def check(self, thr: stopping.StopThresholds, ctx: Context, current: Measurement, est: Estimate):
        err = stopping.feature_error_px(ctx, current)
        holds = err < thr.feature_px
        if self.floor_samples > 0:
            holds = holds & (lie.safe_norm(rotation_signal(ctx, est)) < thr.theta)
        return holds, err


stopping.register(HandoverStop, ("px", "factor", "rotation_factor", "theta_deg"))
stopping.STOP_RULES[HandoverStop.kind] = HandoverStop


# --------------------------------------------------------------------------- registry


control.LAWS["handover"] = control.Law(
    handover_control,
    HandoverGains,
    HandoverGains.default,
    stop=HandoverStop(),
    check_target=control.require_three_points,
    prepare=prepare,
)
