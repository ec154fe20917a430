"""Stop rules: when has a trial converged, judged from what the controller sees.

A rule reads the current image, the goal image, ``a_est`` and the estimate, never the true pose.
Each rule is a frozen pytree dataclass: its thresholds are leaves (changing one does not
recompile a jitted rollout), its structure (``hold``, ``floor_samples``) is static. A rule has
two methods, both on a single trial:

* ``thresholds(floor, frames) -> StopThresholds``, once per trial (and once per look length of
  an endgame that averages ``frames`` frames), from the :class:`NoiseFloor` the loop measures
  from the goal image alone;
* ``check(thr, ctx, current, est) -> (holds, residual)``: whether the rule holds on this step's
  image and estimate, and the residual (px) it tests (the trial's ``d_final``);
* ``describe() -> str``: the rule in words, for reports.

The loop stops a trial once a rule has held on ``hold`` consecutive steps. Rules:

* :class:`PoseStop`: the paper's rule, d(T) below a threshold (section 3), and here also the
  estimated θ below one (d(T) is blind to rotation);
* :class:`NoiseAwareStop`: the same with thresholds no lower than ``factor`` times their noise
  floors (a fixed threshold below d(T)'s floor never fires);
* :class:`FeatureStop`: ViSP's and the toolboxes' rule for image-based laws, ‖s − s*‖ (px);
* :class:`NeverStop`: runs to the horizon (fixed-horizon gradients), reporting another rule's
  residual.

Adding a rule: a frozen dataclass with ``thresholds``, ``check`` and a ``hold`` (``describe``
optional: reports name the class without it), registered with
:func:`register` and named in :data:`STOP_RULES` (configs then select it by ``kind``).
"""

from __future__ import annotations

import dataclasses
from typing import Any, ClassVar, NamedTuple, Protocol

import jax
import jax.numpy as jnp
import numpy as np

from jvs.geometry import camera as cam
from jvs.geometry import lie
from jvs.vision.epipolar import Context, Estimate, Estimator


class StopThresholds(NamedTuple):
    """The thresholds a rule tests, as arrays of the trial's dtype.

    Attributes:
      d_px: () d(T) threshold (px).
      theta: () estimated-θ threshold (rad).
      feature_px: () threshold of the feature error ‖s − s*‖ (px, the stacked corners).
    """

    d_px: jax.Array
    theta: jax.Array
    feature_px: jax.Array


class NoiseFloor(NamedTuple):
    """What a rule may know of the pixel noise, from the goal image only (no truth).

    Attributes:
      ctx: the trial's context (``ctx.noise_px`` is σ̂, the goal image's line-fit noise).
      key: the trial's PRNG key (the measured floor's synthetic frames derive from it).
      estimator: the trial's estimator, or None where the loop runs none (a law that needs no
        estimate) or where it reads the truth (the floor is then the pixel floor alone).
      n_corners: N, corners of the target.
      goal_frames: frames averaged into the goal image.
      variance_scale: the smoother's variance factor at a standstill (1 without one).
    """

    ctx: Context
    key: jax.Array
    estimator: Estimator | None
    n_corners: int
    goal_frames: int
    variance_scale: float = 1.0


