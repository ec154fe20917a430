"""Distributions of calibration errors, initial displacements and pixel noise; grids for maps.

Everything a Monte Carlo sweep varies is described here as plain, frozen data
(:class:`TrialDistribution`) and turned into a batched :class:`jvs.loop.Trial` by :func:`sample`
(random draws) or :func:`grid` (two named parameters on a linspace grid, the others drawn).
Every draw comes from one integer seed through ``jax.random``; trial ``i`` draws from
``fold_in(PRNGKey(seed), i)``, so its values do not depend on how many trials are drawn.

Named scalar parameters (one value per trial; :data:`PARAMS`):

============== ================================================================================
name           meaning
============== ================================================================================
focal_scale_x  ``A_est[0, 0] = focal_scale_x · A[0, 0]``  (1 = exact)
focal_scale_y  ``A_est[1, 1] = focal_scale_y · A[1, 1]``; drawn equal to x when ``focal_scale_y``
               is None ("isotropic"); the grid axis ``focal_scale`` sets both
skew_px        ``A_est[0, 1] = A[0, 1] + skew_px``
pp_offset_px   ``|(A_est[0, 2], A_est[1, 2]) − (A[0, 2], A[1, 2])|`` (pixels) ...
pp_dir_deg     ... in the image direction ``(cos, sin)`` of this angle
r_tilde_deg    angle of the extrinsic rotation error R̃ (degrees), about an axis drawn uniformly
               on the sphere or fixed
t_tilde_mm   ‖T̃‖ (mm), direction uniform on the sphere
start_rot_deg  angle of the initial tool rotation relative to the goal tool (degrees), random axis
start_trans_mm ‖initial tool translation‖ (mm), random direction (goal tool frame)
noise_px       pixel noise standard deviation (px)
============== ================================================================================

The true camera is the scene's (``A = scene.camera.a``); ``A_est`` is defined relative to it as
above, so ``Ã = A_est⁻¹ A`` (eq 8).
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from jvs.control import laws as control
from jvs.geometry import camera as cam
from jvs.geometry import lie
from jvs.loop import Scene, Trial

PARAMS = (
    "focal_scale_x",
    "focal_scale_y",
    "skew_px",
    "pp_offset_px",
    "pp_dir_deg",
    "r_tilde_deg",
    "t_tilde_mm",
    "start_rot_deg",
    "start_trans_mm",
    "noise_px",
)
#: grid-axis aliases: one axis value written to several parameters
ALIASES = {"focal_scale": ("focal_scale_x", "focal_scale_y")}
#: unit 3-vectors drawn per trial (uniform on the sphere unless fixed)
_VECTORS = ("r_tilde_axis", "t_tilde_dir", "start_rot_axis", "start_trans_dir")


@dataclasses.dataclass(frozen=True)
class Range:
    """Uniform distribution on ``[low, high]``; ``low == high`` is a fixed value.

    Attributes:
      low, high: finite bounds, ``low ≤ high``.
    """

    low: float
    high: float

    def __post_init__(self):
        for f in ("low", "high"):
            v = getattr(self, f)
            if not isinstance(v, (int, float, np.floating, np.integer)) or not math.isfinite(v):
                raise ValueError(f"Range.{f} must be a finite number, got {v!r}")
            object.__setattr__(self, f, float(v))
        if self.low > self.high:
            raise ValueError(f"Range.low must be ≤ high, got low={self.low}, high={self.high}")

    @staticmethod
    def of(value, name: str) -> Range:
        """A Range from a Range, a number (fixed) or a ``(low, high)`` pair; errors name ``name``."""
        if isinstance(value, Range):
            return value
        try:
            if isinstance(value, (tuple, list)) and len(value) == 2:
                return Range(*value)
            return Range(value, value)
        except (ValueError, TypeError) as e:
            raise ValueError(f"{name}: {e} (got {value!r})") from None


def _check_axis(axis, name):
    if axis is None:
        return None
    arr = np.asarray(axis, np.float64)
    if arr.shape != (3,) or not np.all(np.isfinite(arr)) or np.linalg.norm(arr) < 1e-12:
        raise ValueError(f"{name} must be None (uniform on the sphere) or a nonzero 3-vector, got {axis!r}")
    return tuple(float(x) for x in arr / np.linalg.norm(arr))


@dataclasses.dataclass(frozen=True)
class TrialDistribution:
    """What a sweep varies, as data. Each field is a :class:`Range` (a number means fixed).

    Attributes:
      focal_scale_x, focal_scale_y: believed/true focal length per axis (> 0); ``focal_scale_y``
        None ties it to x (one draw for both).
      skew_px: added skew of A_est (px).
      pp_offset_px: principal-point offset magnitude (px, ≥ 0); ``pp_dir_deg`` its direction.
      r_tilde_deg: R̃ angle (degrees, in [0, 180]); ``r_tilde_axis`` None = uniform on the sphere,
        else a fixed axis (camera frame).
      t_tilde_mm: ‖T̃‖ (mm, ≥ 0), direction uniform on the sphere.
      start_rot_deg: initial rotation angle (degrees, in [0, 180]), axis uniform on the sphere.
      start_trans_mm: initial translation magnitude (mm, ≥ 0), direction uniform on the sphere.
      noise_px: pixel noise σ (px, ≥ 0).

    The default is an exact calibration and a paper-like displacement scaled to the default
    scene (the target fills ±140 px of a 640×480 image, so the paper's 30°/10 cm would leave it).
    """

    focal_scale_x: Any = Range(1.0, 1.0)
    focal_scale_y: Any = None
    skew_px: Any = Range(0.0, 0.0)
    pp_offset_px: Any = Range(0.0, 0.0)
    pp_dir_deg: Any = Range(0.0, 360.0)
    r_tilde_deg: Any = Range(0.0, 0.0)
    r_tilde_axis: Any = None
    t_tilde_mm: Any = Range(0.0, 0.0)
    start_rot_deg: Any = Range(2.0, 10.0)
    start_trans_mm: Any = Range(10.0, 50.0)
    noise_px: Any = Range(0.0, 0.0)

    def __post_init__(self):
        for f in dataclasses.fields(self):
            v = getattr(self, f.name)
            if f.name == "r_tilde_axis":
                object.__setattr__(self, f.name, _check_axis(v, f.name))
            elif f.name == "focal_scale_y" and v is None:
                continue
            else:
                object.__setattr__(self, f.name, Range.of(v, f.name))
        lims = dict(
            focal_scale_x=(0.0, None, False),
            focal_scale_y=(0.0, None, False),
            pp_offset_px=(0.0, None, True),
            r_tilde_deg=(0.0, 180.0, True),
            t_tilde_mm=(0.0, None, True),
            start_rot_deg=(0.0, 180.0, True),
            start_trans_mm=(0.0, None, True),
            noise_px=(0.0, None, True),
        )
        for name, (lo, hi, closed) in lims.items():
            r = getattr(self, name)
            if r is None:
                continue
            bad_lo = r.low < lo if closed else r.low <= lo
            if bad_lo or (hi is not None and r.high > hi):
                bound = f"{'≥' if closed else '>'} {lo}" + (f" and ≤ {hi}" if hi is not None else "")
                raise ValueError(f"{name} must be {bound}, got {r}")

    def with_(self, **changes) -> TrialDistribution:
        """A copy with some fields replaced (validated)."""
        return dataclasses.replace(self, **changes)


@dataclasses.dataclass(frozen=True)
class Axis:
    """One axis of a 2-D map: ``n`` values ``linspace(low, high, n)`` of parameter ``name``.

    Attributes:
      name: one of :data:`PARAMS` or an alias of :data:`ALIASES` (``"focal_scale"``).
      low, high: end values (inclusive).
      n: number of grid values (≥ 1).
    """

    name: str
    low: float
    high: float
    n: int

    def __post_init__(self):
        if self.name not in PARAMS and self.name not in ALIASES:
            raise ValueError(f"Axis.name must be one of {PARAMS + tuple(ALIASES)}, got {self.name!r}")
        for f in ("low", "high"):
            v = getattr(self, f)
            if not isinstance(v, (int, float, np.floating, np.integer)) or not math.isfinite(v):
                raise ValueError(f"Axis.{f} must be a finite number, got {v!r}")
        if not isinstance(self.n, (int, np.integer)) or self.n < 1:
            raise ValueError(f"Axis.n must be an integer ≥ 1, got {self.n!r}")

    @property
    def values(self) -> np.ndarray:
        """(n,) float64 grid values."""
        return np.linspace(self.low, self.high, self.n)

    @property
    def targets(self) -> tuple[str, ...]:
        return ALIASES.get(self.name, (self.name,))


# --------------------------------------------------------------------------- draws


def _uniform(key, r: Range, dtype):
    return jax.random.uniform(key, (), dtype, r.low, r.high)


def _sphere(key, axis, dtype):
    if axis is not None:
        return jnp.asarray(axis, dtype)
    return lie.normalize(jax.random.normal(key, (3,), dtype))


def calibration(a_true, focal_scale, skew_px, pp_offset_px, r_tilde_rotvec, t_tilde_m) -> cam.Calibration:
    """The calibration error as jvs parameterises it everywhere: ``A_est`` relative to ``A``
    (eq 8) and the camera's mount error ``(R̃, T̃)`` (eq 11). The sweeps' draws (:func:`sample`)
    and the worst-case search's coordinates (:func:`jvs.search.worst_case.calibration_of`) both build
    their calibration here.

    Args:
      a_true: (3, 3) the true intrinsics A (upper triangular).
      focal_scale: (2,) ``A_est[0, 0] = s₀ A[0, 0]``, ``A_est[1, 1] = s₁ A[1, 1]`` (1 = exact).
      skew_px: () ``A_est[0, 1] = A[0, 1] + skew_px``.
      pp_offset_px: (2,) ``A_est[:2, 2] = A[:2, 2] + pp_offset_px`` (px).
      r_tilde_rotvec: (3,) the rotation vector of R̃ (rad): ``R̃ = exp(J(r))``.
      t_tilde_m: (3,) T̃ (m).

    Returns:
      The :class:`jvs.geometry.camera.Calibration` (``a_est``, ``r_tilde``, ``t_tilde``).
    """
    row0 = jnp.stack([a_true[0, 0] * focal_scale[0], a_true[0, 1] + skew_px, a_true[0, 2] + pp_offset_px[0]])
    row1 = jnp.stack([jnp.zeros_like(row0[0]), a_true[1, 1] * focal_scale[1], a_true[1, 2] + pp_offset_px[1]])
    a_est = jnp.stack([row0, row1, a_true[2]])
    return cam.Calibration(a_est=a_est, r_tilde=lie.so3_exp(r_tilde_rotvec), t_tilde=t_tilde_m)


def _draw_one(dist: TrialDistribution, key: jax.Array, dtype) -> tuple[dict, dict, jax.Array]:
    """Draws of one trial.

    Args:
      dist: the distribution (static).
      key: (2,) uint32 this trial's key.

    Returns:
      scalars: dict name -> () draw for every name of :data:`PARAMS`.
      vectors: dict name -> (3,) unit vectors.
      noise_key: (2,) key for the trial's pixel noise.
    """
    scalars = {}
    for i, name in enumerate(PARAMS):
        k = jax.random.fold_in(key, i)
        r = getattr(dist, name)
        if name == "focal_scale_y" and r is None:
            continue
        scalars[name] = _uniform(k, r, dtype)
    if dist.focal_scale_y is None:
        scalars["focal_scale_y"] = scalars["focal_scale_x"]
    vectors = {}
    for j, name in enumerate(_VECTORS):
        k = jax.random.fold_in(key, 100 + j)
        vectors[name] = _sphere(k, dist.r_tilde_axis if name == "r_tilde_axis" else None, dtype)
    return scalars, vectors, jax.random.fold_in(key, 1000)


def build_trial(a_true: jax.Array, scalars: dict, vectors: dict, key: jax.Array, gains: control.Gains) -> Trial:
    """One :class:`Trial` from its named scalars and unit vectors (single example; vmap it).

    Args:
      a_true: (3, 3) true intrinsics A.
      scalars: name -> () value for every name of :data:`PARAMS`.
      vectors: name -> (3,) unit vector (``r_tilde_axis``, ``t_tilde_dir``, ``start_rot_axis``,
        ``start_trans_dir``).
      key: (2,) uint32 PRNG key of the trial's pixel noise.
      gains: control gains.

    Returns:
      The trial: its calibration by :func:`calibration` (``A_est`` per the table of the module
      docstring, R̃ = exp(θ̃ J(axis)), T̃ = ‖T̃‖·dir in m), start = (exp(θ₀ J(axis₀)), t₀·dir₀) in the goal tool frame.
    """
    s = scalars
    phi = jnp.deg2rad(s["pp_dir_deg"])
    cal = calibration(
        a_true,
        jnp.stack([s["focal_scale_x"], s["focal_scale_y"]]),
        s["skew_px"],
        jnp.stack([s["pp_offset_px"] * jnp.cos(phi), s["pp_offset_px"] * jnp.sin(phi)]),
        jnp.deg2rad(s["r_tilde_deg"]) * vectors["r_tilde_axis"],
        1e-3 * s["t_tilde_mm"] * vectors["t_tilde_dir"],
    )
    start = lie.Pose(
        lie.so3_exp(jnp.deg2rad(s["start_rot_deg"]) * vectors["start_rot_axis"]),
        1e-3 * s["start_trans_mm"] * vectors["start_trans_dir"],
    )
    return Trial(calibration=cal, start=start, noise_px=s["noise_px"], key=key, gains=gains)


def _check_seed_n(seed, n):
    if not isinstance(seed, (int, np.integer)) or isinstance(seed, bool) or seed < 0:
        raise ValueError(f"seed must be a non-negative integer, got {seed!r}")
    if not isinstance(n, (int, np.integer)) or isinstance(n, bool) or n < 1:
        raise ValueError(f"n must be a positive integer, got {n!r}")


def sample(
    dist: TrialDistribution,
    scene: Scene,
    n: int,
    seed: int = 0,
    gains: control.Gains | None = None,
    overrides: dict | None = None,
) -> tuple[Trial, dict[str, np.ndarray]]:
    """Draw ``n`` trials.

    Args:
      dist: the distribution.
      scene: supplies the true camera A, the dtype and the lens the trials believe (the true
        one, ``scene.true_lens``).
      n: number of trials.
      seed: integer seed; trial ``i`` draws from ``fold_in(PRNGKey(seed), i)``.
      gains: shared control gains (default :meth:`jvs.control.laws.Gains.default`).
      overrides: optional name -> (n,) values replacing the draws of those parameters (names of
        :data:`PARAMS` or :data:`ALIASES`).

    Returns:
      trials: a :class:`Trial` whose every leaf has a leading axis ``n``.
      params: name -> (n,) numpy array of every named scalar parameter (after overrides).

    Example:
      >>> trials, params = sample(TrialDistribution(r_tilde_deg=(0, 60)), default_scene(), 1000)
    """
    trials, scalars = draws(dist, scene, n, seed, gains, overrides)
    return trials, {k: np.asarray(v) for k, v in scalars.items()}


def draws(
    dist: TrialDistribution,
    scene: Scene,
    n: int,
    seed: int = 0,
    gains: control.Gains | None = None,
    overrides: dict | None = None,
) -> tuple[Trial, dict[str, jax.Array]]:
    """What :func:`sample` draws, every named scalar as an (n,) JAX array: without overrides it is
    traceable, so ``jax.eval_shape`` of it gives every shape and dtype without drawing anything.
    Same arguments, same trials (the same operations, dispatched one by one)."""
    if not isinstance(dist, TrialDistribution):
        raise ValueError(f"dist must be a TrialDistribution, got {type(dist).__name__}")
    _check_seed_n(seed, n)
    dtype = scene.target.corners.dtype
    gains = gains if gains is not None else control.Gains.default(dtype)
    fixed = {}
    for name, values in (overrides or {}).items():
        if name not in PARAMS and name not in ALIASES:
            raise ValueError(f"overrides: unknown parameter {name!r}; expected one of {PARAMS + tuple(ALIASES)}")
        arr = np.asarray(values, np.float64)
        if arr.shape != (n,) or not np.all(np.isfinite(arr)):
            raise ValueError(f"overrides[{name!r}] must be {n} finite values, got shape {arr.shape}")
        for target in ALIASES.get(name, (name,)):
            fixed[target] = jnp.asarray(arr, dtype)
    _check_override_values(fixed)

    keys = jax.vmap(lambda i: jax.random.fold_in(jax.random.PRNGKey(seed), i))(jnp.arange(n, dtype=jnp.uint32))
    scalars, vectors, noise_keys = jax.vmap(lambda k: _draw_one(dist, k, dtype))(keys)
    scalars = dict(scalars, **fixed)
    if dist.focal_scale_y is None and "focal_scale_x" in fixed and "focal_scale_y" not in fixed:
        scalars["focal_scale_y"] = scalars["focal_scale_x"]  # y stays tied to x (overridden or not)
    a_true = scene.camera.a
    trials = jax.vmap(build_trial, in_axes=(None, 0, 0, 0, None))(a_true, scalars, vectors, noise_keys, gains)
    # gains are shared: give them the batch axis too (every leaf of a batched Trial has one)
    trials = dataclasses.replace(trials, gains=jax.tree.map(lambda g: jnp.broadcast_to(g, (n,) + jnp.shape(g)), gains))
    if scene.true_lens is not None:  # the draws err in A_est and the mount, not in the lens: believed as true
        lens_est = jax.tree.map(lambda c: jnp.broadcast_to(c, (n,)), scene.true_lens)
        trials = dataclasses.replace(trials, lens_est=lens_est)
    return trials, {k: scalars[k] for k in PARAMS}


def _check_override_values(fixed):
    for name in ("focal_scale_x", "focal_scale_y"):
        if name in fixed and not bool(jnp.all(fixed[name] > 0)):
            raise ValueError(f"{name} must be > 0, got min {float(jnp.min(fixed[name]))}")
    for name in ("pp_offset_px", "t_tilde_mm", "start_trans_mm", "noise_px"):
        if name in fixed and not bool(jnp.all(fixed[name] >= 0)):
            raise ValueError(f"{name} must be ≥ 0, got min {float(jnp.min(fixed[name]))}")
    for name in ("r_tilde_deg", "start_rot_deg"):
        if name in fixed and not bool(jnp.all((fixed[name] >= 0) & (fixed[name] <= 180))):
            raise ValueError(
                f"{name} must be in [0, 180], got {np.asarray(fixed[name]).min()}..{np.asarray(fixed[name]).max()}"
            )


def grid(
    dist: TrialDistribution,
    scene: Scene,
    x: Axis,
    y: Axis,
    per_cell: int,
    seed: int = 0,
    gains: control.Gains | None = None,
) -> tuple[Trial, dict[str, np.ndarray]]:
    """Trials on a 2-D grid of two named parameters, ``per_cell`` draws of the others per cell.

    Trial order is ``(iy, ix, k)`` row-major: trial ``(iy * x.n + ix) * per_cell + k``.

    Args:
      dist: distribution of the parameters not on the axes.
      scene: the scene (true camera, dtype).
      x, y: the two axes (different parameters).
      per_cell: trials per grid cell.
      seed: integer seed.

    Returns:
      trials: batched :class:`Trial`, ``n = x.n · y.n · per_cell``.
      params: as :func:`sample`, plus ``grid_ix``, ``grid_iy`` (int) cell indices and
        ``grid_x``, ``grid_y`` the axis values.

    Example:
      >>> grid(TrialDistribution(), default_scene(), Axis("r_tilde_deg", 0, 150, 16),
      ...      Axis("focal_scale", 0.5, 2.0, 16), per_cell=16)
    """
    if not isinstance(x, Axis) or not isinstance(y, Axis):
        raise ValueError(f"x and y must be Axis, got {type(x).__name__}, {type(y).__name__}")
    if set(x.targets) & set(y.targets):
        raise ValueError(f"x and y must be different parameters, got {x.name!r} and {y.name!r}")
    if not isinstance(per_cell, (int, np.integer)) or per_cell < 1:
        raise ValueError(f"per_cell must be an integer ≥ 1, got {per_cell!r}")
    iy, ix, _ = np.meshgrid(np.arange(y.n), np.arange(x.n), np.arange(per_cell), indexing="ij")
    ix, iy = ix.reshape(-1), iy.reshape(-1)
    n = ix.size
    overrides = {x.name: x.values[ix], y.name: y.values[iy]}
    trials, params = sample(dist, scene, n, seed, gains, overrides)
    params = dict(params, grid_ix=ix, grid_iy=iy, grid_x=x.values[ix], grid_y=y.values[iy])
    return trials, params
