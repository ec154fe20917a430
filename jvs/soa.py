"""The paper's estimator in struct-of-arrays form: the batch as the minor axis.

:func:`jvs.epipolar.estimate_vanishing` is written for one example and batched with
``jax.vmap``, so every small matrix of a batch lies batch-major, ``(B, 24, 9)``, and XLA meets
thousands of tiny matrices. Here the same arithmetic is written for arrays whose *last* axis is
the batch: a (3, 3) matrix of a batch is a ``(3, 3, B)`` array, so every matrix entry is a
contiguous ``(B,)`` vector and each step of the algorithm is an elementwise operation (or a sum
over a short leading axis) on long vectors, which one might expect XLA to fuse into few kernels
(measured on the CPU it does not pay overall; see below). The algorithms are those of the
reference, step for step:

* vanishing points: total-least-squares lines (closed-form 2 × 2 principal axis) and the 3 × 3
  adjugate power iteration (:func:`jvs.epipolar.vanishing_points`);
* H∞ by the normalised DLT of eq 6 (all three rows of ``q × H p = 0``), the 9 × 9 Gram's smallest
  eigenvector by Gauss–Jordan inverse and repeated squaring (:func:`jvs.lie.smallest_eigvec_psd`);
* the eight-point F (eq 5) from the design matrix itself: Hartley normalisation, Householder QR,
  inverse iteration through R's own inverse, rank 2 by ``F (I − v vᵀ)``
  (:func:`jvs.fundamental.fundamental_matrix`, :func:`jvs.nullspace.smallest_right_singular_vector`);
* θ and the axis from ``M = a_est⁻¹ H∞ a_est`` (eq 8), the epipoles with cheirality, d(T).

One change of evaluation order that leaves the result unchanged in exact arithmetic: the
squarings of the symmetric inverse-iteration matrices compute the upper triangle and mirror it.
Sums over the short axes are written as adds of whole slices (:func:`_sum`), not ``reduce``
ops, and the Householder QR runs through the reference under ``vmap`` over the last axis: both
for XLA's CPU backend (measured, BENCHMARKS.md, "The struct-of-arrays estimator", where this form is 2× *slower* than
the reference overall on 2 CPU cores; the GPU is not measured). Results agree with the reference
to rounding (``tests/test_soa.py``), not bitwise.

Forward only: :func:`estimate_vanishing` is a ``jax.custom_batching.custom_vmap`` whose
single-example meaning is the reference and whose ``vmap`` rule runs :func:`estimate_batch`;
``custom_vmap`` has no differentiation rule, so gradients go through the reference
(:mod:`jvs.worst_case` never uses this path).

Frames and conventions as in :mod:`jvs.epipolar` (frame 1 the goal camera, frame 2 the current
one, ``x_targetᵀ F x_current = 0``, ``H∞ ∝ A R A⁻¹``).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from jvs import camera as cam
from jvs import epipolar, nullspace
from jvs.batch_last import (
    all0,
    apply,
    argmax0,
    cross,
    det1,
    div_safe,
    homogeneous,
    identity,
    inv3,
    mm,
    mv,
    norm0,
    normalize0,
    pick,
    slab_sum,
    sqrt_safe,
    swap01,
    unit0,
)
from jvs.nullspace import INVERSE_SQUARINGS


def _sym_square(b):
    """``b @ b`` of symmetric (n, n, ...) matrices: the upper triangle, mirrored (exactly
    symmetric, as the full product of a symmetric matrix is in floating point)."""
    n = b.shape[0]
    entries = {}
    for i in range(n):
        for j in range(i, n):
            entries[i, j] = slab_sum(b[i] * b[:, j], axis=0)
    return jnp.stack([jnp.stack([entries[min(i, j), max(i, j)] for j in range(n)]) for i in range(n)])


def _trace(b):
    t = b[0, 0]
    for i in range(1, b.shape[0]):
        t = t + b[i, i]
    return t


# --------------------------------------------------------------------------- null vectors


def _householder_r(d):
    """R of a Householder QR of (N, k, B) matrices: (k, k, B), by the reference
    :func:`jvs.nullspace.householder_r` under ``vmap`` over the last axis.

    Written batch-last (the whole matrix, a list of rows, or reductions over its rows), XLA's
    CPU backend ran this QR 10–500× slower than the batch-first reference (20 µs per 24 × 9
    design; 0.2–10 ms batch-last, batch 4096, BENCHMARKS.md, "The struct-of-arrays estimator"), so the reference's
    layout is kept for this stage."""
    return jax.vmap(nullspace.householder_r, in_axes=-1, out_axes=-1)(d)


def _triangular_inverse(r):
    """Inverse of upper-triangular (k, k, B) R, pivots guarded at ``ε‖R‖_F``
    (:func:`jvs.nullspace._triangular_inverse`)."""
    k = r.shape[0]
    eps = jnp.finfo(r.dtype).eps
    norm = sqrt_safe(slab_sum(r * r, axis=(0, 1)))
    tiny = eps * jnp.where(norm > 0, norm, 1.0)
    eye = identity(k, r)[:, :, 0]
    out = [None] * k
    for i in reversed(range(k)):
        di = r[i, i]
        di = jnp.where(jnp.abs(di) >= tiny, di, jnp.where(di >= 0, tiny, -tiny))
        acc = jnp.broadcast_to(eye[i][:, None], (k,) + di.shape).astype(r.dtype)
        for l in range(i + 1, k):
            acc = acc - r[i, l][None] * out[l]
        out[i] = acc / di[None]
    return jnp.stack(out)


def _canonical_sign(v):
    big = pick(v, argmax0(jnp.abs(v)))
    return jnp.where(big[None] < 0, -v, v)


def smallest_right_singular_vector(d, squarings: int = INVERSE_SQUARINGS):
    """(k, B) unit smallest right singular vectors of (N, k, B) matrices, sign canonical.

    :func:`jvs.nullspace.smallest_right_singular_vector` (``method="inverse"``) with the batch
    last: scale by ``1/‖D‖_F``, Householder R, ``X = R⁻¹``, ``B = X Xᵀ``, ``squarings``
    squarings, B's largest column, one more step through X.
    """
    scale = sqrt_safe(slab_sum(d * d, axis=(0, 1)))
    d = div_safe(d, scale[None, None])
    x = _triangular_inverse(_householder_r(d))
    x = div_safe(x, sqrt_safe(slab_sum(x * x, axis=(0, 1)))[None, None])
    b = mm(x, swap01(x))
    for _ in range(squarings):
        b = div_safe(b, _trace(b)[None, None])
        b = _sym_square(b)
    col = pick(swap01(b), argmax0(slab_sum(b * b, axis=0)))  # b[:, argmax]
    v = unit0(mv(b, col))
    v = unit0(mv(x, mv(swap01(x), v)))
    return _canonical_sign(v)


def _spd_inverse(a):
    """Gauss–Jordan inverse of SPD (n, n, B) matrices (:func:`jvs.lie.spd_inverse`)."""
    n = a.shape[0]
    for k in range(n):
        e = (jnp.arange(n) == k).reshape((n, 1))
        pivot = a[k, k]
        row = jnp.where(e, 1.0, a[k]) / pivot[None]
        col = jnp.where(e, 0.0, a[:, k])
        a = jnp.where(e.reshape(1, n, 1), 0.0, a) - col[:, None] * row[None, :]
        a = jnp.where(e.reshape(n, 1, 1), row[None, :], a)
    return a


def smallest_eigvec_psd(g, squarings: int = 5):
    """(n, B) smallest eigenvectors of PSD (n, n, B) Grams (:func:`jvs.lie.smallest_eigvec_psd`)."""
    n = g.shape[0]
    shift = 3e-7 if g.dtype == jnp.float32 else 1e-12
    b = _spd_inverse(g + shift * _trace(g)[None, None] * identity(n, g))
    b = 0.5 * (b + swap01(b))
    for _ in range(squarings):
        b = b / _trace(b)[None, None]
        b = _sym_square(b)
    col = pick(swap01(b), argmax0(slab_sum(b * b, axis=0)))
    return normalize0(mv(b, col))


# --------------------------------------------------------------------------- stages


def h_infinity(v_current, v_target, conditioner, conditioner_inv):
    """(3, 3, B) H∞ from (K, 3, B) vanishing-point pairs, det 1
    (:func:`jvs.epipolar.h_infinity_from_vanishing_points` with a conditioner; eq 6, 7)."""
    p = swap01(normalize0(swap01(apply(conditioner, v_current))))  # (K, 3, B)
    q = swap01(normalize0(swap01(apply(conditioner, v_target))))
    zero = jnp.zeros_like(q[:, 0])
    jq = jnp.stack(
        [
            jnp.stack([zero, -q[:, 2], q[:, 1]], axis=1),
            jnp.stack([q[:, 2], zero, -q[:, 0]], axis=1),
            jnp.stack([-q[:, 1], q[:, 0], zero], axis=1),
        ],
        axis=1,
    )  # (K, 3, 3, B): J(q)
    design = (jq[:, :, :, None] * p[:, None, None, :]).reshape((-1, 9) + p.shape[2:])  # (3K, 9, B)
    gram = slab_sum(design[:, :, None] * design[:, None, :], axis=0)
    h_hat = smallest_eigvec_psd(gram).reshape((3, 3) + p.shape[2:])
    return det1(mm(mm(conditioner_inv, h_hat), conditioner))


def _hartley(pixels):
    """Hartley similarity of (N, 2, B) pixels (equal weights): its scale s (B,), centroid (2, B)."""
    n = pixels.shape[0]
    w = jnp.asarray(1.0 / n, pixels.dtype)
    centroid = slab_sum(w * pixels, axis=0)
    mean_dist = slab_sum(w * norm0(swap01(pixels - centroid[None])), axis=0)
    s = jnp.sqrt(jnp.asarray(2.0, pixels.dtype)) / jnp.maximum(mean_dist, 1e-12)
    return s, centroid


def _hartley_matrix(s, c):
    zero, one = jnp.zeros_like(s), jnp.ones_like(s)
    return jnp.stack([jnp.stack([s, zero, -s * c[0]]), jnp.stack([zero, s, -s * c[1]]), jnp.stack([zero, zero, one])])


def fundamental_matrix(x_target, x_current):
    """(3, 3, B) normalised eight-point F of (N, 2, B) pixel pairs, rank 2, unit Frobenius norm,
    ``x_targetᵀ F x_current = 0`` (eq 5; :func:`jvs.fundamental.fundamental_matrix`)."""
    t1 = _hartley_matrix(*_hartley(x_target))
    t2 = _hartley_matrix(*_hartley(x_current))
    m1 = apply(t1, homogeneous(x_target))  # (N, 3, B)
    m2 = apply(t2, homogeneous(x_current))
    design = (m1[:, :, None] * m2[:, None, :]).reshape((m1.shape[0], 9) + m1.shape[2:])
    f_hat = smallest_right_singular_vector(design).reshape((3, 3) + m1.shape[2:])
    v = smallest_right_singular_vector(f_hat)  # rank 2: F̂ (I − v vᵀ)
    f_hat = f_hat - mv(f_hat, v)[:, None] * v[None, :]
    f = mm(mm(swap01(t1), f_hat), t2)
    return div_safe(f, sqrt_safe(slab_sum(f * f, axis=(0, 1)))[None, None])


def _null_vector_by_cross(rows):
    """(3, B) unit vectors orthogonal to the rows of rank-≤2 (3, 3, B) matrices."""
    c = jnp.stack([cross(rows[0], rows[1]), cross(rows[1], rows[2]), cross(rows[2], rows[0])])
    return normalize0(pick(c, argmax0(slab_sum(c * c, axis=1))))


def rotation_from_m(m):
    """θ (B,) and axis (3, B) from ``M = a_est⁻¹ H∞ a_est`` (det 1; eq 8, section 2)."""
    cos_t = jnp.clip(0.5 * (_trace(m) - 1.0), -1.0, 1.0)
    sin_sq = 1.0 - cos_t**2
    sin_t = jnp.where(sin_sq > 1e-12, jnp.sqrt(jnp.where(sin_sq > 1e-12, sin_sq, 1.0)), 0.0)
    theta = jnp.arctan2(sin_t, cos_t)
    v = _null_vector_by_cross(m - identity(3, m))
    e = pick(identity(3, m), argmax0(-jnp.abs(v)))  # the basis vector least aligned with v
    y = cross(v, e)
    sign = jnp.where(slab_sum(v * cross(y, mv(m, y)), axis=0) < 0, -1.0, 1.0).astype(m.dtype)
    return theta, sign[None] * v


def _cheirality_sign(m1, m2, m, u):
    """+1 where ``u`` (3, B) puts most of the (N, 3, B) ray pairs in front of both cameras."""
    b = -apply(m, m2)
    aa, bb, ab = slab_sum(m1 * m1, 1), slab_sum(b * b, 1), slab_sum(m1 * b, 1)
    au, bu = slab_sum(m1 * u[None], 1), slab_sum(b * u[None], 1)
    det = aa * bb - ab * ab
    safe = jnp.where(jnp.abs(det) > 1e-20, det, 1.0)
    z1, z2 = (bb * au - ab * bu) / safe, (aa * bu - ab * au) / safe
    return jnp.where(slab_sum(jnp.sign(z1) + jnp.sign(z2), axis=0) >= 0, 1.0, -1.0).astype(m.dtype)


def translation_directions(f, m, a_inv, rays_target, rays_current):
    """Unit ``ÃT/‖ÃT‖`` (frame 1) and ``ÃRᵀT/‖ÃRᵀT‖`` (frame 2), (3, B) each, signs by
    cheirality (:func:`jvs.epipolar.translation_directions`)."""
    u1 = normalize0(mv(a_inv, _null_vector_by_cross(swap01(f))))
    u2 = normalize0(mv(a_inv, _null_vector_by_cross(f)))
    s1 = _cheirality_sign(rays_target, rays_current, m, u1)
    s2 = _cheirality_sign(rays_target, rays_current, m, mv(m, u2))
    return s1[None] * u1, s2[None] * u2


def disparity(h, x_current, x_target):
    """(B,) d(T) = ‖ý(T) − y0‖ over (N, 2, B) pixels (section 2, eq 7)."""
    p = apply(h, homogeneous(x_current))
    w = p[:, 2:]
    safe_w = jnp.where(jnp.abs(w) > 1e-12, w, 1e-12)
    r = p[:, :2] / safe_w - x_target
    return sqrt_safe(slab_sum(r * r, axis=(0, 1)))


# --------------------------------------------------------------------------- the estimator


def estimate_batch(ctx: epipolar.Context, current: cam.Measurement) -> epipolar.Estimate:
    """:func:`jvs.epipolar.estimate_vanishing` of a batch, through the batch-last stages above.

    Args:
      ctx: a batch of contexts, every array leaf with a leading batch axis B (as ``jax.vmap``
        would hand them): a_est (B, 3, 3), goal corners (B, N, 2), goal_rays (B, N, 3),
        goal_vps (B, K, 3).
      current: a batch of measurements: corners (B, N, 2), edge_samples (B, E, S, 2).

    Returns:
      the :class:`jvs.epipolar.Estimate` of every example, leading batch axis (as ``vmap``).
    """
    if ctx.goal_vps is None:
        raise ValueError("the vanishing estimator needs a target with line directions (lines_by_direction)")
    last = lambda x: jnp.moveaxis(x, 0, -1)  # noqa: E731
    a_est, a_inv = last(ctx.a_est), last(ctx.a_est_inv)
    goal_corners, goal_rays, goal_vps = last(ctx.goal.corners), last(ctx.goal_rays), last(ctx.goal_vps)
    corners, samples = last(current.corners), last(current.edge_samples)

    v_cur = epipolar.vanishing_points_batch_last(samples, ctx.lines_by_direction, a_inv, inv3(a_inv))
    h = h_infinity(v_cur, goal_vps, a_inv, inv3(a_inv))
    f = fundamental_matrix(goal_corners, corners)
    rays = apply(a_inv, homogeneous(corners))
    m = det1(mm(mm(a_inv, h), a_est))
    theta, axis = rotation_from_m(m)
    t1, t2 = translation_directions(f, m, a_inv, goal_rays, rays)
    d = disparity(h, corners, goal_corners)

    finite = lambda x: all0(jnp.isfinite(x).reshape(-1, x.shape[-1]))  # noqa: E731
    ok = finite(h) & finite(theta[None]) & finite(axis) & finite(t1) & finite(t2) & finite(d[None]) & finite(f)
    clean = lambda x: jnp.where(ok, x, jnp.zeros_like(x))  # noqa: E731
    first = lambda x: jnp.moveaxis(x, -1, 0)  # noqa: E731
    return epipolar.Estimate(
        h_inf=first(jnp.where(ok, h, identity(3, h))),
        theta=clean(theta),
        axis=first(clean(axis)),
        t_target=first(clean(t1)),
        t_current=first(clean(t2)),
        d=clean(d),
        ok=ok,
    )


def _broadcast_unbatched(axis_size, tree, batched):
    return jax.tree.map(
        lambda x, b: x if b else jnp.broadcast_to(x, (axis_size,) + jnp.shape(x)),
        tree,
        batched,
    )


@jax.custom_batching.custom_vmap
def estimate_vanishing(ctx: epipolar.Context, current: cam.Measurement, key: jax.Array) -> epipolar.Estimate:
    """:func:`jvs.epipolar.estimate_vanishing` (same signature, one example) whose ``jax.vmap``
    runs the struct-of-arrays :func:`estimate_batch`. Forward only (no gradient rule)."""
    return epipolar.estimate_vanishing(ctx, current, key)


@estimate_vanishing.def_vmap
def _estimate_vanishing_vmap(axis_size, in_batched, ctx, current, key):
    ctx_b, cur_b, _ = in_batched
    ctx = _broadcast_unbatched(axis_size, ctx, ctx_b)
    current = _broadcast_unbatched(axis_size, current, cur_b)
    out = estimate_batch(ctx, current)
    return out, jax.tree.map(lambda _: True, out)


#: The struct-of-arrays estimator, a drop-in :class:`jvs.epipolar.Estimator` for "vanishing".
ESTIMATOR = epipolar.Estimator(estimate_vanishing, needs_lines=True, min_points=8)
