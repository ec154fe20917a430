"""The one config schema of every command: typed, frozen sections (``camera``, ``target``,
``trial``, ``loop`` — the core's :class:`jvs.loop.Loop` itself —, ``control``, ``plant``, ``sweep``,
``output``, ``worst_case``, and the commands' own ``compare``, ``reproduce``, ``design``,
``sensitivity``), each validating its values, and :class:`Config`, a whole experiment. Parsing,
overrides and what each command reads are :mod:`jvs.app.config`, which re-exports these names.
"""

from __future__ import annotations

import dataclasses
import difflib
import os
from typing import Any

import numpy as np

from jvs.batch import sampling
from jvs.loop import Loop
from jvs.search import worst_case


class ConfigError(ValueError):
    """A bad config value; the message names the dotted key and the value."""


def fail(key: str, msg: str):
    """Raise :class:`ConfigError` naming the dotted ``key``."""
    raise ConfigError(f"{key}: {msg}")


def _require(section, name: str, ok: bool, rule: str) -> None:
    """Fail with ``name: must be <rule>, got <value>`` unless ``ok``."""
    if not ok:
        fail(name, f"must be {rule}, got {getattr(section, name)!r}")


def _is_number(v) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool)


# --------------------------------------------------------------------------- sections


CAMERA_MODES = ("ideal", "image")


@dataclasses.dataclass(frozen=True)
class CameraConfig:
    """The true camera (pixels) and how it forms images.

    ``mode: ideal`` is the projections plus white pixel noise (``trial.noise_px``); ``mode:
    image`` renders every frame (PSF ``psf_sigma_px``, photometric noise ``photometric_noise`` of
    full scale, 8 bits with ``quantize``) and tracks the features from pixels (docs/images.md);
    ``trial.noise_px`` is then not used. In both modes the true lens is ``k1, k2, p1, p2, k3``
    (OpenCV's ``plumb_bob``) and, with any of ``k4, k5, k6`` set, OpenCV's
    ``rational_polynomial`` (:mod:`jvs.geometry.lens`); all zero: an ideal pinhole.
    """

    fx: float = 500.0
    fy: float = 500.0
    cx: float = 320.0
    cy: float = 240.0
    skew: float = 0.0
    width: int = 640
    height: int = 480
    mode: str = "ideal"
    psf_sigma_px: float = 1.0
    photometric_noise: float = 0.01
    quantize: bool = True
    k1: float = 0.0
    k2: float = 0.0
    p1: float = 0.0
    p2: float = 0.0
    k3: float = 0.0
    k4: float | None = None
    k5: float | None = None
    k6: float | None = None

    def __post_init__(self):
        for name in ("fx", "fy"):
            if not getattr(self, name) > 0:
                fail(name, f"focal length must be > 0, got {getattr(self, name)!r}")
        for name in ("width", "height"):
            if getattr(self, name) < 16:
                fail(name, f"image size must be ≥ 16 px, got {getattr(self, name)!r}")
        if self.mode not in CAMERA_MODES:
            fail("mode", f"must be one of {list(CAMERA_MODES)}, got {self.mode!r}")
        _require(self, "psf_sigma_px", self.psf_sigma_px >= 0, "≥ 0")
        _require(self, "photometric_noise", self.photometric_noise >= 0, "≥ 0")

    def lens_coefficients(self) -> tuple[tuple, str]:
        """The true lens as OpenCV writes it: ``(coefficients, model)``."""
        c = (self.k1, self.k2, self.p1, self.p2, self.k3)
        if all(k is None for k in (self.k4, self.k5, self.k6)):
            return c, "plumb_bob"
        return c + tuple(0.0 if k is None else k for k in (self.k4, self.k5, self.k6)), "rational_polynomial"


TARGET_KINDS = ("paper", "square", "cloud", "points")


