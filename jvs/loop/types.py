"""The loop's data: the scene every trial shares, a trial, the loop's strategies (:class:`Loop`),
its horizon and sensing, and a trial's :class:`Result`. Frozen dataclasses, pytrees where they are
traced."""

from __future__ import annotations

import dataclasses
from typing import Any, ClassVar, Protocol

import jax
import jax.numpy as jnp
import numpy as np

from jvs.control import dwell, stopping
from jvs.control import laws as control
from jvs.geometry import camera as cam
from jvs.geometry import lie
from jvs.geometry.lens import Lens
from jvs.geometry.targets import Target
from jvs.vision import epipolar, filtering
from jvs.vision.tracking import Imaging


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class Scene:
    """What every trial shares.

    Attributes:
      camera: the true camera (intrinsics A, image size, lens).
      target: the feature set, world frame.
      goal_camera: pose of the true camera in the world when the target image is taken.
      imaging: None for the ideal camera model (projections plus white noise of ``noise_px``);
        a :class:`jvs.vision.tracking.Imaging` for image mode: every frame is rendered
        (:mod:`jvs.vision.render`) and its features tracked from pixels (:mod:`jvs.vision.tracking`), and the
        noise is photometric (the trial's ``noise_px`` is not used).
    """

    camera: cam.Camera
    target: Target
    goal_camera: lie.Pose
    imaging: Imaging | None = None

    @property
    def true_lens(self) -> Lens | None:
        """The lens the images are formed through: the camera's, or (image mode) the renderer's."""
        if self.imaging is not None and self.imaging.render.lens is not None:
            return self.imaging.render.lens
        return self.camera.lens


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class Trial:
    """What varies per trial (batch these).

    Attributes:
      calibration: believed intrinsics and extrinsic error.
      start: initial tool pose relative to the goal tool pose (in the goal tool frame).
      noise_px: () pixel noise standard deviation.
      key: PRNG key of this trial's noise.
      gains: the gains of the loop's law (``control.LAWS[cfg.law].gains_type``): e.g.
        :class:`jvs.control.laws.Gains` (the paper's law, eqs 9–10) or :class:`jvs.control.laws.IBVSGains`.
      lens_est: the lens coefficients the controller believes (:class:`jvs.geometry.lens.Lens`),
        beside ``calibration.a_est``: every measured image is undistorted with them before it is
        estimated from (:func:`jvs.geometry.camera.undistort_measurement`). None: the pixels are
        taken as they come (static: None runs exactly the distortion-free code). The true lens
        is the scene camera's.
    """

    calibration: cam.Calibration
    start: lie.Pose
    noise_px: jax.Array
    key: jax.Array
    gains: Any
    lens_est: Lens | None = None


@dataclasses.dataclass(frozen=True)
class Sensing:
    """How the controller images the target.

    Attributes:
      samples_per_edge: image samples per edge for the line fits (≥ 2: the corners).
      goal_frames: the goal image is the mean of this many frames taken at rest at the goal
        (independent noise each; 1: one frame, the paper's). Its noise is a bias that no
        controller removes: the loop servos to where the current image matches it.
    """

    samples_per_edge: int = 8
    goal_frames: int = 1

    def __post_init__(self):
        _check_ints(self, (("samples_per_edge", 2, "an integer ≥ 2 (the two corners)"), ("goal_frames", 1, None)))


@dataclasses.dataclass(frozen=True)
class Horizon:
    """How long and how often.

    Attributes:
      max_steps: step limit (the trial ends ``timeout`` after it).
      dt: control period (s).
    """

    max_steps: int = 400
    dt: float = 0.04

    def __post_init__(self):
        _check_ints(self, (("max_steps", 1, None),))
        if isinstance(self.dt, bool) or not isinstance(self.dt, (int, float, np.floating)) or not self.dt > 0:
            raise ValueError(f"dt must be a number > 0, got {self.dt!r}")


@dataclasses.dataclass(frozen=True)
class SaveAt:
    """What the rollout returns besides the :class:`Result`.

    Attributes:
      trajectory: also return per-step arrays (leading axis ``max_steps``) in ``Result.trajectory``.
    """

    trajectory: bool = False


class Rollout(Protocol):
    """How a trial's steps run: one of :data:`ROLLOUTS`. A rollout declares what it can do, and the
    loop and the runners read that instead of testing its type.

    Attributes:
      kind: its name in a config (``loop.rollout: {kind: ...}``).
      differentiable: a reverse-mode gradient passes through it (else one raises, saying why).
      stops_early: a trial ends at its stop (a ``lax.while_loop``): no trajectory is returned.
      queued: a batch runs as a queue of slots (:func:`jvs.loop.run_queue`).
      carries_image: the step's image is taken at the end of the step before and carried.
    """

    kind: ClassVar[str]
    differentiable: ClassVar[bool]
    stops_early: ClassVar[bool]
    queued: ClassVar[bool]

    @property
    def carries_image(self) -> bool: ...

    def roll_out(self, body, state0, max_steps: int) -> tuple[Any, Any]:
        """``(final state, per-step outputs or None)`` of ``body(state, i) -> (state, out)`` over
        ``max_steps`` steps."""
        ...