def noise_floor(floor: NoiseFloor, frames: int = 1, samples: int = 0) -> tuple[jax.Array, jax.Array]:
    """The noise floors d₀ (px) of d(T) and θ₀ (rad) of θ̂ at the goal, for a current image that
    is the mean of ``frames`` frames.

    The current and goal images differ by noise of ``σ_pair = σ̂ √(1/frames + 1/goal_frames)``,
    σ̂ the per-frame noise (the goal image's line-fit noise times √goal_frames). With
    ``samples`` 0, ``d₀ = √(2N) σ_pair`` (2N coordinates; ``2√N σ̂`` for two single frames) and
    θ₀ = 0 (unknown); otherwise the RMS d(T) and θ̂ of the trial's estimator on ``samples``
    synthetic goal frames (the goal measurement plus white noise of ``σ_pair``), times the
    smoother's ``√variance_scale``. Also the floor of ‖s − s*‖ at the goal: ``√(2N) σ_pair``.
    """
    ctx = floor.ctx
    sigma = ctx.noise_px * float(np.sqrt(floor.goal_frames * (1.0 / frames + 1.0 / floor.goal_frames)))
    pixel_floor = float(np.sqrt(2.0 * floor.n_corners)) * sigma
    if samples == 0 or floor.estimator is None:
        return pixel_floor, jnp.zeros_like(pixel_floor)
    goal, estimator = ctx.goal, floor.estimator

    def floor_of(key):
        k1, k2, k3 = jax.random.split(key, 3)
        frame = cam.Measurement(
            goal.corners + sigma * jax.random.normal(k1, goal.corners.shape, goal.corners.dtype),
            goal.edge_samples + sigma * jax.random.normal(k2, goal.edge_samples.shape, goal.corners.dtype),
            goal.valid,
        )
        est = estimator.estimate(ctx, frame, k3)
        return jnp.where(est.ok, est.d, 0.0), jnp.where(est.ok, est.theta, 0.0)

    # the same synthetic noise draws for every `frames` (only their scale differs)
    keys = jax.random.split(jax.random.fold_in(floor.key, 0x0F100), samples)
    d, theta = jax.vmap(floor_of)(keys)
    scale = float(np.sqrt(floor.variance_scale))
    return scale * jnp.sqrt(jnp.mean(d * d)), scale * jnp.sqrt(jnp.mean(theta * theta))


def feature_error_px(ctx: Context, current: cam.Measurement) -> jax.Array:
    """() ‖s − s*‖: the stacked pixel distance of the current corners (N, 2) from the goal's."""
    return lie.safe_norm((current.corners - ctx.goal.corners).reshape(-1))


def _concrete(value) -> bool:
    """A value that can be validated now (not a tracer or a placeholder of a pytree transform)."""
    return isinstance(value, (int, float, np.number)) and not isinstance(value, bool)


def check_fields(obj, rules) -> None:
    """Raise ``ValueError("<field> must be <rule>, got <value>")`` for the first failing rule.

    ``rules`` are ``(field, ok(value) -> bool, text)``; a value that is not a concrete number (a
    tracer inside a transformation) is not checked.
    """
    for name, ok, text in rules:
        value = getattr(obj, name)
        if isinstance(value, (bool, str, type(None), list, tuple, dict)) or (_concrete(value) and not ok(value)):
            raise ValueError(f"{name} must be {text}, got {value!r}")


def _is_int(v) -> bool:
    return isinstance(v, (int, np.integer)) and not isinstance(v, bool)


def _hold_rule():
    return ("hold", lambda v: _is_int(v) and v >= 1, "an integer ≥ 1")


class StopRule(Protocol):
    """When a trial has converged, judged from the pixels: one of :data:`STOP_RULES`, a frozen
    dataclass registered as a pytree whose thresholds are its leaves (:func:`register`).

    Attributes:
      kind: its name in a config (``loop.stop: {kind: ...}``).
      reads_estimate: whether ``check`` reads the pose estimate (d(T), θ̂); a loop whose law runs
        no estimator refuses such a rule at construction.
    """

    kind: ClassVar[str]

    def describe(self) -> str:
        """One line for reports."""
        ...

    def thresholds(self, floor: NoiseFloor, frames: int = 1) -> StopThresholds:
        """The thresholds of a trial from its measured noise floor (``frames`` averaged)."""
        ...

    def check(self, thr: StopThresholds, ctx: Context, current: cam.Measurement, est: Estimate) -> tuple[Any, Any]:
        """``(holds, residual)``: () bool, the rule holds this step, and () the residual it tests."""
        ...