@dataclasses.dataclass(frozen=True)
class TargetConfig:
    """The feature set (world frame, metres) and the goal.

    ``kind``: ``paper`` (:func:`jvs.geometry.targets.paper_target`: ``n_directions``, ``scale``),
    ``square`` (four corners of side ``side_m`` in the plane z = 0, RVC3's IBVS target),
    ``cloud`` (``n_points`` uniform random points in ± ``half_extent_m``, drawn from ``seed``) or
    ``points`` (the (N, 3) list ``points``). The goal camera looks along +z at the world origin
    from ``distance_m``; or, with ``goal_image_px`` (the desired image points p*, one [u, v] per
    target point), the goal is the camera pose that sees the points there (found at config time
    by least squares with the true camera; p* inconsistent with the target is refused).
    """

    kind: str = "paper"
    n_directions: int = 6
    scale: float = 1.0
    distance_m: float = 0.5
    side_m: float = 0.2
    n_points: int = 12
    seed: int = 0
    half_extent_m: tuple = (0.15, 0.1, 0.05)
    points: tuple | None = None
    goal_image_px: tuple | None = None

    def __post_init__(self):
        if self.kind not in TARGET_KINDS:
            fail("kind", f"must be one of {list(TARGET_KINDS)}, got {self.kind!r}")
        if self.n_directions not in (4, 6):
            fail("n_directions", f"must be 4 or 6, got {self.n_directions!r}")
        _require(self, "scale", self.scale > 0, "> 0")
        _require(self, "distance_m", self.distance_m > 0, "> 0")
        _require(self, "side_m", self.side_m > 0, "> 0")
        _require(self, "n_points", self.n_points >= 3, "≥ 3")
        _require(self, "seed", self.seed >= 0, "≥ 0")
        if np.shape(self.half_extent_m) != (3,) or not all(h >= 0 for h in self.half_extent_m):
            fail("half_extent_m", f"must be 3 numbers ≥ 0, got {self.half_extent_m!r}")
        if self.kind == "points":
            if self.points is None:
                fail("points", "kind 'points' needs the list of (x, y, z) target points")
            if np.ndim(self.points) != 2 or np.shape(self.points)[1] != 3 or len(self.points) < 3:
                fail("points", f"must be a list of ≥ 3 [x, y, z] points, got {self.points!r}")
        elif self.points is not None:
            fail("points", f"is read only with kind 'points', not {self.kind!r}")
        if self.goal_image_px is not None and not (
            np.ndim(self.goal_image_px) == 2 and np.asarray(self.goal_image_px).shape[-1] == 2
        ):
            fail("goal_image_px", f"must be a list of [u, v] pixels, one per target point, got {self.goal_image_px!r}")


@dataclasses.dataclass(frozen=True)
class TrialConfig:
    """One trial: calibration error, start displacement, noise (``jvs run``).

    ``a_est`` null means the believed intrinsics equal the true ones; ``lens_est`` (the believed
    lens, OpenCV order ``[k1, k2, p1, p2[, k3[, k4, k5, k6]]]``, with which the controller
    undistorts every image) null means the true lens (``camera.k1`` …), ``[]`` or zeros that the
    controller takes the pixels as undistorted. Rotations are rotation
    vectors in degrees; the start is the tool's displacement from the goal, in the goal tool
    frame; the mount error (R̃, T̃) follows eq 11. The trial's noise comes from
    ``PRNGKey(seed)``, or, with ``key`` (two integers in [0, 2³²), the raw key a sweep drew for
    one of its trials; ``jvs run --from-sweep`` writes it), from that key.
    """

    a_est: tuple | None = None
    lens_est: tuple | None = None
    r_tilde_rotvec_deg: tuple = (0.0, 0.0, 0.0)
    t_tilde_m: tuple = (0.0, 0.0, 0.0)
    start_rotvec_deg: tuple = (5.0, -10.0, 8.0)
    start_trans_m: tuple = (0.03, -0.02, 0.05)
    noise_px: float = 0.0
    seed: int = 0
    key: tuple | None = None

    def __post_init__(self):
        if self.a_est is not None:
            a = np.asarray(self.a_est, dtype=float)
            if a.shape != (3, 3):
                fail("a_est", f"must be a 3x3 matrix, got {self.a_est!r}")
            try:
                from jvs.geometry import camera

                camera.check_intrinsics(a, "matrix")
            except ValueError as e:
                fail("a_est", str(e))
            if abs(np.linalg.det(a)) < 1e-9:
                fail("a_est", f"is singular: {self.a_est!r}")
        if self.lens_est is not None and len(self.lens_est) not in (0, 4, 5, 8):
            fail(
                "lens_est",
                f"must be [] or 4, 5 or 8 coefficients (k1, k2, p1, p2[, k3[, k4, k5, k6]]), got {self.lens_est!r}",
            )
        for name in ("r_tilde_rotvec_deg", "t_tilde_m", "start_rotvec_deg", "start_trans_m"):
            if np.shape(getattr(self, name)) != (3,):
                fail(name, f"must have 3 entries, got {getattr(self, name)!r}")
        if np.linalg.norm(self.r_tilde_rotvec_deg) >= 180 or np.linalg.norm(self.start_rotvec_deg) >= 180:
            fail(
                "r_tilde_rotvec_deg" if np.linalg.norm(self.r_tilde_rotvec_deg) >= 180 else "start_rotvec_deg",
                "rotation angle must be < 180°",
            )
        _require(self, "noise_px", self.noise_px >= 0, "≥ 0")
        _require(self, "seed", self.seed >= 0, "≥ 0")
        if self.key is not None and not (
            len(self.key) == 2 and all(float(k).is_integer() and 0 <= k < 2**32 for k in self.key)
        ):
            fail("key", f"must be two integers in [0, 2³²) (a raw PRNG key), got {self.key!r}")


