"""One closed-loop trial as a pure function rolled out over a horizon; batch with ``jax.vmap``.

Per control period (:func:`step`): **measure** — the plant's tool pose carries the true camera
(through the mount, eq 11) and the camera images the target with fresh pixel noise (taken at
the end of the period before, at the pose the plant reached, it enters the step in the carry:
``LoopState.frame``); **endgame**
— an optional endgame near the goal picks what is estimated (:class:`jvs.dwell.LookAndMove`: the
mean of frames at rest); **estimate** — the estimator turns the current and the goal image into
H∞, θ, axis, directions and d(T) using ``a_est`` only; **smooth** — an optional smoother fuses it
with the past (:class:`jvs.filtering.TemporalFilter`); **law** — the control law commands a tool
twist; **stop** — the stop rule (:mod:`jvs.stopping`) judges convergence from the same pixels;
**plant** — the plant holds the twist for one period; **outcome** — the trial ends with a code
of :mod:`jvs.outcomes` or goes on.

How a trial runs is one :class:`Loop` of such strategy objects (recipes: :mod:`jvs.recipes`).
Only the metrics (errors, Lyapunov function) read the true pose; the controller never does.
"""

from __future__ import annotations

import dataclasses
import functools
from typing import Any, ClassVar, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from jvs import camera as cam
from jvs import control, dwell, epipolar, filtering, lie, render, stability, stopping
from jvs.outcomes import Outcome
from jvs.plants.base import Plant
from jvs.targets import Target
from jvs.tracking import Imaging, observe_image


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class Scene:
    """What every trial shares.

    Attributes:
      camera: the true camera (intrinsics A, image size).
      target: the feature set, world frame.
      goal_camera: pose of the true camera in the world when the target image is taken.
      imaging: None for the ideal camera model (projections plus white noise of ``noise_px``);
        a :class:`jvs.tracking.Imaging` for image mode: every frame is rendered
        (:mod:`jvs.render`) and its features tracked from pixels (:mod:`jvs.tracking`), and the
        noise is photometric (the trial's ``noise_px`` is not used).
    """

    camera: cam.Camera
    target: Target
    goal_camera: lie.Pose
    imaging: Imaging | None = None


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
        :class:`jvs.control.Gains` (the paper's law, eqs 9–10) or :class:`jvs.control.IBVSGains`.
    """

    calibration: cam.Calibration
    start: lie.Pose
    noise_px: jax.Array
    key: jax.Array
    gains: Any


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
    checkpoint: bool = False


@dataclasses.dataclass(frozen=True)
class EarlyExit:
    """End the rollout once the trial (under ``vmap``: every trial of the batch) has stopped, with
    a ``lax.while_loop``: faster for sweeps, not differentiable (a gradient raises), and it
    returns no trajectory (``SaveAt(trajectory=True)`` with it is refused)."""

    kind: ClassVar[str] = "early_exit"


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
    refill: int = 16

    def __post_init__(self):
        _check_ints(self, (("refill", 1, None),))


#: kind → rollout class; a config's ``loop.rollout: {kind: ...}`` picks one.
ROLLOUTS: dict[str, type] = {Scan.kind: Scan, EarlyExit.kind: EarlyExit, Refill.kind: Refill}

#: rollouts that end a trial at its stop (a ``lax.while_loop``): no gradient, no trajectory
EARLY_STOPPING = (EarlyExit, Refill)


def _check_ints(obj, rules) -> None:
    for name, low, text in rules:
        v = getattr(obj, name)
        if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < low:
            raise ValueError(f"{name} must be {text or f'an integer ≥ {low}'}, got {v!r}")
        object.__setattr__(obj, name, int(v))  # np.int64(10) is accepted as 10


@dataclasses.dataclass(frozen=True)
class Loop:
    """How one trial runs: one object per concern (in the manner of diffrax's ``diffeqsolve``).

    A pytree whose leaves are the stop rule's thresholds (a change does not recompile a jitted
    rollout); everything else is static (part of jit's cache key). Named recipes are in
    :mod:`jvs.recipes`; a config's ``loop:`` section is this object (``preset:`` picks a recipe).

    Attributes:
      estimator: a name of :data:`jvs.epipolar.ESTIMATORS` ("vanishing" (the paper's),
        "vanishing_f", "essential", "oracle" (analysis only), ...).
      law: a name of :data:`jvs.control.LAWS`; the trial's gains must be of that law's type.
      stop: a stop rule of :mod:`jvs.stopping` (:class:`~jvs.stopping.PoseStop`,
        :class:`~jvs.stopping.NoiseAwareStop`, :class:`~jvs.stopping.FeatureStop`,
        :class:`~jvs.stopping.NeverStop`); None: the law's own (``control.LAWS[law].stop``).
      smoother: None, or a smoother of the estimate over time
        (:class:`jvs.filtering.TemporalFilter`); not applied to estimators that read the truth.
      endgame: None, or an endgame near the goal (:class:`jvs.dwell.LookAndMove`).
      sensing: :class:`Sensing` (samples per edge, goal frames).
      horizon: :class:`Horizon` (steps, period).
      save: :class:`SaveAt` (the trajectory).
      rollout: :class:`Scan`, :class:`EarlyExit` or :class:`Refill`.
      gamma: weight of ‖T‖² in the Lyapunov function (1/m², eq 12), for the metrics.
      oracle_noise: perturbation (rad) of the ``oracle`` estimator.
    """

    estimator: str = "vanishing"
    law: str = "taylor_ostrowski"
    stop: Any = None
    smoother: Any = None
    endgame: Any = None
    sensing: Sensing = Sensing()
    horizon: Horizon = Horizon()
    save: SaveAt = SaveAt()
    rollout: Any = Scan()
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
        if self.smoother is not None and self.endgame is not None:
            fail("smoother", "null with an endgame (look-and-move averages at rest instead)")
        if isinstance(self.rollout, EARLY_STOPPING) and self.save.trajectory:
            fail("rollout", "Scan() when save.trajectory is on (an early exit returns no per-step arrays)")

    def with_trajectory(self) -> Loop:
        """This loop saving its trajectory (an early exit becomes a scan: ``jvs run``'s figures)."""
        rollout = Scan() if isinstance(self.rollout, EARLY_STOPPING) else self.rollout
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


def goal_tool_pose(scene: Scene, calibration: cam.Calibration) -> lie.Pose:
    """Tool pose at which the true camera sits at ``scene.goal_camera``."""
    return scene.goal_camera.compose(cam.mount_pose(calibration).inverse())


def start_tool_pose(scene: Scene, trial: Trial) -> lie.Pose:
    """The trial's initial tool pose in the world: ``trial.start`` after the goal tool pose."""
    return goal_tool_pose(scene, trial.calibration).compose(trial.start)


def observe(
    scene: Scene, cam_pose: lie.Pose, samples: jax.Array, key: jax.Array, noise_px, prev_corners, samples_per_edge: int
) -> cam.Measurement:
    """One image of the target from ``cam_pose`` (world frame) as the controller receives it.

    Ideal camera (``scene.imaging`` None): the projections of the corners and of the edge
    ``samples`` (E, S, 3) plus white noise of ``noise_px``. Image mode: the frame is rendered and
    tracked from ``prev_corners`` (N, 2), the tracker's prediction.
    """
    if scene.imaging is None:
        return cam.observe(scene.camera, cam_pose, scene.target.corners, samples, key, noise_px)
    prev = cam.Measurement(prev_corners, jnp.zeros(samples.shape[:2] + (2,), prev_corners.dtype), jnp.array(True))
    return observe_image(
        scene.camera, cam_pose, scene.target, prev, key, scene.imaging.render, samples_per_edge, scene.imaging.track
    )


def detect(scene: Scene, cam_pose: lie.Pose) -> jax.Array | None:
    """The tracker's initialisation at a pose (image mode): the noise-free projected corners, as
    a detector would give them; None for the ideal camera. A sensor model: the controller
    receives only what the tracker then measures. With a distorting lens the corners are where
    the lens puts them (a pinhole projection would start the tracker up to ~15 px off at
    |k1| = 0.5, beyond its capture range)."""
    if scene.imaging is None:
        return None
    pixels, _ = render.project(scene.camera, cam_pose, scene.target.corners, scene.imaging.render.lens)
    return pixels


class LoopState(NamedTuple):
    """The carry of the rollout (one trial); state is carried only for what is on.

    Attributes:
      plant: the plant's state.
      done: () bool, the trial has ended (stopped or faulted).
      outcome: () int32 :class:`jvs.outcomes.Outcome` (TIMEOUT until the trial ends otherwise).
      steps: () int32 control periods taken.
      lyap_rate_max, lyap_rate_min: () extremes of the Lyapunov function's rate so far.
      d_last: () the stop rule's last residual while running (px).
      twist: (6,) the last commanded twist (the smoother's prediction input).
      held: () int32 consecutive steps the stop rule has held.
      smoother: the smoother's state (:class:`jvs.filtering.Memory`); None without one.
      endgame: the endgame's state (:class:`jvs.dwell.Look`); None without one.
      last_corners: (N, 2) the last frame's tracked corners, the tracker's prediction for the
        next frame (image mode); None for the ideal camera.
      frame: the :class:`jvs.camera.Measurement` of the coming step, the image at the current
        pose (taken with that step's key, :func:`measure`). It is taken at the end of the step
        before (at step 0 by :func:`initial_state`) so that it enters the step as one array:
        XLA's CPU backend copies an image computed inside the step, its noise generator
        included, into every fusion that reads it.
    """

    plant: Any
    done: jax.Array
    outcome: jax.Array
    steps: jax.Array
    lyap_rate_max: jax.Array
    lyap_rate_min: jax.Array
    d_last: jax.Array
    twist: jax.Array
    held: jax.Array
    smoother: Any = None
    endgame: Any = None
    last_corners: jax.Array | None = None
    frame: cam.Measurement | None = None


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class Prepared:
    """What a trial computes once before its first step.

    Attributes:
      mount: pose of the true camera in the tool frame (eq 11).
      goal_tool: the goal tool pose in the world.
      samples: (E, S, 3) world edge samples of the ideal camera model.
      ctx: the estimator's and law's :class:`jvs.epipolar.Context` (``a_est``, goal image).
      key_run: PRNG key of the per-step noise.
      thresholds: the stop rule's :class:`jvs.stopping.StopThresholds` for single frames.
      look_thresholds: the same per endgame level, leaves (L,) (the mean of a look of each
        level's length); None without an endgame.
    """

    mount: lie.Pose
    goal_tool: lie.Pose
    samples: jax.Array
    ctx: epipolar.Context
    key_run: jax.Array
    thresholds: stopping.StopThresholds
    look_thresholds: stopping.StopThresholds | None = None


def stop_rule(loop: Loop):
    """The stop rule a loop runs: ``loop.stop``, or its law's own (:func:`jvs.stopping.resolve`)."""
    return stopping.resolve(loop.stop, control.LAWS[loop.law].stop)


def stop_d_px(loop: Loop) -> float | None:
    """The d(T) threshold (px) of the loop's stop rule as configured (for figures); None for a
    rule without one."""
    rule = stop_rule(loop)
    rule = rule.measure if isinstance(rule, stopping.NeverStop) else rule
    return getattr(rule, "d_px", None)


def describe(loop: Loop) -> str:
    """One sentence of a report: the loop's stop rule, smoother and endgame in words."""
    rule = stop_rule(loop)
    text = rule.describe() if hasattr(rule, "describe") else f"the stop rule {type(rule).__name__}"
    if loop.sensing.goal_frames > 1:
        text = f"a goal image of {loop.sensing.goal_frames} frames; " + text
    if loop.smoother is not None:
        text += f", a temporal filter of gain {loop.smoother.gain:g}"
    if loop.endgame is not None:
        frames = " → ".join(str(k) for k in loop.endgame.level_frames())
        text += f", starting look-and-move with looks of {frames} frames, which stops on the last look's mean"
    return text


def _reads_truth(loop: Loop, gains) -> bool:
    return epipolar.ESTIMATORS[loop.estimator].reads_truth or control.LAWS[loop.law].reads_truth(gains)


def noise_floor_inputs(scene: Scene, trial: Trial, loop: Loop, ctx: epipolar.Context) -> stopping.NoiseFloor:
    """What the stop rule may know of the noise (:class:`jvs.stopping.NoiseFloor`), no truth."""
    estimator = epipolar.ESTIMATORS[loop.estimator]
    runs_estimator = control.LAWS[loop.law].needs_estimate and not estimator.reads_truth
    return stopping.NoiseFloor(
        ctx=ctx,
        key=trial.key,
        estimator=estimator if runs_estimator else None,
        n_corners=scene.target.corners.shape[0],
        goal_frames=loop.sensing.goal_frames,
        variance_scale=1.0 if loop.smoother is None else loop.smoother.variance_scale,
    )


def goal_measurement(scene: Scene, trial: Trial, loop: Loop, samples: jax.Array, key: jax.Array) -> cam.Measurement:
    """The goal image: one frame at the goal, or the mean of ``loop.sensing.goal_frames`` frames at
    rest; ``samples`` (E, S, 3) are the edge samples.

    Ideal camera: the mean of n frames at rest, each the same projections plus independent
    white noise σ, is the projections plus white noise σ/√n, exactly; it is drawn so, as one
    frame (n× fewer draws). Image mode: the n rendered and tracked frames are summed one at a
    time (memory O(1)).
    """
    goal_corners = detect(scene, scene.goal_camera)
    n = loop.sensing.goal_frames

    def goal_frame(key, noise_px=trial.noise_px):
        return observe(scene, scene.goal_camera, samples, key, noise_px, goal_corners, loop.samples_per_edge)

    if n == 1:
        return goal_frame(key)
    if scene.imaging is None:
        return goal_frame(key, trial.noise_px / jnp.sqrt(jnp.asarray(n, trial.noise_px.dtype)))

    def add_frame(acc, key):
        frame = goal_frame(key)
        return (acc[0] + frame.corners, acc[1] + frame.edge_samples, acc[2] & frame.valid), None

    shape = jax.eval_shape(goal_frame, key)
    zero = (jnp.zeros_like(shape.corners), jnp.zeros_like(shape.edge_samples), jnp.array(True))
    (corners, edges, valid), _ = jax.lax.scan(add_frame, zero, jax.random.split(key, n))
    return cam.Measurement(corners / n, edges / n, valid)


def prepare(scene: Scene, trial: Trial, loop: Loop) -> Prepared:
    """The per-trial constants of :func:`run_trial`: the goal image, the estimator context and
    the stop rule's thresholds (per endgame level too)."""
    with jax.named_scope("prepare"):
        return _prepare(scene, trial, loop)


def _prepare(scene: Scene, trial: Trial, loop: Loop) -> Prepared:
    samples = scene.target.edge_samples(loop.sensing.samples_per_edge)
    key_goal, key_run = jax.random.split(trial.key)
    goal_meas = goal_measurement(scene, trial, loop, samples, key_goal)
    ctx = epipolar.make_context(trial.calibration.a_est, goal_meas, scene.target.lines_by_direction)
    law = control.LAWS[loop.law]
    if law.prepare is not None:  # the law's own constants of the trial (goal image, a_est)
        ctx = dataclasses.replace(ctx, law_data=law.prepare(trial.gains, ctx))
    rule, floor = stop_rule(loop), noise_floor_inputs(scene, trial, loop, ctx)
    look = None
    if loop.endgame is not None:  # per look level: the thresholds of a mean of that many frames
        levels = [rule.thresholds(floor, k) for k in loop.endgame.level_frames()]
        look = jax.tree.map(lambda *xs: jnp.stack(xs), *levels)
    return Prepared(
        mount=cam.mount_pose(trial.calibration),
        goal_tool=goal_tool_pose(scene, trial.calibration),
        samples=samples,
        ctx=ctx,
        key_run=key_run,
        thresholds=rule.thresholds(floor, 1),
        look_thresholds=look,
    )


def _lyapunov(scene: Scene, prep: Prepared, tool: lie.Pose, gamma: float) -> jax.Array:
    """Eq 12 at the true camera of a tool pose (a metric: reads the truth)."""
    return stability.lyapunov(scene.goal_camera.inverse().compose(tool.compose(prep.mount)), gamma)


def _estimate(loop: Loop, trial: Trial, ctx, meas, frame, key, state: LoopState):
    """The estimate the law reads (smoothed where a smoother is on) and the smoother's next state."""
    law, estimator = control.LAWS[loop.law], epipolar.ESTIMATORS[loop.estimator]
    if not law.needs_estimate:  # a law that needs no pose estimate (IBVS) runs none
        return control.no_estimate(ctx.a_est.dtype), state.smoother
    with jax.named_scope("estimate"):
        est = estimator.estimate(ctx, meas, key)
    if loop.smoother is None or estimator.reads_truth:
        return est, state.smoother
    with jax.named_scope("smooth"):
        return loop.smoother.update(state.smoother, est, state.twist, loop.dt, ctx, frame)


def _outcome(valid, est_ok, twist_ok, converged) -> jax.Array:
    """() int32 code of this step's image and decision, −1 while the trial goes on."""
    return jnp.where(
        ~valid,
        Outcome.FEATURE_LOST,
        jnp.where(~est_ok | ~twist_ok, Outcome.DEGENERATE, jnp.where(converged, Outcome.CONVERGED, -1)),
    )


def _step_keys(prep: Prepared, i) -> tuple[jax.Array, jax.Array]:
    """``(k_img, k_est)``: the PRNG keys of step ``i``'s image noise and of its estimator."""
    k_img, k_est = jax.random.split(jax.random.fold_in(prep.key_run, i))
    return k_img, k_est


def measure(plant: Plant, scene: Scene, trial: Trial, loop: Loop, prep: Prepared, state: LoopState, i):
    """The :class:`jvs.camera.Measurement` that step ``i`` reads: the target seen from the camera
    of ``state``'s plant, with the noise of step ``i``'s key (image mode: tracked from
    ``state.last_corners``)."""
    cam_pose, key = plant.tool_pose(state.plant).compose(prep.mount), _step_keys(prep, i)[0]
    with jax.named_scope("observe"):
        return observe(scene, cam_pose, prep.samples, key, trial.noise_px, state.last_corners, loop.samples_per_edge)


def step(plant: Plant, scene: Scene, trial: Trial, loop: Loop, prep: Prepared, state: LoopState, i):
    """One control period: measure → endgame → estimate → smooth → law → stop → plant → outcome.

    The measurement is ``state.frame``; the step ends by taking the next step's
    (:func:`measure` at the new pose, with the key of step ``i + 1``).

    Returns:
      ``(state, out)``: the next :class:`LoopState` and the per-step dict of
      ``loop.save.trajectory`` (None without).
    """
    law, rule, endgame = control.LAWS[loop.law], stop_rule(loop), loop.endgame
    tool = plant.tool_pose(state.plant)
    cam_pose = tool.compose(prep.mount)
    frame, k_est = state.frame, _step_keys(prep, i)[1]  # measure (taken at the end of the step before)
    if frame is None:
        raise ValueError("state.frame is None: start the rollout from jvs.loop.initial_state")
    ctx = prep.ctx
    if _reads_truth(loop, trial.gains):  # analysis only: handed the true relative pose
        relative = scene.goal_camera.inverse().compose(cam_pose)
        noise = jnp.asarray(loop.oracle_noise, prep.samples.dtype)
        ctx = dataclasses.replace(ctx, truth=epipolar.Truth(relative, scene.camera.a, noise))
    # endgame: what is estimated (a look's mean on its last frame) and with which thresholds
    meas, thresholds, looking = frame, prep.thresholds, jnp.array(False)
    if endgame is not None:
        sel = endgame.select(state.endgame, frame)
        meas, looking = sel.meas, sel.looking
        level_thr = jax.tree.map(lambda x: x[sel.level], prep.look_thresholds)
        thresholds = jax.tree.map(lambda a, b: jnp.where(sel.evaluating, a, b), level_thr, prep.thresholds)
    est, smoother = _estimate(loop, trial, ctx, meas, frame, k_est, state)  # estimate, smooth
    with jax.named_scope("control"):  # law
        twist = law.command(trial.gains, ctx, meas, est)
    twist_ok = jnp.all(jnp.isfinite(twist))
    twist = jnp.where(twist_ok, twist, jnp.zeros_like(twist))
    with jax.named_scope("stop"):  # stop
        holds, residual = rule.check(thresholds, ctx, meas, est)
    held = jnp.where(holds & ~looking, state.held + 1, 0).astype(jnp.int32)
    converged, est_ok, look = held >= rule.hold, est.ok, None
    if endgame is not None:  # the per-frame rule starts the endgame; only a look's mean stops
        t_target = est.t_target if law.needs_estimate else None
        twist, converged, look, acted_on = endgame.decide(state.endgame, sel, est.d, t_target, twist, holds, converged)
        est_ok, twist_ok = est_ok | ~acted_on, twist_ok | ~acted_on
    code = _outcome(frame.valid, est_ok, twist_ok, converged)
    done = state.done
    stops_now = ~done & (code >= 0)
    moving = ~done & ~stops_now

    with jax.named_scope("plant"):  # plant
        new_plant = plant.step(state.plant, twist, loop.dt)
        new_tool = plant.tool_pose(new_plant)
        fault = plant.fault(new_plant)
    finite = jnp.all(jnp.isfinite(new_tool.rot)) & jnp.all(jnp.isfinite(new_tool.trans))
    late_code = jnp.where(~finite, Outcome.NONFINITE, jnp.where(fault > 0, fault, -1))
    faults_now = moving & (late_code >= 0)  # outcome

    lyap_now = _lyapunov(scene, prep, tool, loop.gamma)
    rate = (_lyapunov(scene, prep, new_tool, loop.gamma) - lyap_now) / loop.dt
    keep = moving & ~faults_now

    def unless_done(new, old):
        return None if new is None else jax.tree.map(lambda n, o: jnp.where(done, o, n), new, old)

    new_state = LoopState(
        plant=jax.tree.map(lambda n, o: jnp.where(keep, n, o), new_plant, state.plant),
        done=done | stops_now | faults_now,
        outcome=jnp.where(stops_now, code, jnp.where(faults_now, late_code, state.outcome)),
        steps=state.steps + moving.astype(jnp.int32),
        lyap_rate_max=jnp.where(keep, jnp.maximum(state.lyap_rate_max, rate), state.lyap_rate_max),
        lyap_rate_min=jnp.where(keep, jnp.minimum(state.lyap_rate_min, rate), state.lyap_rate_min),
        d_last=jnp.where(done, state.d_last, residual),
        twist=jnp.where(done, state.twist, twist),
        held=held,
        smoother=unless_done(smoother, state.smoother),
        endgame=unless_done(look, state.endgame),
        last_corners=unless_done(None if state.last_corners is None else frame.corners, state.last_corners),
    )
    # the next step's image, at the pose it starts from
    new_state = new_state._replace(frame=measure(plant, scene, trial, loop, prep, new_state, i + 1))
    out = None
    if loop.save.trajectory:
        out = dict(
            tool_rot=tool.rot,
            tool_trans=tool.trans,
            corners=frame.corners,
            d=residual,
            theta_est=est.theta,
            twist=twist,
            lyapunov=lyap_now,
            active=~done,
        )
        if endgame is not None:
            out.update(look_phase=state.endgame.phase, look_level=state.endgame.level)
    return new_state, out


def initial_state(plant: Plant, scene: Scene, trial: Trial, loop: Loop, prep: Prepared) -> LoopState:
    """The carry at step 0; a plant fault at the start (e.g. unreachable) ends the trial there."""
    dtype = scene.target.corners.dtype
    state0 = plant.init(prep.goal_tool.compose(trial.start))
    fault0 = plant.fault(state0)
    # a goal image whose features could not all be measured (tracking lost, out of view) ends
    # the trial before it starts, instead of servoing on fallback corners
    fault0 = jnp.where(prep.ctx.goal.valid, fault0, jnp.int32(Outcome.FEATURE_LOST))
    first_camera = plant.tool_pose(state0).compose(prep.mount)
    smoother = None if loop.smoother is None else loop.smoother.init(dtype)
    look = None
    if loop.endgame is not None:
        look = loop.endgame.init(scene.target.corners.shape[0], prep.samples.shape[:2], dtype)
    state = LoopState(
        plant=state0,
        done=fault0 > 0,
        outcome=jnp.where(fault0 > 0, fault0, Outcome.TIMEOUT).astype(jnp.int32),
        steps=jnp.int32(0),
        lyap_rate_max=jnp.asarray(-jnp.inf, dtype),
        lyap_rate_min=jnp.asarray(jnp.inf, dtype),
        d_last=jnp.zeros((), dtype),
        twist=jnp.zeros(6, dtype),
        held=jnp.int32(0),
        smoother=smoother,
        endgame=look,
        last_corners=detect(scene, first_camera),
    )
    return state._replace(frame=measure(plant, scene, trial, loop, prep, state, 0))


def check_compatible(scene: Scene, trial: Trial, loop: Loop) -> None:
    """Static checks (trace time) that the arguments, the estimator, the law and the target fit.

    Raises:
      ValueError: naming what is wrong (a batched trial, mixed dtypes, the law's gains type, the
        target's lines or corners).
    """
    if not isinstance(loop, Loop):
        raise ValueError(f"loop must be a jvs.loop.Loop, got {type(loop).__name__}")
    if jnp.ndim(trial.noise_px) != 0:
        raise ValueError(
            f"trial must be a single trial (noise_px of shape ()), got shape {jnp.shape(trial.noise_px)}: "
            "use run_batch (or jax.vmap) for a batch"
        )
    dtype = scene.target.corners.dtype
    for name, leaf in (
        ("trial.calibration.a_est", trial.calibration.a_est),
        ("trial.start.trans", trial.start.trans),
        ("trial.noise_px", trial.noise_px),
        ("scene.camera.a", scene.camera.a),
    ):
        if jnp.result_type(leaf) != dtype:
            raise ValueError(f"{name} is {jnp.result_type(leaf)} but the scene is {dtype}: build both with one dtype")
    law = control.LAWS[loop.law]
    if not isinstance(trial.gains, law.gains_type):
        raise ValueError(
            f"law {loop.law!r} needs trial.gains of type {law.gains_type.__name__}, got {type(trial.gains).__name__}"
        )
    est = epipolar.ESTIMATORS[loop.estimator]
    if not law.needs_estimate:  # the loop runs no estimator for this law: nothing to require
        return
    if est.needs_lines and not scene.target.lines_by_direction:
        raise ValueError(f"estimator {loop.estimator!r} needs a target with line directions (lines_by_direction)")
    n = scene.target.corners.shape[0]
    if n < est.min_points:
        raise ValueError(f"estimator {loop.estimator!r} needs at least {est.min_points} target corners, got {n}")


@jax.custom_jvp
def _not_differentiable(x):
    return x


@_not_differentiable.defjvp
def _not_differentiable_jvp(primals, tangents):
    raise ValueError(
        "a loop with rollout=EarlyExit() runs a lax.while_loop, which reverse-mode autodiff cannot pass: "
        "differentiate a loop with rollout=Scan() (a fixed horizon)"
    )


def _guard_float(x):
    return _not_differentiable(x) if jnp.issubdtype(jnp.result_type(x), jnp.floating) else x


def _roll_out(loop: Loop, body, state0: LoopState):
    """``(final state, trajectory or None)`` of ``body`` over the horizon, as ``loop.rollout`` says."""
    if isinstance(loop.rollout, EARLY_STOPPING):
        # vmap turns the predicate into "any trial of the batch still running", so a batch stops
        # once its slowest trial has
        def cond(carry):
            state, i = carry
            return ~state.done & (i < loop.max_steps)

        state, _ = jax.lax.while_loop(cond, lambda c: (body(c[0], c[1])[0], c[1] + 1), (state0, jnp.int32(0)))
        return state, None
    if loop.rollout.checkpoint:
        body = jax.checkpoint(body)
    return jax.lax.scan(body, state0, jnp.arange(loop.max_steps))


@lie.full_precision
def run_trial(plant: Plant, scene: Scene, trial: Trial, loop: Loop) -> Result:
    """Roll out one closed-loop trial.

    Args:
      plant: a :class:`jvs.plants.base.Plant`, shared by all trials.
      scene: camera, target and goal.
      trial: calibration, start, noise, key and gains of this trial.
      loop: how the trial runs (:class:`Loop`; named recipes in :mod:`jvs.recipes`).

    Returns:
      The trial's :class:`Result`.
    """
    check_compatible(scene, trial, loop)
    if isinstance(loop.rollout, EARLY_STOPPING):  # a gradient then says why it cannot pass
        scene, trial = jax.tree.map(_guard_float, (scene, trial))
    prep = prepare(scene, trial, loop)
    state0 = initial_state(plant, scene, trial, loop, prep)
    one_step = functools.partial(step, plant, scene, trial, loop, prep)

    def imaging_step(state: LoopState, i):  # a carry without the image: take it inside the step
        new, out = one_step(state._replace(frame=measure(plant, scene, trial, loop, prep, state, i)), i)
        return new._replace(frame=None), out

    body = one_step
    if isinstance(loop.rollout, Scan) and loop.rollout.checkpoint:
        # the reverse pass keeps the carry of every step, so it carries no image (the same key
        # and pose; the image each step ends with is unused and compiled away)
        body, state0 = imaging_step, state0._replace(frame=None)
    state, traj = _roll_out(loop, body, state0)
    if traj is not None:
        traj = dict(
            traj,
            goal_corners=prep.ctx.goal.corners,
            goal_tool_rot=prep.goal_tool.rot,
            goal_tool_trans=prep.goal_tool.trans,
        )
    return _result(plant, prep, state, traj)


def _result(plant: Plant, prep: Prepared, state: LoopState, traj=None) -> Result:
    """The :class:`Result` of a trial's final state (one trial)."""
    rot_err, trans_err = lie.pose_error(prep.goal_tool, plant.tool_pose(state.plant))
    return Result(
        outcome=state.outcome,
        steps=state.steps,
        rot_err_deg=jnp.rad2deg(rot_err),
        trans_err_mm=1e3 * trans_err,
        d_final=state.d_last,
        lyap_rate_max=state.lyap_rate_max,
        lyap_rate_min=state.lyap_rate_min,
        trajectory=traj,
    )


def run_batch(plant: Plant, scene: Scene, trials: Trial, loop: Loop) -> Result:
    """``run_trial`` vmapped over the leading axis of every leaf of ``trials``; with
    ``rollout=Refill(...)`` the batch runs as a queue (:func:`run_queue`), to the same results."""
    if isinstance(loop.rollout, Refill):
        return run_queue(plant, scene, trials, loop, slots=min(QUEUE_SLOTS, _leading(trials)))
    return jax.vmap(run_trial, in_axes=(None, None, 0, None))(plant, scene, trials, loop)


class _Queue(NamedTuple):
    """The carry of :func:`run_queue`: B slots over a queue of Q trials.

    Attributes:
      scene: (B,) each slot's scene, or None where the queue shares one.
      trial, prep, state: (B,) each slot's trial, what it prepared, and its loop state.
      i: (B,) int32 steps the slot's trial has run.
      index: (B,) int32 the slot's trial in the queue; Q for a free slot.
      next: () int32 the next trial of the queue to start.
      out: (Q,) :class:`Result`, each written at its trial's index once the trial has ended.
    """

    scene: Scene | None
    trial: Trial
    prep: Prepared
    state: LoopState
    i: jax.Array
    index: jax.Array
    next: jax.Array
    out: Result


def _leading(tree) -> int:
    sizes = {int(np.shape(x)[0]) if np.ndim(x) else -1 for x in jax.tree.leaves(tree)}
    if len(sizes) != 1 or -1 in sizes:
        raise ValueError(f"trials must have one leading batch axis on every leaf, got leading sizes {sorted(sizes)}")
    return sizes.pop()


#: :func:`run_batch`'s slots with a :class:`Refill` rollout (capped at the batch size)
QUEUE_SLOTS = 256


@lie.full_precision
def run_queue(
    plant: Plant,
    scene: Scene,
    trials: Trial,
    loop: Loop,
    slots: int = QUEUE_SLOTS,
    n=None,
    scene_per_trial: bool = False,
) -> Result:
    """Run a batch of trials as a queue over ``slots`` slots (:class:`Refill`).

    The slots step together (one vmapped :func:`step`, each slot at its own step index); when a
    trial ends (stopped, faulted or at the horizon) its result is written at its own index and,
    once ``loop.rollout.refill`` slots are free, the next trials of the queue start in them.
    Nothing in a slot reads another slot and a trial sees the same step indices, keys and
    thresholds wherever it runs, so its result is bitwise independent of the other trials, of
    its place in the queue, of Q and of ``n`` (for given ``slots`` and ``refill``, the compiled
    shapes). Against :func:`run_trial` alone or a vmapped batch it agrees in law, not in bits:
    XLA compiles other shapes to other kernels, and a closed loop under noise amplifies their
    last-bit differences.

    Args:
      plant, scene: shared by all trials.
      trials: (Q,) a batched :class:`Trial`.
      loop: its ``rollout`` a :class:`Refill`.
      slots: trials stepped together (more than Q leaves some idle); a trial's result depends on ``slots`` and
        ``loop.rollout.refill`` (the compiled shapes), not on Q, ``n`` or its place in the queue.
      n: () int, run only the first ``n`` trials (the rest is padding of a fixed-shape queue;
        their results stay zero); None: all Q.
      scene_per_trial: ``scene`` has a leading axis Q too, one scene per trial (e.g. each
        trial's own true camera); False: one scene for all.

    Returns:
      (Q,) :class:`Result` in queue order (no trajectory).
    """
    if not isinstance(loop.rollout, Refill):
        raise ValueError(f"loop.rollout must be a Refill for run_queue, got {type(loop.rollout).__name__}")
    q = _leading(trials)
    slots = int(slots)
    k = min(loop.rollout.refill, slots)
    if scene_per_trial and _leading(scene) != q:
        raise ValueError(f"scene_per_trial: the scene's leading axis must be the {q} trials', got {_leading(scene)}")
    first = functools.partial(jax.tree.map, lambda x: x[0])
    one_scene = first(scene) if scene_per_trial else scene
    check_compatible(one_scene, first(trials), loop)
    scene, trials = jax.tree.map(_guard_float, (scene, trials))  # a gradient says why it cannot pass
    n = jnp.asarray(q if n is None else n, jnp.int32)
    # the queue's items: (scene, trial) pairs where each trial has its own scene
    items = (scene, trials) if scene_per_trial else (None, trials)

    def start(sc, trial):
        sc = scene if sc is None else sc
        prep = prepare(sc, trial, loop)
        return prep, initial_state(plant, sc, trial, loop, prep)

    def advance(sc, trial, prep, state, i):
        return step(plant, scene if sc is None else sc, trial, loop, prep, state, i)[0]

    def zeros(shape_tree, lead):
        return jax.tree.map(lambda s: jnp.zeros((lead, *s.shape), s.dtype), shape_tree)

    prep_s, state_s = jax.eval_shape(start, *first(items))
    slot_items = zeros(first(items), slots)
    c0 = _Queue(
        scene=slot_items[0],
        trial=slot_items[1],
        prep=zeros(prep_s, slots),
        state=zeros(state_s, slots),
        i=jnp.zeros(slots, jnp.int32),
        index=jnp.full(slots, q, jnp.int32),
        next=jnp.int32(0),
        out=zeros(jax.eval_shape(lambda p, s: _result(plant, p, s), prep_s, state_s), q),
    )

    def refill(c: _Queue) -> _Queue:  # start the next k trials in the first k free slots
        pos = jnp.nonzero(c.index >= q, size=k, fill_value=slots)[0]
        ids = c.next + jnp.arange(k, dtype=jnp.int32)
        ok = (pos < slots) & (ids < n)
        sc, trial = jax.tree.map(lambda x: x[jnp.minimum(ids, q - 1)], items)
        prep, state = jax.vmap(start)(sc, trial)
        dst = jnp.where(ok, pos, slots)  # slots: dropped

        def put(old, new):
            return old.at[dst].set(new, mode="drop")

        return c._replace(
            scene=jax.tree.map(put, c.scene, sc),
            trial=jax.tree.map(put, c.trial, trial),
            prep=jax.tree.map(put, c.prep, prep),
            state=jax.tree.map(put, c.state, state),
            i=put(c.i, jnp.zeros(k, jnp.int32)),
            index=put(c.index, ids),
            next=c.next + jnp.sum(ok, dtype=jnp.int32),
        )

    def run_step(c: _Queue) -> _Queue:  # one control period in every slot
        state = jax.vmap(advance)(c.scene, c.trial, c.prep, c.state, c.i)
        i = c.i + 1
        ended = (c.index < q) & (state.done | (i >= loop.max_steps))

        def write(out):
            res = jax.vmap(functools.partial(_result, plant))(c.prep, state)
            dst = jnp.where(ended, c.index, q)  # q: dropped
            return jax.tree.map(lambda o, r: o.at[dst].set(r, mode="drop"), out, res)

        out = jax.lax.cond(jnp.any(ended), write, lambda out: out, c.out)
        return c._replace(state=state, i=i, index=jnp.where(ended, q, c.index), out=out)

    def stepping(c: _Queue):  # until min(k, waiting) slots are free for waiting trials, or all ended
        free = jnp.sum(c.index >= q, dtype=jnp.int32)
        waiting = n - c.next
        return jnp.where(waiting > 0, free < jnp.minimum(jnp.int32(k), waiting), jnp.any(c.index < q))

    def phase(c: _Queue) -> _Queue:  # refill, then step all slots until the next refill is due
        # Two nested loops rather than one loop around a cond(refill, step): the slots' trials,
        # scenes and contexts pass through the inner loop unchanged, where a cond's branches
        # would return copies of the whole carry every step (2x the cost per slot-step, measured).
        return jax.lax.while_loop(stepping, run_step, refill(c))

    def running(c: _Queue):  # on entry to a phase, a refill is always due (see stepping)
        return (c.next < n) | jnp.any(c.index < q)

    return jax.lax.while_loop(running, phase, c0).out


# --------------------------------------------------------------------------- conveniences


def default_scene(dtype=jnp.float32, distance: float = 0.5) -> Scene:
    """The paper-like target seen head-on from ``distance`` m by a 640×480, f = 500 px camera."""
    from jvs import targets

    a = cam.intrinsics(500.0, 500.0, 320.0, 240.0, dtype=dtype)
    return Scene(
        camera=cam.Camera(a),
        target=targets.paper_target(dtype=dtype),
        goal_camera=lie.Pose(jnp.eye(3, dtype=dtype), jnp.array([0.0, 0.0, -distance], dtype)),
    )


def make_trial(
    a_est,
    start_rotvec=(0.0, 0.0, 0.0),
    start_trans=(0.0, 0.0, 0.0),
    r_tilde_rotvec=(0.0, 0.0, 0.0),
    t_tilde=(0.0, 0.0, 0.0),
    noise_px: float = 0.0,
    seed: int = 0,
    gains: control.Gains | None = None,
    dtype=jnp.float32,
) -> Trial:
    """Build one :class:`Trial` from plain numbers, validating them (API boundary).

    Args:
      a_est: (3, 3) believed intrinsics (upper triangular, positive focal lengths, A[2, 2] = 1).
      start_rotvec: (3,) initial tool rotation relative to the goal tool, a rotation vector in
        **radians** (the configs' ``start_rotvec_deg`` is in degrees).
      start_trans: (3,) initial tool translation (m), goal tool frame.
      r_tilde_rotvec: (3,) mount rotation error R̃ (eq 11), rotation vector in radians.
      t_tilde: (3,) mount translation error T̃ (m).
      noise_px: pixel noise σ (px), a finite number ≥ 0.
      seed: non-negative integer seed of the trial's noise.
      gains: the law's gains (default: :meth:`jvs.control.Gains.default`).
      dtype: float dtype of every array (match the scene's).
    """
    cam.check_intrinsics(a_est, "a_est")
    for name, v in (
        ("start_rotvec", start_rotvec),
        ("start_trans", start_trans),
        ("r_tilde_rotvec", r_tilde_rotvec),
        ("t_tilde", t_tilde),
    ):
        try:
            arr = np.asarray(v, np.float64)
        except (TypeError, ValueError):
            raise ValueError(f"{name} must be a finite 3-vector, got {v!r}") from None
        if arr.shape != (3,) or not np.all(np.isfinite(arr)):
            raise ValueError(f"{name} must be a finite 3-vector, got {v!r}")
    for name, v in (("start_rotvec", start_rotvec), ("r_tilde_rotvec", r_tilde_rotvec)):
        if np.linalg.norm(np.asarray(v, np.float64)) > np.pi + 1e-9:
            raise ValueError(f"{name} is a rotation vector in radians; its angle must be ≤ π, got {v!r}")
    if (
        isinstance(noise_px, bool)
        or not isinstance(noise_px, (int, float, np.floating, np.integer))
        or not (np.isfinite(noise_px) and noise_px >= 0)
    ):
        raise ValueError(f"noise_px must be a finite number ≥ 0, got {noise_px!r}")
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise ValueError(f"seed must be a non-negative integer, got {seed!r}")
    return Trial(
        calibration=cam.Calibration(
            a_est=jnp.asarray(a_est, dtype),
            r_tilde=lie.so3_exp(jnp.asarray(r_tilde_rotvec, dtype)),
            t_tilde=jnp.asarray(t_tilde, dtype),
        ),
        start=lie.Pose(lie.so3_exp(jnp.asarray(start_rotvec, dtype)), jnp.asarray(start_trans, dtype)),
        noise_px=jnp.asarray(noise_px, dtype),
        key=jax.random.PRNGKey(seed),
        gains=gains if gains is not None else control.Gains.default(dtype),
    )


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
