"""Small-array algebra for arrays whose *last* axes are the batch ("struct of arrays").

A batch of 3-vectors is a ``(3, B)`` array and a batch of (n, m) matrices an ``(n, m, B)``
array: the small axes lead, every other axis (the batch, and inner point or edge axes) trails and
broadcasts. Sums over a short leading axis are written as adds of whole slices
(:func:`slab_sum`), never as ``reduce`` ops: on XLA's CPU backend a reduce over a major axis of a
batch-last array runs at scalar speed, while adds of slices are elementwise and fuse
(BENCHMARKS.md, "The struct-of-arrays estimator").

Used by the batched vanishing-point stage of :func:`jvs.epipolar.vanishing_points` and by the
struct-of-arrays estimator :mod:`jvs.soa`.
"""

from __future__ import annotations

import jax.numpy as jnp
from jax import lax


def slab_sum(x, axis=0):
    """Sum over a short axis (or a tuple of axes) as explicit adds of slices, left to right.

    XLA's CPU backend runs a ``reduce`` over a major axis of a batch-last array at scalar speed
    (8 squarings of 9 × 9 matrices: 1023 µs per example against 6.5 µs written as slab adds,
    2-core CPU, batch 4096; BENCHMARKS.md, "The struct-of-arrays estimator"); adds of whole slices are elementwise and
    fuse."""
    if isinstance(axis, tuple):
        for ax in sorted(axis, reverse=True):
            x = slab_sum(x, ax)
        return x
    acc = lax.index_in_dim(x, 0, axis, keepdims=False)
    for i in range(1, x.shape[axis]):
        acc = acc + lax.index_in_dim(x, i, axis, keepdims=False)
    return acc


def slab_mean(x, axis):
    return slab_sum(x, axis) / x.shape[axis]


def argmax0(x):
    """First index of the maximum over axis 0 (``jnp.argmax(x, 0)`` without a reduce)."""
    best, idx = x[0], jnp.zeros(x.shape[1:], jnp.int32)
    for i in range(1, x.shape[0]):
        better = x[i] > best
        best = jnp.where(better, x[i], best)
        idx = jnp.where(better, i, idx)
    return idx


def all0(x):
    acc = x[0]
    for i in range(1, x.shape[0]):
        acc = acc & x[i]
    return acc


def sqrt_safe(x):
    pos = x > 0
    return jnp.where(pos, jnp.sqrt(jnp.where(pos, x, 1.0)), 0.0)


def div_safe(num, den):
    nz = den != 0
    return jnp.where(nz, num / jnp.where(nz, den, 1.0), 0.0)


def norm0(x):
    """Euclidean norm over axis 0 (0 at 0), as :func:`jvs.lie.safe_norm`."""
    return sqrt_safe(slab_sum(x * x, axis=0))


def normalize0(x):
    """``x / ‖x‖`` over axis 0, 0 stays 0 (:func:`jvs.lie.normalize`)."""
    n = norm0(x)
    return x / jnp.where(n > 0, n, 1.0)[None]


def unit0(x):
    """``x / ‖x‖`` over axis 0 by the guarded division of :mod:`jvs.nullspace`."""
    return div_safe(x, norm0(x)[None])


def cross(a, b):
    """Cross product of (3, ...) vectors."""
    return jnp.stack([a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]])


def mm(a, b):
    """(n, k, ...) @ (k, m, ...) → (n, m, ...), as k slab products added."""
    acc = a[:, 0, None] * b[None, 0]
    for k in range(1, a.shape[1]):
        acc = acc + a[:, k, None] * b[None, k]
    return acc


def mv(a, x):
    """(n, k, ...) @ (k, ...) → (n, ...)."""
    acc = a[:, 0] * x[0][None]
    for k in range(1, a.shape[1]):
        acc = acc + a[:, k] * x[k][None]
    return acc


def swap01(a):
    return jnp.swapaxes(a, 0, 1)


def det3(m):
    return slab_sum(m[0] * cross(m[1], m[2]), axis=0)


def inv3(m):
    """Adjugate inverse of (3, 3, ...) matrices (:func:`jvs.lie.inv3`)."""
    adj_t = jnp.stack([cross(m[1], m[2]), cross(m[2], m[0]), cross(m[0], m[1])])
    return swap01(adj_t) / det3(m)[None, None]


def det1(h):
    """Scale (3, 3, ...) matrices to determinant 1 (real cube root)."""
    det = det3(h)
    safe = jnp.where(jnp.abs(det) > 0, det, 1.0)
    return h / jnp.cbrt(safe)[None, None]


def pick(x, idx):
    """``x[idx]`` along axis 0 with a per-element index ``idx`` (shape ``x.shape[1:]`` or its
    trailing part): a chain of selects, elementwise."""
    out = x[0]
    pad = (1,) * (x.ndim - 1 - idx.ndim)
    for i in range(1, x.shape[0]):
        out = jnp.where((idx == i).reshape(pad + idx.shape), x[i], out)
    return out


def identity(n, like):
    return jnp.eye(n, dtype=like.dtype).reshape((n, n) + (1,) * (like.ndim - 2))


def homogeneous(pixels):
    """(N, 2, ...) → (N, 3, ...)."""
    return jnp.concatenate([pixels, jnp.ones_like(pixels[:, :1])], axis=1)


def apply(m, pts):
    """(3, 3, B) matrices applied to (N, 3, B) points: (N, 3, B), ``pts @ m.T`` per example."""
    acc = m[None, :, 0] * pts[:, None, 0]
    for k in range(1, 3):
        acc = acc + m[None, :, k] * pts[:, None, k]
    return acc