PLANTS = ("kinematic", "arm", "mjx_arm")
#: every ``plant.kind``: :data:`PLANTS` and ``mjcf`` (a user's MJCF arm)
PLANT_KINDS = (*PLANTS, "mjcf")
#: the keys of ``plant`` that only ``kind: mjcf`` reads
MJCF_KEYS = ("file", "joints", "q_nom_deg", "qd_max_deg_s", "dynamics", "tool_offset")


@dataclasses.dataclass(frozen=True)
class PlantConfig:
    """``kinematic``: ideal SE(3) body; ``arm``: pure-JAX arm kinematics; ``mjx_arm``: MJX
    (``physics_dt`` and ``integrator`` as :func:`jvs.plants.mjx_arm.make_mjx_arm`). ``arm``: the
    arm of both arm plants, a name of :data:`jvs.plants.arms.ARMS` (``puma560``, ``ur5e``);
    ``tool``: the frame the controller believes is the camera, in the arm's flange frame (the
    nominal hand-eye transform), ``[x, y, z, rx, ry, rz]`` (m, rotation vector in degrees); null:
    the flange.

    ``mjcf``: a user's MJCF arm (:mod:`jvs.plants.mjcf`): ``file`` (a path, or a model shipped in
    ``jvs/assets``), ``tool`` the site (or body) the controller moves, ``joints`` the joints it
    drives from the base to the tool (the model's other joints are held), ``qd_max_deg_s`` their
    speed limits (deg/s: one number or one per joint), ``q_nom_deg`` the joints at the goal (null:
    the model's keyframe ``home``), ``dynamics`` ``kinematic`` (pure JAX) or ``mjx``,
    ``tool_offset`` the frame the controller believes is the camera in the tool's frame (the
    nominal hand-eye transform), ``[x, y, z, rx, ry, rz]`` (m, rotation vector in degrees); null:
    the tool."""

    kind: str = "kinematic"
    arm: str = "puma560"
    tool: Any = None
    physics_dt: float = 0.02
    integrator: str = "implicitfast"
    latency: bool = False
    file: str | None = None
    joints: Any = None
    q_nom_deg: tuple | None = None
    qd_max_deg_s: Any = None
    dynamics: str = "kinematic"
    tool_offset: Any = None

    def __post_init__(self):
        from jvs.plants import arms

        if self.kind not in PLANT_KINDS:
            fail("kind", f"must be one of {list(PLANT_KINDS)}, got {self.kind!r}")
        if self.arm not in arms.ARMS:
            fail("arm", f"must be one of {list(arms.ARMS)}, got {self.arm!r}")
        _require(self, "physics_dt", self.physics_dt > 0, "> 0")
        if self.kind == "mjcf":
            self._check_mjcf()
            return
        for k in MJCF_KEYS:
            if getattr(self, k) != getattr(PlantConfig, k):
                fail(k, f"is read with kind mjcf only (kind is {self.kind!r}); remove it")
        tool = self.tool
        if tool is not None and not (
            isinstance(tool, (tuple, list, np.ndarray))
            and len(tool) == 6
            and all(isinstance(x, (int, float, np.number)) and not isinstance(x, bool) and np.isfinite(x) for x in tool)
        ):
            fail("tool", f"must be null or 6 numbers [x, y, z (m), rx, ry, rz (deg)], got {_plain(tool)!r}")

    def _check_mjcf(self):
        """The keys of ``kind: mjcf`` that can be checked without reading the file."""
        if not (isinstance(self.file, str) and self.file):
            fail("file", f"kind mjcf needs the path of the MJCF file, got {self.file!r}")
        if not (isinstance(self.tool, str) and self.tool):
            fail(
                "tool", f"kind mjcf needs the name of the tool site (or body) of {self.file}, got {_plain(self.tool)!r}"
            )
        j = self.joints
        if not (isinstance(j, tuple) and j and all(isinstance(x, str) for x in j)):
            fail("joints", f"kind mjcf needs the list of joint names it drives (in {self.file}), got {_plain(j)!r}")
        n = len(j)
        if self.q_nom_deg is not None and len(self.q_nom_deg) != n:
            fail("q_nom_deg", f"needs one value per joint ({n}), got {len(self.q_nom_deg)} (file {self.file})")
        v = self.qd_max_deg_s
        ok = (_is_number(v) and np.isfinite(v) and v > 0) or (
            isinstance(v, tuple) and len(v) == n and all(_is_number(x) and np.isfinite(x) and x > 0 for x in v)
        )
        if not ok:
            fail(
                "qd_max_deg_s",
                f"kind mjcf needs the joint speed limits (deg/s; an MJCF has none): one positive number or {n}, "
                f"got {_plain(v)!r} (file {self.file})",
            )
        if self.dynamics not in ("kinematic", "mjx"):
            fail("dynamics", f"must be 'kinematic' or 'mjx', got {self.dynamics!r}")
        off = self.tool_offset
        if off is not None and not (
            isinstance(off, (tuple, list, np.ndarray))
            and len(off) == 6
            and all(_is_number(x) and np.isfinite(x) for x in off)
        ):
            fail("tool_offset", f"must be null or 6 numbers [x, y, z (m), rx, ry, rz (deg)], got {_plain(off)!r}")