def _until_stopped(body, state0, max_steps: int) -> tuple[Any, None]:
    """``body`` until the trial is done or ``max_steps`` (under ``vmap``: until every trial of
    the batch is, the predicate being "any still running"); no per-step outputs."""

    def cond(carry):
        state, i = carry
        return ~state.done & (i < max_steps)

    state, _ = jax.lax.while_loop(cond, lambda c: (body(c[0], c[1])[0], c[1] + 1), (state0, jnp.int32(0)))
    return state, None


@dataclasses.dataclass(frozen=True)
class Scan:
    """Roll out every step of the horizon with ``lax.scan`` (reverse-differentiable).

    Attributes:
      checkpoint: rematerialise each step in the reverse pass (``jax.checkpoint`` on the scan
        body): reverse-mode memory per trial-step falls from ≈ 31 kB to the carry's ≈ 50 B for
        about 1.8× the time per gradient (BENCHMARKS.md); no effect on values. The carry then
        holds no image (``LoopState.frame`` is None): each step takes its own inside.
    """

    kind: ClassVar[str] = "scan"
    differentiable: ClassVar[bool] = True
    stops_early: ClassVar[bool] = False
    queued: ClassVar[bool] = False
    checkpoint: bool = False

    @property
    def carries_image(self) -> bool:
        return not self.checkpoint  # the reverse pass keeps every step's carry: keep it small

    def roll_out(self, body, state0, max_steps: int) -> tuple[Any, Any]:
        return jax.lax.scan(jax.checkpoint(body) if self.checkpoint else body, state0, jnp.arange(max_steps))


@dataclasses.dataclass(frozen=True)
class EarlyExit:
    """End the rollout once the trial (under ``vmap``: every trial of the batch) has stopped, with
    a ``lax.while_loop``: faster for sweeps, not differentiable (a gradient raises), and it
    returns no trajectory (``SaveAt(trajectory=True)`` with it is refused)."""

    kind: ClassVar[str] = "early_exit"
    differentiable: ClassVar[bool] = False
    stops_early: ClassVar[bool] = True
    queued: ClassVar[bool] = False
    carries_image: ClassVar[bool] = True

    def roll_out(self, body, state0, max_steps: int) -> tuple[Any, Any]:
        return _until_stopped(body, state0, max_steps)


@dataclasses.dataclass(frozen=True)
class Refill:
    """Run a batch as a queue (:func:`run_queue`): a fixed number of slots step together, and
    a slot whose trial has ended takes the next trial of the batch, so a batch costs the sum of
    its trials' steps, not its slowest trial's steps times its size. The slots are
    :func:`run_queue`'s ``slots`` (:func:`run_batch`: up to 256; a sweep: its ``block_size``).
    One trial alone (:func:`run_trial`) runs as with :class:`EarlyExit`. Not differentiable (a
    gradient raises); no trajectory.

    Attributes:
      refill: trials started together; a free slot waits (idle) until ``refill`` slots are free
        or the queue's last trials start, so at most ``refill − 1`` slots idle meanwhile.
    """

    kind: ClassVar[str] = "refill"
    differentiable: ClassVar[bool] = False
    stops_early: ClassVar[bool] = True
    queued: ClassVar[bool] = True
    carries_image: ClassVar[bool] = True
    refill: int = 16

    def __post_init__(self):
        _check_ints(self, (("refill", 1, None),))

    def roll_out(self, body, state0, max_steps: int) -> tuple[Any, Any]:  # one trial alone: as EarlyExit
        return _until_stopped(body, state0, max_steps)


#: kind → rollout class; a config's ``loop.rollout: {kind: ...}`` picks one.
ROLLOUTS: dict[str, type] = {Scan.kind: Scan, EarlyExit.kind: EarlyExit, Refill.kind: Refill}


def reads_estimate(rule) -> bool:
    """Whether a stop rule's ``check`` reads the pose estimate (d(T), θ̂): the rule's own
    ``reads_estimate`` where it declares one, else True for the d(T) rules
    (:class:`jvs.control.stopping.PoseStop`, :class:`jvs.control.stopping.NoiseAwareStop`)."""
    declared = getattr(rule, "reads_estimate", None)
    if declared is not None:
        return bool(declared)
    return isinstance(rule, (stopping.PoseStop, stopping.NoiseAwareStop))


