"""Null vectors of small matrices as one GPU kernel per tile of examples, their loops kept as loops.

:mod:`jvs.geometry.lanes` writes the algorithms entry by entry, one example per GPU thread; the
program is straight-line code that grows with the matrix (about 16,000 lines of Triton IR for the
eight-point F's 24 × 9 null vector) and Triton compiles it for minutes (BENCHMARKS.md, "Lane
kernels"). Here a Pallas (Triton) program holds a tile of BLK examples with the batch as its
*last* axis — an (N, k) matrix zero-padded to ``(R, C, BLK)``, R and C powers of two — and every
loop of the algorithm is a ``lax.fori_loop`` whose carry is the tile, so the program's size does
not grow with N or k (669 lines for 24 × 9, BENCHMARKS.md, "Tile kernels"). Triton cannot
index a value by a traced index, so a row or column is a masked sum over the tile.

:func:`smallest_right_singular_vector` computes what
:func:`jvs.vision.nullspace.smallest_right_singular_vector` computes, step for step (D/‖D‖_F,
Householder R, ``X = R⁻¹`` with its pivot guard, X/‖X‖_F, ``B = X Xᵀ`` squared ``squarings``
times, B's largest column, one more step through X Xᵀ, the sign), to rounding. It runs behind
that function's ``jax.vmap`` where :func:`jvs.geometry.lanes.kernels_on` names
``null_vector_tile``; :func:`gram_smallest_eigvec`, H∞'s DLT eigenvector, behind
:func:`jvs.geometry.lanes.gram_smallest_eigvec`'s where it names ``gram_eigvec_tile``; its
products are of symmetric matrices, sums of outer products of one column with itself
(:func:`gram_of_columns`).

References: G. H. Golub, C. F. Van Loan, *Matrix Computations* §5.1 (Householder), §7.6
(inverse iteration).
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp

from jvs.geometry import lanes, linalg

#: Examples per Pallas program (the tile's last axis) and its warps, by default.
BLOCK, WARPS = 16, 4


def _unit(x, axis):
    """``x`` over its Frobenius norm along ``axis`` (0 for x = 0), per example."""
    return linalg.safe_div(x, linalg.safe_sqrt(jnp.sum(x * x, axis=axis, keepdims=True)))


def _row(m, i, ri):
    """Row ``i`` of tile ``m`` as (1, C, BLK)."""
    return jnp.sum(jnp.where(ri == i, m, 0.0), axis=0, keepdims=True)


def _col(m, j, ci):
    """Column ``j`` of tile ``m`` as (R, 1, BLK)."""
    return jnp.sum(jnp.where(ci == j, m, 0.0), axis=1, keepdims=True)


def gram_of_columns(p, k, ci):
    """``P Pᵀ`` of a tile ``p`` (C, C, BLK) whose first k columns are set: one outer product of
    column l with itself per step, so one masked sum per step (for a symmetric P, ``P P``)."""
    cols = p.shape[0]

    def add(l, acc):
        col = _col(p, l, ci)  # (C, 1, BLK)
        return acc + col * col.reshape(1, cols, -1)

    return jax.lax.fori_loop(0, k, add, jnp.zeros_like(p))


def reflect(j, a, ri, ci):
    """Column j's Householder reflector ``I − β v vᵀ`` applied to tile ``a`` (it zeroes column j
    below row j; ``v = x + sign(x_j)‖x‖ e_j``, ``β = 2/‖v‖² = 1/(‖x‖(‖x‖ + |x_j|))``, 0 for a zero
    column); ``ri``, ``ci`` the row and column indices."""
    col = _col(a, j, ci)
    x = jnp.where(ri >= j, col, 0.0)
    x_j = jnp.sum(jnp.where(ri == j, col, 0.0), axis=0, keepdims=True)
    norm = linalg.safe_sqrt(jnp.sum(x * x, axis=0, keepdims=True))
    v = jnp.where(ri == j, x_j + jnp.where(x_j >= 0, 1.0, -1.0) * norm, x)
    beta = linalg.safe_div(1.0, norm * (norm + jnp.abs(x_j)))
    w = jnp.sum(v * a, axis=0, keepdims=True)  # vᵀA, (1, C, BLK)
    return a - jnp.where(ci >= j, (beta * v) * w, 0.0)


def _null_vector_kernel(a_ref, o_ref, *, k: int, reflectors: int, squarings: int, eps: float):
    """The smallest right singular vector of every example of an (R, C, BLK) tile of (N, k)
    matrices (zero-padded); writes (C, BLK), the vector in its first k rows."""
    rows, cols = a_ref.shape[0], a_ref.shape[1]
    ri_tall = jax.lax.broadcasted_iota(jnp.int32, (rows, 1, 1), 0)
    ri = jax.lax.broadcasted_iota(jnp.int32, (cols, 1, 1), 0)
    ci = jax.lax.broadcasted_iota(jnp.int32, (1, cols, 1), 1)
    a = _unit(a_ref[...], (0, 1))
    qr = jax.lax.fori_loop(0, reflectors, functools.partial(reflect, ri=ri_tall, ci=ci), a)
    upper = jnp.where((ri_tall < k) & (ci >= ri_tall), qr, 0.0)  # R: the triangle of the first k rows
    r = jnp.sum(upper.reshape(rows // cols, cols, cols, -1), axis=0)  # (C, C, BLK), rows ≥ C were zero
    tiny = eps * linalg.safe_sqrt(jnp.sum(r * r, axis=(0, 1), keepdims=True))
    tiny = jnp.where(tiny > 0, tiny, 1.0 * eps)  # ε‖R‖_F (ε for R = 0)

    def back(t, x):  # row i = k − 1 − t of X = R⁻¹: (e_i − Σ_{l>i} R[i, l] X[l, :]) / R[i, i]
        i = k - 1 - t
        r_i = _row(r, i, ri)  # (1, C, BLK): R[i, l] along the columns
        pivot = jnp.sum(jnp.where(ci == i, r_i, 0.0), axis=1, keepdims=True)
        pivot = jnp.where(jnp.abs(pivot) >= tiny, pivot, jnp.where(pivot >= 0, tiny, -tiny))
        e_i = jnp.where(ci == i, 1.0, 0.0)
        acc = e_i - jnp.sum(jnp.where(ri > i, r_i.reshape(cols, 1, -1) * x, 0.0), axis=0, keepdims=True)
        return jnp.where(ri == i, acc / pivot, x)

    x = _unit(jax.lax.fori_loop(0, k, back, jnp.zeros_like(r)), (0, 1))

    # P Q as one outer product of P's column l and Q's row l per step. (gram_of_columns, one
    # masked sum a step, makes Triton 3.9 spill 24-36 kB a program here: BENCHMARKS.md, "Tile kernels")
    def product(p, q):
        return jax.lax.fori_loop(0, k, lambda l, acc: acc + _col(p, l, ci) * _row(q, l, ri), jnp.zeros_like(p))

    def square(_, b):  # B ← (B / tr B)² (linalg.squared_normalised)
        b = linalg.safe_div(b, jnp.sum(jnp.where(ri == ci, b, 0.0), axis=(0, 1), keepdims=True))
        return product(b, b)

    b = jax.lax.fori_loop(0, squarings, square, product(x, jnp.transpose(x, (1, 0, 2))))
    big = jnp.argmax(jnp.sum(b * b, axis=0, keepdims=True), axis=1, keepdims=True).astype(
        jnp.int32
    )  # B's largest column
    col = jnp.sum(jnp.where(ci == big, b, 0.0), axis=1, keepdims=True)  # (C, 1, BLK)
    v = _unit(jnp.sum(b * col.reshape(1, cols, -1), axis=1, keepdims=True), 0)  # B col
    v = _unit(jnp.sum(x * jnp.sum(x * v, axis=0, keepdims=True), axis=1, keepdims=True), 0)  # X Xᵀ v
    top = jnp.max(jnp.abs(v), axis=0, keepdims=True)
    lead = jnp.max(jnp.where(jnp.abs(v) == top, v, -jnp.inf), axis=0, keepdims=True)
    o_ref[...] = jnp.where(lead < 0, -v, v).reshape(cols, -1)


def _gram_eigvec_kernel(a_ref, o_ref, *, n_rows: int, k: int, squarings: int, shift: float):
    """The smallest eigenvector of every example's Gram ``DᵀD`` of an (R, C, BLK) tile of (N, k)
    design matrices (zero-padded; N = ``n_rows``); writes (C, BLK), the vector in its first k rows."""
    cols = a_ref.shape[1]
    ri_tall = jax.lax.broadcasted_iota(jnp.int32, (a_ref.shape[0], 1, 1), 0)
    ri = jax.lax.broadcasted_iota(jnp.int32, (cols, 1, 1), 0)
    ci = jax.lax.broadcasted_iota(jnp.int32, (1, cols, 1), 1)
    d = a_ref[...]

    def gram(n, g):  # G += D[n]ᵀ D[n] (linalg.gram)
        row = _row(d, n, ri_tall)
        return g + row.reshape(cols, 1, -1) * row

    g = jax.lax.fori_loop(0, n_rows, gram, jnp.zeros((cols, cols, d.shape[2]), d.dtype))
    diag = (ri == ci) & (ri < k)
    g = g + jnp.where(diag, shift * jnp.sum(jnp.where(diag, g, 0.0), axis=(0, 1), keepdims=True), 0.0)

    def eliminate(p, a):  # Gauss–Jordan on pivot a[p, p] (linalg.spd_inverse)
        a_p = _row(a, p, ri)
        pivot = jnp.sum(jnp.where(ci == p, a_p, 0.0), axis=1, keepdims=True)
        row = jnp.where(ci == p, 1.0, a_p) / pivot
        col = jnp.where(ri == p, 0.0, _col(a, p, ci))
        a = jnp.where(ci == p, 0.0, a) - col * row
        return jnp.where(ri == p, row, a)

    b = jax.lax.fori_loop(0, k, eliminate, g)
    b = 0.5 * (b + jnp.transpose(b, (1, 0, 2)))

    def square(_, b):  # B ← (B / tr B)² (linalg.squared_normalised), B symmetric: B B = B Bᵀ
        b = linalg.safe_div(b, jnp.sum(jnp.where(ri == ci, b, 0.0), axis=(0, 1), keepdims=True))
        return gram_of_columns(b, k, ci)

    b = jax.lax.fori_loop(0, squarings, square, b)
    big = jnp.argmax(jnp.sum(b * b, axis=0, keepdims=True), axis=1, keepdims=True).astype(jnp.int32)
    col = jnp.sum(jnp.where(ci == big, b, 0.0), axis=1, keepdims=True)  # B's largest column, (C, 1, BLK)
    o_ref[...] = _unit(jnp.sum(b * col.reshape(1, cols, -1), axis=1, keepdims=True), 0).reshape(cols, -1)


def to_tile(d: jax.Array, blk: int) -> jax.Array:
    """A batch of (N, k) matrices ``d`` (B, N, k) as the batch-minor tile ``(R, C, B')``: R, C the
    powers of two ≥ max(N, k) and k, B' the multiple of ``blk`` ≥ B, zero-padded."""
    b, n, k = d.shape
    rows, cols = lanes.next_pow2(max(n, k)), lanes.next_pow2(k)
    return jnp.pad(jnp.transpose(d, (1, 2, 0)), ((0, rows - n), (0, cols - k), (0, -(-b // blk) * blk - b)))


def triton_params(num_warps: int, interpret: bool) -> dict:
    """``pallas_call``'s keyword for a Triton program of ``num_warps`` warps (none to interpret)."""
    if interpret:
        return {}
    from jax.experimental.pallas import triton as pl_triton  # noqa: PLC0415 (Pallas only where a kernel runs)

    return {"compiler_params": pl_triton.CompilerParams(num_warps=num_warps, num_stages=1)}


def _per_tile(kernel, d: jax.Array, blk: int, num_warps: int, interpret: bool) -> jax.Array:
    """``kernel`` (an (R, C, BLK) tile in, a (C, BLK) vector per example out) over the batch ``d``
    (B, N, k) as one Pallas call, one program per ``blk`` examples; (B, k)."""
    from jax.experimental import pallas as pl  # noqa: PLC0415 (Pallas only where a kernel runs)

    b, _, k = d.shape
    tile = to_tile(d, blk)
    rows, cols, bp = tile.shape
    out = pl.pallas_call(
        kernel,
        out_shape=jax.ShapeDtypeStruct((cols, bp), d.dtype),
        grid=(bp // blk,),
        in_specs=[pl.BlockSpec((rows, cols, blk), lambda i: (0, 0, i))],
        out_specs=pl.BlockSpec((cols, blk), lambda i: (0, i)),
        interpret=interpret,
        **triton_params(num_warps, interpret),
    )(tile)
    return out[:k, :b].T


def smallest_right_singular_vector(
    d: jax.Array, squarings: int, blk: int = BLOCK, num_warps: int = WARPS, interpret: bool = False
) -> jax.Array:
    """(B, k) unit null vectors of a batch of (N, k) matrices ``d`` (B, N, k) in one Pallas call
    (:func:`jvs.vision.nullspace.smallest_right_singular_vector` per example, to rounding).

    Args:
      d: (B, N, k); B any size (padded to a multiple of ``blk`` with zero matrices).
      squarings: squarings of the inverse iteration.
      blk: examples per Pallas program (a power of two); num_warps: its warps.
      interpret: run through Pallas' interpreter (any backend: tests).
    """
    _, n, k = d.shape
    kernel = functools.partial(
        _null_vector_kernel,
        k=k,
        reflectors=min(k, max(n, k) - 1),  # as nullspace.householder_r
        squarings=squarings,
        eps=float(jnp.finfo(d.dtype).eps),
    )
    return _per_tile(kernel, d, blk, num_warps, interpret)


def gram_smallest_eigvec(
    d: jax.Array, squarings: int, shift: float, blk: int = BLOCK, num_warps: int = WARPS, interpret: bool = False
) -> jax.Array:
    """(B, k) unit eigenvectors of the smallest eigenvalue of the Grams ``DᵀD`` of a batch of
    (N, k) design matrices ``d`` (B, N, k) in one Pallas call:
    ``linalg.smallest_eigvec_psd(linalg.gram(D), squarings, shift)`` per example, to rounding
    (sign arbitrary as there).

    Args:
      d: (B, N, k); B any size (padded to a multiple of ``blk`` with zero matrices).
      squarings: squarings of the inverse iteration; shift: the relative diagonal shift.
      blk: examples per Pallas program (a power of two); num_warps: its warps.
      interpret: run through Pallas' interpreter (any backend: tests).
    """
    _, n, k = d.shape
    kernel = functools.partial(_gram_eigvec_kernel, n_rows=n, k=k, squarings=squarings, shift=shift)
    return _per_tile(kernel, d, blk, num_warps, interpret)