def _plain(v):
    """A config value as written (lists, not the tuples the loader makes)."""
    return list(v) if isinstance(v, tuple) else v


@dataclasses.dataclass(frozen=True)
class GridConfig:
    """A 2-D map: two parameters of the distribution on the axes, ``per_cell`` trials each."""

    x: sampling.Axis | None = None
    y: sampling.Axis | None = None
    per_cell: int = 16

    def __post_init__(self):
        if (self.x is None) != (self.y is None):
            fail("x" if self.x is None else "y", "a grid needs both axes x and y")
        if self.x is not None and self.y is not None and set(self.x.targets) & set(self.y.targets):
            fail("y", f"the axes x ({self.x.name}) and y ({self.y.name}) set the same parameter")
        _require(self, "per_cell", self.per_cell >= 1, "≥ 1")


@dataclasses.dataclass(frozen=True)
class SweepConfig:
    """Monte Carlo over calibration errors (``jvs sweep``)."""

    n_trials: int = 1000
    chunk_size: int = 1024
    block_size: int = 256
    seed: int = 0
    distribution: sampling.TrialDistribution = sampling.TrialDistribution()
    grid: GridConfig = GridConfig()
    #: CPU processes, one per core (``auto``: one per core on the CPU backend when the sweep
    #: holds four blocks per core, else 1):
    #: :class:`jvs.batch.execution.Workers`; the results do not depend on it
    workers: Any = 1

    def __post_init__(self):
        _require(self, "n_trials", self.n_trials >= 1, "≥ 1")
        _require(self, "chunk_size", self.chunk_size >= 1, "≥ 1")
        _require(self, "block_size", self.block_size >= 1, "≥ 1")
        _require(self, "seed", self.seed >= 0, "≥ 0")
        w = self.workers
        if w != "auto" and not (isinstance(w, int) and not isinstance(w, bool) and w >= 1):
            fail("workers", f"must be a positive integer or auto, got {w!r}")


@dataclasses.dataclass(frozen=True)
class OutputConfig:
    """The run folder (``~`` is the home folder; a command's default is :func:`default_dir`),
    whether figures are drawn, and JAX's persistent compilation cache for the run
    (``default``: :func:`jvs.runtime.default_cache_dir`, ``off``, or a folder; results do not
    depend on it)."""

    dir: str = "runs/latest"
    figures: bool = True
    compile_cache: str = "default"

    def __post_init__(self):
        if not self.dir:
            fail("dir", "must be a non-empty path")
        object.__setattr__(self, "dir", os.path.expanduser(self.dir))