def _check_ints(obj, rules) -> None:
    for name, low, text in rules:
        v = getattr(obj, name)
        if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < low:
            raise ValueError(f"{name} must be {text or f'an integer ≥ {low}'}, got {v!r}")
        object.__setattr__(obj, name, int(v))  # np.int64(10) is accepted as 10


@dataclasses.dataclass(frozen=True)
class Loop:
    """How one trial runs: one object per concern (in the manner of diffrax's ``diffeqsolve``).

    Parts that cannot work together are refused when the loop is built (a ``ValueError`` that
    starts with the field's name and says why), from what the parts declare: the law's
    ``needs_estimate``, the estimator's ``reads_truth``, whether the stop rule reads the
    estimate, the rollout's ``stops_early`` and ``queued``. What depends on the scene or the
    trial (the target's lines and corners, the gains' type, dtypes) is checked when a trial is
    traced (:func:`jvs.loop.check_compatible`).

    A pytree whose leaves are the stop rule's thresholds (a change does not recompile a jitted
    rollout); everything else is static (part of jit's cache key). Named recipes are in
    :mod:`jvs.loop.recipes`; a config's ``loop:`` section is this object (``preset:`` picks a recipe).

    Attributes:
      estimator: a name of :data:`jvs.vision.epipolar.ESTIMATORS` ("vanishing" (the paper's),
        "vanishing_f", "essential", "oracle" (analysis only), ...).
      law: a name of :data:`jvs.control.laws.LAWS`; the trial's gains must be of that law's type.
      stop: a stop rule of :mod:`jvs.control.stopping` (:class:`~jvs.control.stopping.PoseStop`,
        :class:`~jvs.control.stopping.NoiseAwareStop`, :class:`~jvs.control.stopping.FeatureStop`,
        :class:`~jvs.control.stopping.NeverStop`); None: the law's own (``control.LAWS[law].stop``).
        A law that runs no estimator needs a rule that reads none (:func:`reads_estimate`).
      smoother: None, or a smoother of the estimate over time
        (:class:`jvs.vision.filtering.TemporalFilter`); refused with an endgame, with a law that
        runs no estimator and with an estimator that reads the truth (neither is smoothed).
      endgame: None, or an endgame near the goal (:class:`jvs.control.dwell.LookAndMove`).
      sensing: :class:`Sensing` (samples per edge, goal frames).
      horizon: :class:`Horizon` (steps, period).
      save: :class:`SaveAt` (the trajectory).
      rollout: :class:`Scan`, :class:`EarlyExit` or :class:`Refill`.
      gamma: weight of ‖T‖² in the Lyapunov function (1/m², eq 12), for the metrics.
      oracle_noise: perturbation (rad) of the ``oracle`` estimator.
    """

    estimator: str = "vanishing"
    law: str = "taylor_ostrowski"
    stop: stopping.StopRule | None = None
    smoother: filtering.Smoother | None = None
    endgame: dwell.Endgame | None = None
    sensing: Sensing = Sensing()
    horizon: Horizon = Horizon()
    save: SaveAt = SaveAt()
    rollout: Rollout = Scan()
    gamma: float = 1.0
    oracle_noise: float = 0.0

    def __post_init__(self):
        def fail(name, rule):
            raise ValueError(f"{name} must be {rule}, got {getattr(self, name)!r}")

        if self.estimator not in epipolar.ESTIMATORS:
            fail("estimator", f"one of {list(epipolar.ESTIMATORS)}")
        if self.law not in control.LAWS:
            fail("law", f"one of {list(control.LAWS)}")
        kinds = (
            ("stop", tuple(stopping.STOP_RULES.values()), True),
            ("smoother", tuple(filtering.SMOOTHERS.values()), True),
            ("endgame", tuple(dwell.ENDGAMES.values()), True),
            ("rollout", tuple(ROLLOUTS.values()), False),
        )
        for name, classes, optional in kinds:
            v = getattr(self, name)
            if not (isinstance(v, classes) or (optional and v is None)):
                fail(name, ("null or " if optional else "") + "one of " + ", ".join(c.__name__ for c in classes))
        for name, cls in (("sensing", Sensing), ("horizon", Horizon), ("save", SaveAt)):
            if not isinstance(getattr(self, name), cls):
                fail(name, f"a {cls.__name__}")
        for name in ("gamma", "oracle_noise"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, float, np.floating)) or not v >= 0:
                fail(name, "a number ≥ 0")
        self._check_parts(fail)

    def _check_parts(self, fail) -> None:
        """Refuse parts that cannot work together, from what each declares: the law's
        ``needs_estimate`` (:data:`jvs.control.laws.LAWS`), the estimator's ``reads_truth``
        (:data:`jvs.vision.epipolar.ESTIMATORS`), a stop rule's reading of the estimate
        (:func:`reads_estimate`) and the rollout's ``stops_early`` and ``queued``. Each raises
        ``fail(field, rule)``: a ``ValueError`` that starts with the field's name."""
        law, estimator = control.LAWS[self.law], epipolar.ESTIMATORS[self.estimator]
        if self.smoother is not None and self.endgame is not None:
            fail("smoother", "null with an endgame (look-and-move averages at rest instead)")
        if self.smoother is not None and not law.needs_estimate:
            fail("smoother", f"null with law {self.law!r}, which runs no pose estimator (nothing to smooth)")
        if self.smoother is not None and estimator.reads_truth:
            fail("smoother", f"null with estimator {self.estimator!r}, which reads the truth (it is not smoothed)")
        if isinstance(self.stop, stopping.NeverStop) and self.stop.measure is not None:
            measure = self.stop.measure  # whose thresholds and residual it computes
            if isinstance(measure, stopping.NeverStop) or not isinstance(measure, tuple(stopping.STOP_RULES.values())):
                fail(
                    "stop", "a NeverStop whose measure is null (the law's own rule) or a stop rule other than NeverStop"
                )
        rule = stopping.resolve(self.stop, law.stop)
        if not law.needs_estimate and not isinstance(rule, stopping.NeverStop) and reads_estimate(rule):
            # it would read the placeholder estimate (d(T) = 0, θ̂ = 0) and stop at the first step
            own = "" if self.stop is not None else f" (null is the law's own, {type(rule).__name__})"
            fail(
                "stop",
                f"a rule that reads no pose estimate with law {self.law!r}, which runs no estimator "
                f"(e.g. FeatureStop){own}",
            )
        if self.save.trajectory and (self.rollout.stops_early or self.rollout.queued):
            fail("rollout", "Scan() when save.trajectory is on (a rollout that stops early returns no per-step arrays)")

    def with_trajectory(self) -> Loop:
        """This loop saving its trajectory (an early exit becomes a scan: ``jvs run``'s figures)."""
        rollout = Scan() if self.rollout.stops_early else self.rollout
        return dataclasses.replace(self, save=SaveAt(trajectory=True), rollout=rollout)

    def with_horizon(self, max_steps: int, rollout=None) -> Loop:
        """This loop over ``max_steps`` steps (and with ``rollout`` where given)."""
        return dataclasses.replace(
            self, horizon=dataclasses.replace(self.horizon, max_steps=max_steps), rollout=rollout or self.rollout
        )

    @property
    def max_steps(self) -> int:
        return self.horizon.max_steps

    @property
    def dt(self) -> float:
        return self.horizon.dt

    @property
    def samples_per_edge(self) -> int:
        return self.sensing.samples_per_edge


