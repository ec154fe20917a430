"""One closed-loop trial as a pure function rolled out with ``lax.scan``; batch with ``jax.vmap``.

Per control period: the plant's tool pose carries the true camera (through the mount, eq 11);
the camera images the target with fresh pixel noise; the estimator turns the current and the
target image into H∞, θ, axis, directions and d(T) using ``a_est`` only; the law commands a tool
twist; the plant holds it for one period. The trial stops by the paper's rule (d(T) below a
threshold, and here also θ below one), or ends with an outcome code (:mod:`jvs.outcomes`).

Only the metrics (errors, Lyapunov function) read the true pose; the controller never does.
"""

from __future__ import annotations

import dataclasses
import functools
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from jvs import camera as cam
from jvs import control, dwell, epipolar, filtering, lie, render, stability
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
class LoopConfig:
    """Static settings of the loop: a pytree with no leaves, so ``jax.jit(run_trial)`` treats it
    as static (hashable; a change recompiles).

    Attributes:
      estimator: a name of :data:`jvs.epipolar.ESTIMATORS` ("vanishing" (the paper's),
        "essential", "oracle" (analysis only)).
      law: a name of :data:`jvs.control.LAWS` ("taylor_ostrowski", "ibvs"); the trial's gains
        must be of that law's gains type.
      max_steps: step limit.
      dt: control period (s).
      samples_per_edge: image samples per edge for the line fits (≥ 2: the corners).
      stop_d_px: stop when d(T) drops below this (the paper's rule) ...
      stop_theta_deg: ... and the estimated θ below this (180 gives the paper's rule alone;
        d(T) is blind to rotation, so a pure-rotation start would stop at once).
      stop_noise_factor: k of the noise-aware stop rule: the d(T) threshold is
        ``max(stop_d_px, k · 2√N · σ̂)``, with σ̂ the pixel noise estimated from the goal image's
        line fits (:func:`jvs.epipolar.edge_noise_px`) and ``2√N σ̂`` d(T)'s noise floor for N
        corners noisy in both images. 0 (default) is the paper's fixed threshold. With
        ``floor_samples`` > 0, d₀ is measured, and the θ threshold is also
        ``max(stop_theta_deg, k · θ₀)`` with θ₀ the measured RMS θ̂ at the goal.
      stop_feature_px: the feature-error rule of image-based laws (``control.LAWS[law].stop`` is
        :func:`jvs.control.stop_feature`): stop when ‖s − s*‖ (stacked corners, px) drops below
        this. The law declares which rule it uses (``stop_d_px``/``stop_theta_deg`` or this).
      gamma: weight of ‖T‖² in the Lyapunov function (1/m²), for the metrics.
      keep_trajectory: also return per-step arrays.
      oracle_noise: perturbation (rad) of the oracle estimator.
      floor_samples: K > 0 measures d(T)'s noise floor d₀ before the first step, from the
        pixels alone: K synthetic frames at the goal (the goal image plus √2·σ̂ white noise, σ̂
        the goal image's line-fit noise) through the trial's own estimator, ``d₀ = RMS d``
        (times ``√(g/(2 − g))`` with the filter's gain g). 0 (default): ``d₀ = 2√N σ̂``, the
        pixel noise alone (which misses the error of H∞, the larger part).
      debias_d: the law and the stop rule see ``√max(d² − d₀², 0)`` instead of d: near the goal
        the commanded speed then falls to 0 instead of to ``k_v d₀`` in a random direction.
      stop_hold: the stop rule must hold on this many consecutive steps (1: the first one, the
        paper's); under noise a single frame's d(T) can dip below the threshold far from the
        goal, several in a row hardly ever.
      filter_gain: g of the temporal filter (:mod:`jvs.filtering`): each step's estimate is fused
        with the last one carried forward by the commanded twist, weight g on the new one; 1
        (default) is no filter. Not applied to estimators that read the truth.
      goal_frames: the goal image is the mean of this many frames taken at rest at the goal
        (independent noise each; 1, default: one frame, the paper's). Its noise is a bias that no
        controller removes: the loop servos to where the current image matches it.
      dwell_frames: K > 0 ends the servo with look-and-move (:mod:`jvs.dwell`): once the stop
        rule holds on single frames, the loop alternates K frames at rest, whose mean is
        estimated once, with ``dwell_move_steps`` steps of the law's twist for that estimate;
        the trial converges when the rule holds on a mean, with the thresholds of K-frame means
        (``stop_noise_factor`` times their floor, measured with ``floor_samples``). 0
        (default): the paper's loop, which stops on the first frame the rule holds for.
      dwell_move_steps: m, steps of each move (``k_v m dt`` of the way per pixel of d(T)).
      dwell_rotation_steps: the first this many steps of each move also carry the law's rotation
        (``k_ω · this · dt`` of θ̂ per move); 0 (default): all m. d(T) is a weak measure of the
        translation along the optical axis (a few px per mm), so a move needs more steps for the
        translation than for the rotation.
      dwell_levels: L ≥ 1 look lengths: level j looks for ``dwell_frames · dwell_growthʲ``
        frames; a look whose mean meets its level's rule below the last moves nothing and the
        next look is one level longer; only the last level stops the trial (:mod:`jvs.dwell`).
        1 (default): every look has ``dwell_frames``.
      dwell_growth: g, the factor from one level's look length to the next (default 4: each
        level's floor is half the last's).
      dwell_adapt: (default on) scale each move's translation by a secant step on the looks' signed parallax
        ``d · t_target`` (:func:`jvs.dwell.adapt`): the share of the way a move covers differs
        several-fold between depth and lateral errors.
      checkpoint: rematerialise each step in the reverse pass (``jax.checkpoint`` on the scan
        body): reverse-mode memory per trial-step falls from ≈ 31 kB to the carry's ≈ 50 B for
        about 1.8× the time per gradient (BENCHMARKS.md, session 3); no effect on values.
      early_exit: end the rollout once the trial (under vmap: every trial of the batch) has
        stopped, with a ``lax.while_loop``; faster for sweeps, but not reverse-differentiable
        and ignored with ``keep_trajectory``.
    """

    estimator: str = "vanishing"
    law: str = "taylor_ostrowski"
    max_steps: int = 400
    dt: float = 0.04
    samples_per_edge: int = 8
    stop_d_px: float = 1.0
    stop_theta_deg: float = 0.5
    stop_noise_factor: float = 0.0
    stop_feature_px: float = 1.0
    gamma: float = 1.0
    keep_trajectory: bool = False
    oracle_noise: float = 0.0
    floor_samples: int = 0
    debias_d: bool = False
    stop_hold: int = 1
    filter_gain: float = 1.0
    goal_frames: int = 1
    dwell_frames: int = 0
    dwell_move_steps: int = 6
    dwell_rotation_steps: int = 0
    dwell_levels: int = 1
    dwell_growth: int = 4
    dwell_adapt: bool = True
    checkpoint: bool = False
    early_exit: bool = False

    def __post_init__(self):
        checks = (
            ("estimator", self.estimator in epipolar.ESTIMATORS, f"one of {list(epipolar.ESTIMATORS)}"),
            ("law", self.law in control.LAWS, f"one of {list(control.LAWS)}"),
            ("max_steps", isinstance(self.max_steps, int) and self.max_steps >= 1, "an integer ≥ 1"),
            ("dt", self.dt > 0, "> 0"),
            (
                "samples_per_edge",
                isinstance(self.samples_per_edge, int) and self.samples_per_edge >= 2,
                "an integer ≥ 2 (the two corners)",
            ),
            ("stop_d_px", self.stop_d_px >= 0, "≥ 0"),
            ("stop_theta_deg", 0 <= self.stop_theta_deg <= 180, "in [0, 180]"),
            ("stop_noise_factor", self.stop_noise_factor >= 0, "≥ 0"),
            ("stop_feature_px", self.stop_feature_px >= 0, "≥ 0"),
            ("gamma", self.gamma >= 0, "≥ 0"),
            ("oracle_noise", self.oracle_noise >= 0, "≥ 0"),
            ("floor_samples", isinstance(self.floor_samples, int) and self.floor_samples >= 0, "an integer ≥ 0"),
            ("stop_hold", isinstance(self.stop_hold, int) and self.stop_hold >= 1, "an integer ≥ 1"),
            ("filter_gain", 0 < self.filter_gain <= 1, "in (0, 1]"),
            ("goal_frames", isinstance(self.goal_frames, int) and self.goal_frames >= 1, "an integer ≥ 1"),
            ("dwell_frames", isinstance(self.dwell_frames, int) and self.dwell_frames >= 0, "an integer ≥ 0"),
            (
                "dwell_move_steps",
                isinstance(self.dwell_move_steps, int) and self.dwell_move_steps >= 1,
                "an integer ≥ 1",
            ),
            (
                "dwell_rotation_steps",
                isinstance(self.dwell_rotation_steps, int) and 0 <= self.dwell_rotation_steps <= self.dwell_move_steps,
                "an integer in [0, dwell_move_steps]",
            ),
            ("dwell_levels", isinstance(self.dwell_levels, int) and self.dwell_levels >= 1, "an integer ≥ 1"),
            ("dwell_growth", isinstance(self.dwell_growth, int) and self.dwell_growth >= 2, "an integer ≥ 2"),
            (
                "filter_gain",
                self.dwell_frames == 0 or self.filter_gain == 1,
                "1 (no filter) with dwell_frames > 0 (look-and-move averages at rest instead)",
            ),
        )
        for name, ok, rule in checks:
            if not ok:
                raise ValueError(f"{name} must be {rule}, got {getattr(self, name)!r}")