def register(cls, data: tuple[str, ...]):
    """Register a frozen rule dataclass as a pytree with ``data`` its leaves, the rest static."""
    meta = [f.name for f in dataclasses.fields(cls) if f.name not in data]
    return jax.tree_util.register_dataclass(cls, data_fields=list(data), meta_fields=meta)


def _as(x, dtype) -> jax.Array:
    return jnp.asarray(x, dtype)


@dataclasses.dataclass(frozen=True)
class PoseStop:
    """The paper's rule: d(T) < ``d_px`` (section 3), and θ̂ ≤ ``theta_deg`` (180: d(T) alone).

    Attributes:
      d_px: the d(T) threshold (px).
      theta_deg: the estimated-θ threshold (degrees).
      hold: consecutive steps the rule must hold (1: the first, the paper's).
    """

    kind: ClassVar[str] = "pose"
    reads_estimate: ClassVar[bool] = True  # check reads d(T) and θ̂
    d_px: float = 1.0
    theta_deg: float = 0.5
    hold: int = 1

    def __post_init__(self):
        check_fields(
            self,
            (
                ("d_px", lambda v: v >= 0, "≥ 0"),
                ("theta_deg", lambda v: 0 <= v <= 180, "in [0, 180]"),
                _hold_rule(),
            ),
        )

    def describe(self) -> str:
        """The rule in words, for reports."""
        return f"stop when d(T) < {self.d_px:g} px" + ("" if self.theta_deg >= 180 else f" and θ̂ ≤ {self.theta_deg:g}°")

    def thresholds(self, floor: NoiseFloor, frames: int = 1) -> StopThresholds:
        dtype = floor.ctx.a_est.dtype
        return StopThresholds(_as(self.d_px, dtype), jnp.deg2rad(_as(self.theta_deg, dtype)), _as(0.0, dtype))

    def check(self, thr: StopThresholds, ctx: Context, current: cam.Measurement, est: Estimate):
        return (est.d < thr.d_px) & (est.theta <= thr.theta), est.d


@dataclasses.dataclass(frozen=True)
class NoiseAwareStop:
    """:class:`PoseStop` with thresholds no lower than ``factor`` times their noise floors.

    The d(T) threshold is ``max(d_px, factor · d₀)``; with ``floor_samples`` K > 0 the floors are
    measured (the trial's estimator on K synthetic goal frames, :func:`noise_floor`) and the θ̂
    threshold is also ``max(theta_deg, factor · θ₀)``; with K = 0, d₀ is the pixel floor
    ``√(2N) σ_pair`` (which misses the error of H∞, the larger part) and θ₀ is unknown.

    Attributes:
      d_px, theta_deg: the lowest thresholds (px, degrees).
      factor: k > 0, the multiple of the floors.
      floor_samples: K ≥ 0 synthetic frames for the measured floors (static).
      hold: consecutive steps the rule must hold (under noise one frame's d(T) can dip below the
        threshold far from the goal; several in a row hardly ever).
    """

    kind: ClassVar[str] = "noise_aware"
    reads_estimate: ClassVar[bool] = True  # check reads d(T) and θ̂
    d_px: float = 1.0
    theta_deg: float = 0.5
    factor: float = 1.4
    floor_samples: int = 16
    hold: int = 3

    def __post_init__(self):
        check_fields(
            self,
            (
                ("d_px", lambda v: v >= 0, "≥ 0"),
                ("theta_deg", lambda v: 0 <= v <= 180, "in [0, 180]"),
                ("factor", lambda v: v > 0, "> 0"),
                ("floor_samples", lambda v: _is_int(v) and v >= 0, "an integer ≥ 0"),
                _hold_rule(),
            ),
        )

    def describe(self) -> str:
        """The rule in words, for reports."""
        return (
            f"the noise-aware stop (factor {self.factor:g} of the measured floors, d(T) ≥ {self.d_px:g} px, "
            f"θ̂ ≥ {self.theta_deg:g}°, held {self.hold} frames)"
        )

    def thresholds(self, floor: NoiseFloor, frames: int = 1) -> StopThresholds:
        dtype = floor.ctx.a_est.dtype
        d0, theta0 = noise_floor(floor, frames, self.floor_samples)
        d_px = jnp.maximum(_as(self.d_px, dtype), self.factor * d0)
        theta = jnp.deg2rad(_as(self.theta_deg, dtype))
        if self.floor_samples > 0:  # θ̂'s threshold from its measured floor too
            theta = jnp.maximum(theta, self.factor * theta0)
        return StopThresholds(d_px, theta, _as(0.0, dtype))

    check = PoseStop.check