@dataclasses.dataclass(frozen=True)
class CompareConfig:
    """``jvs compare``: the laws run side by side on the same trials.

    Attributes:
      laws: names of :data:`jvs.control.laws.LAWS`, in the order of the table (each once).
      estimators: ``LAW=ESTIMATOR`` pairs that replace the default estimator of a law (the paper's
        law runs ``vanishing``, every other pose-based law ``loop.estimator``); the run folder's
        ``config.yaml`` records the estimator of every law.
    """

    laws: tuple[str, ...] = ("taylor_ostrowski", "ibvs", "pbvs")
    estimators: tuple[str, ...] = ()

    def __post_init__(self):
        from jvs.control import laws as control

        if not self.laws:
            raise ValueError("laws must name at least one law")
        unknown = [x for x in self.laws if x not in control.LAWS]
        if unknown:
            raise ValueError(f"laws unknown law(s) {unknown} (known: {', '.join(control.LAWS)})")
        repeated = sorted({x for x in self.laws if self.laws.count(x) > 1})
        if repeated:
            raise ValueError(f"laws names {', '.join(repeated)} more than once")


@dataclasses.dataclass(frozen=True)
class ReproduceConfig:
    """``jvs reproduce``: the paper's three sets at the paper's sizes, and larger runs of each.

    Attributes:
      trials: trials per set for the large-n statistics (0: none).
    """

    trials: int = 1000

    def __post_init__(self):
        if self.trials < 0:
            raise ValueError(f"trials must be ≥ 0, got {self.trials}")


@dataclasses.dataclass(frozen=True)
class DesignConfig:
    """``jvs design``: robust gains by gradients through the batched loop.

    Attributes:
      train, test: calibrations designed against and held out.
      iterations: Adam steps; learning_rate: Adam's step in log k.
      alpha: CVaR share of the worst calibrations (1: the mean).
      scale: calibrations are drawn in this fraction of the ``worst_case`` box.
    """

    train: int = 64
    test: int = 256
    iterations: int = 30
    alpha: float = 0.25
    learning_rate: float = 0.1
    scale: float = 0.5

    def __post_init__(self):
        for name in ("train", "test", "iterations", "learning_rate", "scale"):
            if not getattr(self, name) > 0:
                raise ValueError(f"{name} must be > 0, got {getattr(self, name)}")
        if not 0 < self.alpha <= 1:
            raise ValueError(f"alpha must be in (0, 1], got {self.alpha}")


@dataclasses.dataclass(frozen=True)
class SensitivityConfig:
    """``jvs sensitivity``: gradient and curvature of the worst-case objective per parameter.

    Attributes:
      at: the calibration error z (10 numbers, :data:`jvs.search.worst_case.PARAMS` order); None: 0.
      box: also the local worst case over ±this fraction of the ``worst_case`` box (0: not).
      grid: two names of :data:`jvs.search.worst_case.PARAMS`: value, gradient and curvature maps
        over ``points`` × ``points`` points spanning ±``grid_scale`` of the box (empty: no grid).
    """

    at: tuple | None = None
    box: float = 0.0
    grid: tuple[str, ...] = ()
    points: int = 7
    grid_scale: float = 1.0

    def __post_init__(self):
        if self.box < 0:
            raise ValueError(f"box must be ≥ 0, got {self.box}")
        if self.points < 2:
            raise ValueError(f"points must be ≥ 2, got {self.points}")
        if not self.grid_scale > 0:
            raise ValueError(f"grid_scale must be > 0, got {self.grid_scale}")


def default_dir(command: str) -> str:
    """The run folder of ``command`` when the config names none: ``runs/<command>`` (``-`` as
    ``_``), so that two commands run with one config never write into one folder."""
    return f"runs/{command.replace('-', '_')}"


#: ``control`` holds the gains of ``loop.law`` as plain values: field name -> number / bool / str.
Gains = dict