# every field static: a pytree without leaves, part of the treedef (and so of jit's cache key)
jax.tree_util.register_dataclass(
    LoopConfig, data_fields=[], meta_fields=[f.name for f in dataclasses.fields(LoopConfig)]
)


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


class LoopState(NamedTuple):
    """The carry of the rollout (one trial).

    Attributes:
      plant: the plant's state.
      done: () bool, the trial has ended (stopped or faulted).
      outcome: () int32 :class:`jvs.outcomes.Outcome` (TIMEOUT until the trial ends otherwise).
      steps: () int32 control periods taken.
      lyap_rate_max, lyap_rate_min: () extremes of the Lyapunov function's rate so far.
      d_last: () the last d(T) while running.
      memory: the temporal filter's :class:`jvs.filtering.Memory` (unused with ``filter_gain`` 1).
      twist: (6,) the last commanded twist (the filter's prediction input).
      held: () int32 consecutive steps the stop rule has held (``stop_hold``).
      look: the look-and-move endgame's :class:`jvs.dwell.Look` (unused with ``dwell_frames`` 0).
      last_corners: (N, 2) the last frame's tracked corners, the tracker's prediction for the
        next frame (image mode); None for the ideal camera.
    """

    plant: Any
    done: jax.Array
    outcome: jax.Array
    steps: jax.Array
    lyap_rate_max: jax.Array
    lyap_rate_min: jax.Array
    d_last: jax.Array
    memory: filtering.Memory
    twist: jax.Array
    held: jax.Array
    look: dwell.Look
    last_corners: jax.Array | None = None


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
      stop_theta: () the θ threshold of the stop rule (rad).
      stop_d: () the d(T) threshold of the stop rule (px), noise-aware with ``stop_noise_factor``.
      d_floor: () d(T)'s noise floor d₀ (px; see ``LoopConfig.floor_samples``).
      stop_theta_look, stop_d_look, d_floor_look: (L,) the same for the mean of a look at each
        of the ``LoopConfig.dwell_levels`` levels (``dwell_frames · dwell_growthʲ`` frames at
        rest; (1,) the per-frame values without look-and-move).
    """

    mount: lie.Pose
    goal_tool: lie.Pose
    samples: jax.Array
    ctx: epipolar.Context
    key_run: jax.Array
    stop_theta: jax.Array
    stop_d: jax.Array
    d_floor: jax.Array
    stop_theta_look: jax.Array
    stop_d_look: jax.Array
    d_floor_look: jax.Array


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


def prepare(scene: Scene, trial: Trial, cfg: LoopConfig) -> Prepared:
    """The per-trial constants of :func:`run_trial`: the goal image and the estimator context."""
    dtype = scene.target.corners.dtype
    samples = scene.target.edge_samples(cfg.samples_per_edge)
    key_goal, key_run = jax.random.split(trial.key)
    goal_corners = detect(scene, scene.goal_camera)

    def goal_frame(key):
        return observe(scene, scene.goal_camera, samples, key, trial.noise_px, goal_corners, cfg.samples_per_edge)

    if cfg.goal_frames == 1:
        goal_meas = goal_frame(key_goal)
    else:  # the mean of frames at rest (goal_frames), summed one frame at a time (memory O(1))

        def add_frame(acc, key):
            frame = goal_frame(key)
            return (acc[0] + frame.corners, acc[1] + frame.edge_samples, acc[2] & frame.valid), None

        shape = jax.eval_shape(goal_frame, key_goal)
        zero = (jnp.zeros_like(shape.corners), jnp.zeros_like(shape.edge_samples), jnp.array(True))
        (corners, edges, valid), _ = jax.lax.scan(add_frame, zero, jax.random.split(key_goal, cfg.goal_frames))
        goal_meas = cam.Measurement(corners / cfg.goal_frames, edges / cfg.goal_frames, valid)
    ctx = epipolar.make_context(trial.calibration.a_est, goal_meas, scene.target.lines_by_direction)
    theta_rule = jnp.deg2rad(jnp.asarray(cfg.stop_theta_deg, dtype))  # the configured θ threshold

    def thresholds(frames: int):
        d_floor, theta_floor = noise_floor(scene, trial, cfg, ctx, frames)
        stop_d, stop_th = jnp.asarray(cfg.stop_d_px, dtype), theta_rule
        if cfg.stop_noise_factor > 0:
            stop_d = jnp.maximum(stop_d, cfg.stop_noise_factor * d_floor)
            if cfg.floor_samples > 0:  # θ̂'s threshold from its measured floor too
                stop_th = jnp.maximum(stop_th, cfg.stop_noise_factor * theta_floor)
        return stop_th, stop_d, d_floor

    stop_theta, stop_d, d_floor = thresholds(1)
    if cfg.dwell_frames > 0:  # per look level (dwell.level_frames)
        levels = [thresholds(k) for k in dwell.level_frames(cfg.dwell_frames, cfg.dwell_levels, cfg.dwell_growth)]
        look = tuple(jnp.stack([jnp.asarray(x, dtype) for x in xs]) for xs in zip(*levels))
    else:
        look = tuple(jnp.asarray(x, dtype)[None] for x in (stop_theta, stop_d, d_floor))
    return Prepared(
        mount=cam.mount_pose(trial.calibration),
        goal_tool=goal_tool_pose(scene, trial.calibration),
        samples=samples,
        ctx=ctx,
        key_run=key_run,
        stop_theta=stop_theta,
        stop_d=stop_d,
        d_floor=d_floor,
        stop_theta_look=look[0],
        stop_d_look=look[1],
        d_floor_look=look[2],
    )


def noise_floor(
    scene: Scene, trial: Trial, cfg: LoopConfig, ctx: epipolar.Context, frames: int = 1
) -> tuple[jax.Array, jax.Array]:
    """The noise floors d₀ (px) of d(T) and θ₀ (rad) of θ̂ at the goal, from the goal image and σ̂
    only (no truth), for a current image that is the mean of ``frames`` frames.

    The current and goal images differ by noise of ``σ_pair = σ̂ √(1/frames + 1/goal_frames)``,
    with σ̂ the per-frame noise (the goal image's line-fit noise times √goal_frames). With
    ``cfg.floor_samples`` 0, ``d₀ = √(2N) σ_pair`` (2N coordinates; ``2√N σ̂`` for two single
    frames) and θ₀ = 0 (unknown); otherwise the RMS d(T) and θ̂ of the trial's estimator on K
    synthetic goal frames, the goal measurement plus white noise of ``σ_pair``, times the filter's
    ``√(g/(2 − g))``.
    """
    estimator = epipolar.ESTIMATORS[cfg.estimator]
    n_corners = scene.target.corners.shape[0]
    sigma = ctx.noise_px * float(np.sqrt(cfg.goal_frames * (1.0 / frames + 1.0 / cfg.goal_frames)))
    pixel_floor = float(np.sqrt(2.0 * n_corners)) * sigma
    if cfg.floor_samples == 0 or estimator.reads_truth or not control.LAWS[cfg.law].needs_estimate:
        return pixel_floor, jnp.zeros_like(pixel_floor)
    goal = ctx.goal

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
    keys = jax.random.split(jax.random.fold_in(trial.key, 0x0F100), cfg.floor_samples)
    d, theta = jax.vmap(floor_of)(keys)
    scale = float(np.sqrt(cfg.filter_gain / (2.0 - cfg.filter_gain))) if cfg.filter_gain < 1 else 1.0
    return scale * jnp.sqrt(jnp.mean(d * d)), scale * jnp.sqrt(jnp.mean(theta * theta))


def _lyapunov(scene: Scene, prep: Prepared, tool: lie.Pose, gamma: float) -> jax.Array:
    """Eq 12 at the true camera of a tool pose (a metric: reads the truth)."""
    return stability.lyapunov(scene.goal_camera.inverse().compose(tool.compose(prep.mount)), gamma)


def step(plant: Plant, scene: Scene, trial: Trial, cfg: LoopConfig, prep: Prepared, state: LoopState, i):
    """One control period: image, estimate, command, move; the stop rule and faults.

    Returns:
      ``(state, out)``: the next :class:`LoopState` and the per-step dict of
      ``cfg.keep_trajectory`` (None without).
    """
    estimator = epipolar.ESTIMATORS[cfg.estimator]
    law = control.LAWS[cfg.law]
    tool = plant.tool_pose(state.plant)
    cam_pose = tool.compose(prep.mount)
    k_img, k_est = jax.random.split(jax.random.fold_in(prep.key_run, i))
    with jax.named_scope("observe"):
        meas = observe(scene, cam_pose, prep.samples, k_img, trial.noise_px, state.last_corners, cfg.samples_per_edge)
    ctx = prep.ctx
    if estimator.reads_truth or law.reads_truth(trial.gains):  # analysis only: handed the true pose
        noise = jnp.asarray(cfg.oracle_noise, prep.samples.dtype)
        ctx = dataclasses.replace(
            ctx, truth=epipolar.Truth(scene.goal_camera.inverse().compose(cam_pose), scene.camera.a, noise)
        )
    # look-and-move (dwell_frames > 0): at rest, frames are summed and their mean estimated once
    endgame = cfg.dwell_frames > 0
    level = state.look.level
    frames = dwell.frames_of(level, cfg.dwell_frames, cfg.dwell_levels, cfg.dwell_growth) if endgame else 1
    look = dwell.add(state.look, meas) if endgame else state.look
    evaluating = endgame & (state.look.phase == frames - 1)
    looking = endgame & (state.look.phase != dwell.SERVO)
    if endgame:
        meas_used = jax.tree.map(lambda m, c: jnp.where(evaluating, m, c), dwell.mean(look, frames), meas)
    else:
        meas_used = meas
    memory = state.memory
    if law.needs_estimate:  # a law that needs no pose estimate (IBVS) runs none
        with jax.named_scope("estimate"):
            est = estimator.estimate(ctx, meas_used, k_est)
            if cfg.filter_gain < 1 and not estimator.reads_truth:
                predicted = filtering.predict(memory, state.twist, cfg.dt, ctx)
                est, memory = filtering.fuse(predicted, est, cfg.filter_gain, ctx, meas)
        if cfg.debias_d:  # d(T) with its noise floor removed (in quadrature)
            excess = est.d**2 - jnp.where(evaluating, prep.d_floor_look[level], prep.d_floor) ** 2
            pos = excess > 0
            est = dataclasses.replace(est, d=jnp.where(pos, jnp.sqrt(jnp.where(pos, excess, 1.0)), 0.0))
    else:
        est = control.no_estimate(prep.samples.dtype)
    with jax.named_scope("control"):
        twist = law.command(trial.gains, ctx, meas_used, est)
    twist_ok = jnp.all(jnp.isfinite(twist))
    twist = jnp.where(twist_ok, twist, jnp.zeros_like(twist))

    dtype = prep.samples.dtype
    thresholds = control.StopThresholds(
        jnp.where(evaluating, prep.stop_d_look[level], prep.stop_d),
        jnp.where(evaluating, prep.stop_theta_look[level], prep.stop_theta),
        jnp.asarray(cfg.stop_feature_px, dtype),
    )
    rule, residual = law.stop(trial.gains, ctx, meas_used, est, thresholds)  # the law's own rule
    held = jnp.where(rule & ~looking, state.held + 1, 0).astype(jnp.int32)
    converged = held >= cfg.stop_hold
    if endgame:  # the per-frame rule starts the endgame; only a look's mean may stop the trial
        last_level = level == cfg.dwell_levels - 1
        advance = evaluating & rule & ~last_level  # no move: the next look one level longer
        if cfg.dwell_adapt and law.needs_estimate:
            v_gain, s_now = dwell.adapt(state.look, est.d, est.t_target)
            twist = jnp.concatenate([twist[:3], jnp.where(evaluating, v_gain, 1.0) * twist[3:]])
            look = dataclasses.replace(
                look,
                v_gain=jnp.where(evaluating & ~advance, v_gain, look.v_gain),
                # after a level change the next secant has no move to compare with
                s_prev=jnp.where(advance, 0.0, jnp.where(evaluating, s_now, look.s_prev)),
            )
        twist = jnp.where(advance, 0.0, twist)
        look = dataclasses.replace(
            look,
            phase=dwell.next_phase(state.look.phase, converged, frames, cfg.dwell_move_steps, skip_move=advance),
            twist=jnp.where(evaluating, twist, state.look.twist),
            level=level + advance.astype(jnp.int32),
        )
        converged = evaluating & rule & last_level
        # at rest while looking; the held twist while moving, its rotation for the first steps
        move_step = state.look.phase - (frames - 1)  # 0 on the look's last frame
        rotating = move_step < (cfg.dwell_rotation_steps or cfg.dwell_move_steps)
        held_twist = jnp.where(evaluating, twist, state.look.twist)
        held_twist = jnp.concatenate([jnp.where(rotating, held_twist[:3], 0.0), held_twist[3:]])
        twist = jnp.where(looking & (move_step < 0), 0.0, jnp.where(looking, held_twist, twist))
        estimated = ~looking | evaluating  # a look's other frames are not estimated for use
        est_ok = est.ok | ~estimated
        twist_ok = twist_ok | ~estimated
    else:
        est_ok = est.ok
    code = jnp.where(
        ~meas.valid,
        Outcome.FEATURE_LOST,
        jnp.where(~est_ok | ~twist_ok, Outcome.DEGENERATE, jnp.where(converged, Outcome.CONVERGED, -1)),
    )
    done = state.done
    stops_now = ~done & (code >= 0)
    moving = ~done & ~stops_now

    with jax.named_scope("plant"):
        new_plant = plant.step(state.plant, twist, cfg.dt)
        new_tool = plant.tool_pose(new_plant)
        fault = plant.fault(new_plant)
    finite = jnp.all(jnp.isfinite(new_tool.rot)) & jnp.all(jnp.isfinite(new_tool.trans))
    late_code = jnp.where(~finite, Outcome.NONFINITE, jnp.where(fault > 0, fault, -1))
    faults_now = moving & (late_code >= 0)

    lyap_now = _lyapunov(scene, prep, tool, cfg.gamma)
    rate = (_lyapunov(scene, prep, new_tool, cfg.gamma) - lyap_now) / cfg.dt
    keep = moving & ~faults_now
    new_state = LoopState(
        plant=jax.tree.map(lambda n, o: jnp.where(keep, n, o), new_plant, state.plant),
        done=done | stops_now | faults_now,
        outcome=jnp.where(stops_now, code, jnp.where(faults_now, late_code, state.outcome)),
        steps=state.steps + moving.astype(jnp.int32),
        lyap_rate_max=jnp.where(keep, jnp.maximum(state.lyap_rate_max, rate), state.lyap_rate_max),
        lyap_rate_min=jnp.where(keep, jnp.minimum(state.lyap_rate_min, rate), state.lyap_rate_min),
        d_last=jnp.where(done, state.d_last, residual),
        last_corners=None if state.last_corners is None else jnp.where(done, state.last_corners, meas.corners),
        memory=jax.tree.map(lambda n, o: jnp.where(done, o, n), memory, state.memory),
        twist=jnp.where(done, state.twist, twist),
        held=held,
        look=jax.tree.map(lambda n, o: jnp.where(done, o, n), look, state.look),
    )
    out = None
    if cfg.keep_trajectory:
        out = dict(
            tool_rot=tool.rot,
            tool_trans=tool.trans,
            corners=meas.corners,
            d=residual,
            theta_est=est.theta,
            twist=twist,
            lyapunov=lyap_now,
            active=~done,
            look_phase=state.look.phase,
            look_level=state.look.level,
        )
    return new_state, out


def initial_state(plant: Plant, scene: Scene, trial: Trial, prep: Prepared) -> LoopState:
    """The carry at step 0; a plant fault at the start (e.g. unreachable) ends the trial there."""
    dtype = scene.target.corners.dtype
    state0 = plant.init(prep.goal_tool.compose(trial.start))
    fault0 = plant.fault(state0)
    # a goal image whose features could not all be measured (tracking lost, out of view) ends
    # the trial before it starts, instead of servoing on fallback corners
    fault0 = jnp.where(prep.ctx.goal.valid, fault0, jnp.int32(Outcome.FEATURE_LOST))
    first_camera = plant.tool_pose(state0).compose(prep.mount)
    return LoopState(
        plant=state0,
        done=fault0 > 0,
        outcome=jnp.where(fault0 > 0, fault0, Outcome.TIMEOUT).astype(jnp.int32),
        steps=jnp.int32(0),
        lyap_rate_max=jnp.asarray(-jnp.inf, dtype),
        lyap_rate_min=jnp.asarray(jnp.inf, dtype),
        d_last=jnp.zeros((), dtype),
        last_corners=detect(scene, first_camera),
        memory=filtering.Memory.empty(dtype),
        twist=jnp.zeros(6, dtype),
        held=jnp.int32(0),
        look=dwell.Look.empty(scene.target.corners.shape[0], prep.samples.shape[:2], dtype),
    )


def check_compatible(scene: Scene, trial: Trial, cfg: LoopConfig) -> None:
    """Static checks (trace time) that the arguments, the estimator, the law and the target fit.

    Raises:
      ValueError: naming what is wrong (a batched trial, mixed dtypes, the law's gains type, the
        target's lines or corners).
    """
    if not isinstance(cfg, LoopConfig):
        raise ValueError(f"cfg must be a LoopConfig, got {type(cfg).__name__}")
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
    law = control.LAWS[cfg.law]
    if not isinstance(trial.gains, law.gains_type):
        raise ValueError(
            f"law {cfg.law!r} needs trial.gains of type {law.gains_type.__name__}, got {type(trial.gains).__name__}"
        )
    est = epipolar.ESTIMATORS[cfg.estimator]
    if not law.needs_estimate:  # the loop runs no estimator for this law: nothing to require
        return
    if est.needs_lines and not scene.target.lines_by_direction:
        raise ValueError(f"estimator {cfg.estimator!r} needs a target with line directions (lines_by_direction)")
    n = scene.target.corners.shape[0]
    if n < est.min_points:
        raise ValueError(f"estimator {cfg.estimator!r} needs at least {est.min_points} target corners, got {n}")


@lie.full_precision
def run_trial(plant: Plant, scene: Scene, trial: Trial, cfg: LoopConfig) -> Result:
    """Roll out one closed-loop trial.

    Args:
      plant: a :class:`jvs.plants.base.Plant`, shared by all trials.
      scene: camera, target and goal.
      trial: calibration, start, noise, key and gains of this trial.
      cfg: static loop settings.

    Returns:
      The trial's :class:`Result`.
    """
    check_compatible(scene, trial, cfg)
    prep = prepare(scene, trial, cfg)
    state0 = initial_state(plant, scene, trial, prep)
    body = functools.partial(step, plant, scene, trial, cfg, prep)
    if cfg.checkpoint:
        body = jax.checkpoint(body)
    if cfg.early_exit and not cfg.keep_trajectory:
        # vmap turns the predicate into "any trial of the batch still running", so a batch stops
        # once its slowest trial has; not reverse-differentiable (a while_loop).
        def cond(carry):
            state, i = carry
            return ~state.done & (i < cfg.max_steps)

        state, _ = jax.lax.while_loop(cond, lambda c: (body(c[0], c[1])[0], c[1] + 1), (state0, jnp.int32(0)))
        traj = None
    else:
        state, traj = jax.lax.scan(body, state0, jnp.arange(cfg.max_steps))
    rot_err, trans_err = lie.pose_error(prep.goal_tool, plant.tool_pose(state.plant))
    if traj is not None:
        traj = dict(
            traj,
            goal_corners=prep.ctx.goal.corners,
            goal_tool_rot=prep.goal_tool.rot,
            goal_tool_trans=prep.goal_tool.trans,
        )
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


def run_batch(plant: Plant, scene: Scene, trials: Trial, cfg: LoopConfig) -> Result:
    """``run_trial`` vmapped over the leading axis of every leaf of ``trials``."""
    return jax.vmap(run_trial, in_axes=(None, None, 0, None))(plant, scene, trials, cfg)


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