# the stop rule carries the leaves (thresholds); the rest is static, part of jit's cache key
jax.tree_util.register_dataclass(
    Loop, data_fields=["stop"], meta_fields=[f.name for f in dataclasses.fields(Loop) if f.name != "stop"]
)
for _cls in (Sensing, Horizon, SaveAt, Scan, EarlyExit, Refill):
    jax.tree_util.register_dataclass(_cls, data_fields=[], meta_fields=[f.name for f in dataclasses.fields(_cls)])


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class Result:
    """Outcome and metrics of one trial (errors measured at the tool, as the paper did).

    Attributes:
      outcome: () int32 code of :class:`jvs.outcomes.Outcome`.
      steps: () int32 control periods taken until the trial ended.
      rot_err_deg: () final tool rotation error (degrees).
      trans_err_mm: () final tool translation error (millimetres).
      d_final: () last d(T) (pixels).
      lyap_rate_max, lyap_rate_min: () extremes of the discrete rate of the Lyapunov function
        (eq 12) while the trial ran; a positive maximum means L increased somewhere.
      trajectory: dict of per-step arrays (leading axis ``max_steps``) or None.
    """

    outcome: jax.Array
    steps: jax.Array
    rot_err_deg: jax.Array
    trans_err_mm: jax.Array
    d_final: jax.Array
    lyap_rate_max: jax.Array
    lyap_rate_min: jax.Array
    trajectory: Any = None


def replace_nested(obj, changes: dict[str, Any]):
    """``obj`` with ``changes`` applied; a mapping for a dataclass field changes that field's own
    fields (``{"horizon": {"max_steps": 10}}``), anything else replaces the field."""
    out = {}
    for name, value in changes.items():
        current = getattr(obj, name)
        if isinstance(value, dict) and dataclasses.is_dataclass(current):
            value = replace_nested(current, value)
        out[name] = value
    return dataclasses.replace(obj, **out)