def _gains_fields(law: str, given: dict) -> dict:
    """The full field mapping of ``law``'s gains: ``given`` over the law's defaults, validated."""
    from jvs.control import laws as control

    default = control.LAWS[law].default_gains()
    out = {}
    off_at_zero = {f.name: bool(f.metadata.get("off_at_zero")) for f in dataclasses.fields(default)}
    for f in dataclasses.fields(default):
        value = getattr(default, f.name)
        # the shortest decimal that round-trips the default's dtype (3e-4, not 0.0003000000142...)
        out[f.name] = value if f.metadata.get("static") else float(str(np.asarray(value)[()]))
    for k, v in given.items():
        key = f"control.{k}"
        if k not in out:
            if moved(key):
                fail(key, f"unknown gain of law {law!r}; moved to {moved(key)}")
            close = close_match(k, out)
            hint = f"did you mean {close!r}? " if close else ""
            fail(key, f"unknown gain of law {law!r} ({hint}known: {', '.join(out)})")
        if isinstance(out[k], float):
            if off_at_zero[k]:  # an option that 0 turns off (saturation, the adaptive gain's λ0)
                if not (_is_number(v) and np.isfinite(v) and v >= 0):
                    fail(key, f"must be a number ≥ 0 (0: off), got {v!r}")
            elif not (_is_number(v) and np.isfinite(v) and v > 0):
                fail(key, f"must be a number > 0, got {v!r}")
            out[k] = float(v)
        elif type(v) is not type(out[k]):
            rule = "true or false" if isinstance(out[k], bool) else f"a {type(out[k]).__name__}"
            fail(key, f"must be {rule}, got {v!r}")
        else:
            out[k] = v
    try:  # the gains' own checks (e.g. IBVS's interaction)
        dataclasses.replace(default, **{k: v for k, v in out.items() if not isinstance(v, float)})
    except ValueError as e:
        fail("control", str(e))
    return out


@dataclasses.dataclass(frozen=True)
class Config:
    """A whole experiment. ``loop`` is :class:`jvs.loop.Loop` itself; ``control`` the gains
    of ``loop.law`` (the fields of that law's gains dataclass, :data:`jvs.control.laws.LAWS`);
    ``worst_case`` is :class:`jvs.search.worst_case.SearchSettings` itself (``jvs worst-case``,
    ``jvs sensitivity``, ``jvs design``)."""

    camera: CameraConfig = CameraConfig()
    target: TargetConfig = TargetConfig()
    trial: TrialConfig = TrialConfig()
    loop: Loop = Loop()
    control: Gains = dataclasses.field(default_factory=dict)
    plant: PlantConfig = PlantConfig()
    sweep: SweepConfig = SweepConfig()
    output: OutputConfig = OutputConfig()
    worst_case: worst_case.SearchSettings = worst_case.SearchSettings()
    compare: CompareConfig = CompareConfig()
    reproduce: ReproduceConfig = ReproduceConfig()
    design: DesignConfig = DesignConfig()
    sensitivity: SensitivityConfig = SensitivityConfig()

    def __post_init__(self):
        # the gains of the chosen law, every field spelled out (defaults filled in)
        object.__setattr__(self, "control", _gains_fields(self.loop.law, self.control))


#: keys of older configs and where they live now (named in the error message), kept for one release
MOVED = {
    "estimator": "loop.estimator (estimator.kind), loop.sensing.samples_per_edge, loop.oracle_noise",
    "stop": "loop.stop (stop.d_px: loop.stop.d_px), loop.horizon.max_steps, loop.horizon.dt, loop.rollout",
    "control.law": "loop.law",
    "loop.max_steps": "loop.horizon.max_steps",
    "loop.dt": "loop.horizon.dt",
    "loop.samples_per_edge": "loop.sensing.samples_per_edge",
    "loop.goal_frames": "loop.sensing.goal_frames",
}
#: prefixes of older keys: the stop rule's, the look-and-move endgame's and the filter's fields
MOVED_PREFIXES = {
    "loop.stop_": "loop.stop: {kind: pose | noise_aware | feature, ...}",
    "loop.dwell_": "loop.endgame: {kind: look_and_move, frames: ...}",
    "loop.filter_": "loop.smoother: {kind: temporal_filter, gain: ...}",
}


def moved(key: str) -> str | None:
    """Where an older config's ``key`` lives now, or None."""
    if key in MOVED:
        return MOVED[key]
    return next((v for k, v in MOVED_PREFIXES.items() if key.startswith(k)), None)


def close_match(name, known) -> str | None:
    """The known name closest to ``name`` (difflib, cutoff 0.6), or None: the "did you mean" of
    every unknown-key message (configs, studies, calibration files)."""
    close = difflib.get_close_matches(str(name), [str(k) for k in known], n=1, cutoff=0.6)
    return close[0] if close else None