@dataclasses.dataclass(frozen=True)
class FeatureStop:
    """ViSP's and the toolboxes' rule for image-based laws: ‖s − s*‖ < ``px`` (stacked corners).

    Attributes:
      px: the feature-error threshold (px).
      factor: with k > 0, the threshold is ``max(px, k · √(2N) σ_pair)``, the feature error's
        floor at the goal (:func:`noise_floor`); 0: ``px`` alone.
      hold: consecutive steps the rule must hold.
    """

    kind: ClassVar[str] = "feature"
    reads_estimate: ClassVar[bool] = False  # check reads the pixels alone
    px: float = 1.0
    factor: float = 0.0
    hold: int = 1

    def __post_init__(self):
        check_fields(self, (("px", lambda v: v >= 0, "≥ 0"), ("factor", lambda v: v >= 0, "≥ 0"), _hold_rule()))

    def describe(self) -> str:
        """The rule in words, for reports."""
        floor = f" (at least {self.factor:g} times its noise floor)" if self.factor > 0 else ""
        return f"stop when ‖s − s*‖ < {self.px:g} px" + floor

    def thresholds(self, floor: NoiseFloor, frames: int = 1) -> StopThresholds:
        dtype = floor.ctx.a_est.dtype
        feature = jnp.maximum(_as(self.px, dtype), self.factor * noise_floor(floor, frames, 0)[0])
        return StopThresholds(_as(0.0, dtype), _as(0.0, dtype), feature)

    def check(self, thr: StopThresholds, ctx: Context, current: cam.Measurement, est: Estimate):
        err = feature_error_px(ctx, current)
        return err < thr.feature_px, err


@dataclasses.dataclass(frozen=True)
class NeverStop:
    """Never stops: the rollout runs to its horizon (a fixed-horizon, smooth objective for
    gradients). Reports the residual of ``measure`` (None: the law's own rule) as ``d_final``."""

    kind: ClassVar[str] = "never"
    reads_estimate: ClassVar[bool] = False  # check reads the pixels alone
    measure: Any = None
    hold: int = 1

    def describe(self) -> str:
        """The rule in words, for reports."""
        return "no stop rule (a fixed horizon)"

    def thresholds(self, floor: NoiseFloor, frames: int = 1) -> StopThresholds:
        return self.measure.thresholds(floor, frames)

    def check(self, thr: StopThresholds, ctx: Context, current: cam.Measurement, est: Estimate):
        _, residual = self.measure.check(thr, ctx, current, est)
        return jnp.zeros((), bool), residual


register(PoseStop, ("d_px", "theta_deg"))
register(NoiseAwareStop, ("d_px", "theta_deg", "factor"))
register(FeatureStop, ("px", "factor"))
register(NeverStop, ("measure",))

#: kind → rule class; a config's ``loop.stop: {kind: ..., ...}`` picks one.
STOP_RULES: dict[str, type] = {c.kind: c for c in (PoseStop, NoiseAwareStop, FeatureStop, NeverStop)}


def resolve(rule, law_rule):
    """The rule a loop runs: ``rule``, or the law's own where it is None (also inside NeverStop)."""
    if rule is None:
        return law_rule
    if isinstance(rule, NeverStop) and rule.measure is None:
        return NeverStop(measure=law_rule)
    return rule
