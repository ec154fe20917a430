"""Small linear algebra written lane by lane, and the GPU kernels that run it one trial per lane.

Under ``jax.vmap`` every small matrix of a batch lies batch-major, ``(B, 24, 9)``, and XLA's GPU
backend runs an algorithm on it as one fused kernel per step (each Householder reflector, each
squaring of inverse iteration), every kernel reading and writing the whole batch's matrices
from and to device memory: the closed loop is bound by that traffic, not by its arithmetic
(BENCHMARKS.md, "GPU profile of the closed loop"). Here the same algorithms are written for a
matrix held as Python lists of *lanes*, arrays of one shape (one entry of every example): a
(3, 3) matrix is a list of three rows of three lanes, and every step is elementwise over the
lanes. In a Pallas (Triton) kernel a lane is one example per GPU thread, so a whole algorithm
runs from registers, reading its input and writing its result once (:func:`batched`).

Each ``*_lanes`` function computes what its reference in :mod:`jvs.geometry.linalg` or
:mod:`jvs.vision.nullspace` computes, step for step; results agree to rounding, not bitwise (the
symmetric products compute the upper triangle and mirror it; zero entries of triangular factors
are skipped). :func:`vmap_kernel` puts a kernel behind a single-example function: the function
stays the reference (its value on one example and its derivatives), and ``jax.vmap`` of it runs
the kernel where :func:`kernels_on` says so, the reference under ``vmap`` elsewhere.

References: G. H. Golub, C. F. Van Loan, *Matrix Computations* §5.1 (Householder), §7.6
(inverse iteration).
"""

from __future__ import annotations

import functools
import os
from collections.abc import Callable, Sequence

import jax
import jax.numpy as jnp

from jvs.geometry import linalg

#: Which :func:`vmap_kernel` functions run their Pallas kernel under ``jax.vmap`` on a GPU: a set
#: of kernel names (:data:`NAMES`), True (all) or False/empty (none, the default: the XLA
#: reference under ``vmap``). Off by default because Triton compiles the eight-point null
#: vector's kernel for minutes (BENCHMARKS.md, "Lane kernels"). ``JVS_KERNELS`` in the
#: environment before jvs is imported sets it: ``1`` (all), ``0`` (none) or names separated by
#: commas. Read at trace time; kernels run only where the default backend is a GPU (or when
#: :data:`INTERPRET` is set).
KERNELS: bool | frozenset[str] = {"1": True, "0": False, "": False}.get(
    os.environ.get("JVS_KERNELS", ""), frozenset(os.environ.get("JVS_KERNELS", "").split(","))
)

#: The kernels of jvs: the eight-point F's null vector (:mod:`jvs.vision.nullspace`), one
#: example per thread (``null_vector``) or a tile of examples per program with the loops kept
#: (``null_vector_tile``, :mod:`jvs.geometry.tiles`), and the H∞ DLT's Gram eigenvector
#: (:func:`gram_smallest_eigvec`), likewise (``gram_eigvec``, ``gram_eigvec_tile``).
NAMES = ("null_vector", "null_vector_tile", "gram_eigvec", "gram_eigvec_tile")

#: Run the kernels through Pallas' interpreter on any backend (tests on a CPU).
INTERPRET = False

#: Examples per kernel program (one per GPU thread: 4 warps of 32).
BLOCK = 128

Lanes = list  # a vector: list of lanes; a matrix: list of rows of lanes


def kernels_on(name: str) -> bool:
    """Whether the kernel ``name`` (of :data:`NAMES`) runs under ``vmap`` (:data:`KERNELS`, a GPU
    or :data:`INTERPRET`)."""
    if name not in NAMES:
        raise ValueError(f"kernel name must be one of {NAMES}, got {name!r}")
    chosen = KERNELS if isinstance(KERNELS, bool) else name in KERNELS
    return chosen and (INTERPRET or jax.default_backend() == "gpu")


# --------------------------------------------------------------------------- guarded lane arithmetic


def sqrt_safe(x):
    """``√x`` for ``x ≥ 0``, 0 at 0 (:func:`jvs.geometry.linalg.safe_sqrt`)."""
    pos = x > 0
    return jnp.where(pos, jnp.sqrt(jnp.where(pos, x, 1.0)), 0.0)


def div_safe(num, den):
    """``num / den`` where ``den ≠ 0``, else 0 (:func:`jvs.geometry.linalg.safe_div`)."""
    nz = den != 0
    return jnp.where(nz, num / jnp.where(nz, den, 1.0), 0.0)


def _sum(xs):
    acc = xs[0]
    for x in xs[1:]:
        acc = acc + x
    return acc


def norm(v: Lanes):
    """Euclidean norm of a vector of lanes, 0 at 0 (:func:`jvs.geometry.linalg.safe_norm`)."""
    return sqrt_safe(_sum([x * x for x in v]))


def normalize(v: Lanes) -> Lanes:
    """``v / ‖v‖``, 0 stays 0 (:func:`jvs.geometry.linalg.normalize`)."""
    n = norm(v)
    n = jnp.where(n > 0, n, 1.0)
    return [x / n for x in v]


def frobenius_unit(m: Lanes) -> Lanes:
    """``m / ‖m‖_F`` (0 for m = 0; :func:`jvs.geometry.linalg.frobenius_unit`)."""
    n = norm([x for row in m for x in row])
    return [[div_safe(x, n) for x in row] for row in m]


def _argmax_first(xs):
    """Index lane of the first maximum of a list of lanes (``jnp.argmax``)."""
    best, idx = xs[0], jnp.zeros(jnp.shape(xs[0]), jnp.int32)
    for i in range(1, len(xs)):
        better = xs[i] > best
        best = jnp.where(better, xs[i], best)
        idx = jnp.where(better, i, idx)
    return idx


def _pick(xs, idx):
    """``xs[idx]`` for a lane index ``idx``: a chain of selects."""
    out = xs[0]
    for i in range(1, len(xs)):
        out = jnp.where(idx == i, xs[i], out)
    return out


def _canonical_sign(v: Lanes) -> Lanes:
    big = _pick(v, _argmax_first([jnp.abs(x) for x in v]))
    return [jnp.where(big < 0, -x, x) for x in v]


def _trace(b):
    return _sum([b[i][i] for i in range(len(b))])


def _sym_square(b):
    """``b @ b`` of a symmetric matrix: the upper triangle, mirrored."""
    n = len(b)
    up = {(i, j): _sum([b[i][l] * b[l][j] for l in range(n)]) for i in range(n) for j in range(i, n)}
    return [[up[min(i, j), max(i, j)] for j in range(n)] for i in range(n)]


def _squarings(b, squarings: int):
    """``b ← (b / tr b)²`` ``squarings`` times (:func:`jvs.geometry.linalg.squared_normalised`) for
    a symmetric matrix of lanes, as a ``lax.fori_loop`` over its upper triangle."""
    n = len(b)
    keys = [(i, j) for i in range(n) for j in range(i, n)]

    def body(_, up):
        up = dict(zip(keys, up, strict=True))
        full = [[up[min(i, j), max(i, j)] for j in range(n)] for i in range(n)]
        t = _trace(full)
        sq = _sym_square([[div_safe(e, t) for e in row] for row in full])
        return tuple(sq[i][j] for i, j in keys)

    up = jax.lax.fori_loop(0, squarings, body, tuple(b[i][j] for i, j in keys))
    up = dict(zip(keys, up, strict=True))
    return [[up[min(i, j), max(i, j)] for j in range(n)] for i in range(n)]


def _mv(a, x):
    return [_sum([a[i][l] * x[l] for l in range(len(x))]) for i in range(len(a))]


def _column_of_largest_norm(b):
    """``b[:, argmax_j Σ_i b_ij²]`` (the reference's ``b[:, jnp.argmax(jnp.sum(b * b, axis=0))]``)."""
    n = len(b)
    idx = _argmax_first([_sum([b[i][j] * b[i][j] for i in range(n)]) for j in range(n)])
    return [_pick(b[i], idx) for i in range(n)]


# --------------------------------------------------------------------------- the algorithms


def householder_r_lanes(d: Lanes) -> Lanes:
    """(k, k) triangle R of a Householder QR of an (N, k) matrix of lanes, zeros below the
    diagonal as Python 0.0 (:func:`jvs.vision.nullspace.householder_r`): the same reflectors,
    applied only to the rows and columns they change."""
    n, k = len(d), len(d[0])
    a = [list(row) for row in d]
    if n < k:
        a += [[0.0] * k for _ in range(k - n)]
        n = k
    for j in range(min(k, n - 1)):
        x_j = a[j][j]
        norm_x = sqrt_safe(_sum([a[i][j] * a[i][j] for i in range(j, n)]))
        sign = jnp.where(x_j >= 0, 1.0, -1.0)
        v = [x_j + sign * norm_x] + [a[i][j] for i in range(j + 1, n)]
        beta = div_safe(2.0, 2.0 * norm_x * (norm_x + jnp.abs(x_j)))
        bv = [beta * vi for vi in v]
        for c in range(j, k):
            w = _sum([v[i - j] * a[i][c] for i in range(j, n)])
            for i in range(j, n):
                a[i][c] = a[i][c] - bv[i - j] * w
    return [[a[i][c] if c >= i else 0.0 for c in range(k)] for i in range(k)]


def _triangular_inverse_lanes(r: Lanes, eps: float) -> Lanes:
    """Inverse of an upper-triangular R of lanes by back substitution, pivots below ``ε‖R‖_F``
    replaced by ``±ε‖R‖_F`` (:func:`jvs.vision.nullspace._triangular_inverse`)."""
    k = len(r)
    nrm = norm([r[i][c] for i in range(k) for c in range(i, k)])
    tiny = eps * jnp.where(nrm > 0, nrm, 1.0)
    rows: list = [None] * k
    for i in reversed(range(k)):
        di = r[i][i]
        di = jnp.where(jnp.abs(di) >= tiny, di, jnp.where(di >= 0, tiny, -tiny))
        acc = [0.0] * k
        acc[i] = 1.0
        for l in range(i + 1, k):
            for c in range(l, k):
                acc[c] = acc[c] - r[i][l] * rows[l][c]
        rows[i] = [acc[c] / di if c >= i else 0.0 for c in range(k)]
    return rows


def smallest_right_singular_vector_lanes(d: Lanes, squarings: int, eps: float) -> Lanes:
    """Unit right singular vector of the smallest singular value of an (N, k) matrix of lanes,
    sign canonical: :func:`jvs.vision.nullspace.smallest_right_singular_vector` (scale, Householder
    R, ``X = R⁻¹``, ``B = X Xᵀ``, ``squarings`` squarings, B's largest column, one step through X).
    ``eps`` is the dtype's machine epsilon."""
    r = householder_r_lanes(frobenius_unit(d))
    x = frobenius_unit(_triangular_inverse_lanes(r, eps))
    k = len(x)
    up = {(i, j): _sum([x[i][l] * x[j][l] for l in range(max(i, j), k)]) for i in range(k) for j in range(i, k)}
    b = _squarings([[up[min(i, j), max(i, j)] for j in range(k)] for i in range(k)], squarings)
    v = normalize(_mv(b, _column_of_largest_norm(b)))
    xt_v = [_sum([x[l][c] * v[l] for l in range(k)]) for c in range(k)]  # Xᵀ v
    v = normalize(_mv(x, xt_v))
    return _canonical_sign(v)


def spd_inverse_lanes(a: Lanes) -> Lanes:
    """Gauss–Jordan inverse of a symmetric positive-definite matrix of lanes
    (:func:`jvs.geometry.linalg.spd_inverse`)."""
    n = len(a)
    a = [list(row) for row in a]
    for k in range(n):
        pivot = a[k][k]
        row = [(1.0 if j == k else a[k][j]) / pivot for j in range(n)]
        col = [0.0 if i == k else a[i][k] for i in range(n)]
        a = [[(0.0 if j == k else a[i][j]) - col[i] * row[j] for j in range(n)] for i in range(n)]
        a[k] = row
    return a


def smallest_eigvec_psd_lanes(g: Lanes, squarings: int, shift: float) -> Lanes:
    """Unit eigenvector of the smallest eigenvalue of a symmetric PSD matrix of lanes
    (:func:`jvs.geometry.linalg.smallest_eigvec_psd`: shifted Gauss–Jordan inverse, ``squarings``
    squarings, the largest column; sign arbitrary as there)."""
    n = len(g)
    s = shift * _trace(g)
    b = spd_inverse_lanes([[g[i][j] + s if i == j else g[i][j] for j in range(n)] for i in range(n)])
    b = _squarings([[0.5 * (b[i][j] + b[j][i]) for j in range(n)] for i in range(n)], squarings)
    return normalize(_mv(b, _column_of_largest_norm(b)))


def gram_lanes(rows: Lanes) -> Lanes:
    """``rowsᵀ rows`` of an (N, n) matrix of lanes (:func:`jvs.geometry.linalg.gram`), mirrored."""
    n = len(rows[0])
    up = {(i, j): _sum([r[i] * r[j] for r in rows]) for i in range(n) for j in range(i, n)}
    return [[up[min(i, j), max(i, j)] for j in range(n)] for i in range(n)]


# --------------------------------------------------------------------------- kernels


def next_pow2(n: int) -> int:
    """The least power of two ≥ ``n`` (1 for n ≤ 1): Triton's block sizes."""
    return 1 << max(0, (n - 1).bit_length())


def batched(fn: Callable[[list], list], x: jax.Array, n_out: int, interpret: bool | None = None) -> jax.Array:
    """``fn`` over every example of ``x`` in one Pallas kernel, one example per lane.

    The batch is laid out batch-minor, ``(m, B)`` padded to powers of two (Triton's block shapes),
    so a program of :data:`BLOCK` examples reads each of its ``m`` inputs as one contiguous lane
    and writes each output once.

    Args:
      fn: list of ``m`` lanes → list of ``n_out`` lanes (the flattened single-example algorithm).
      x: (B, m) inputs, one example per row.
      n_out: outputs per example.
      interpret: run the kernel through Pallas' interpreter (any backend: tests); None (default):
        where the default backend is not a GPU.

    Returns:
      (B, n_out) outputs.
    """
    from jax.experimental import pallas as pl  # noqa: PLC0415 (Pallas only where a kernel runs)

    if interpret is None:
        interpret = INTERPRET or jax.default_backend() != "gpu"
    b, m = x.shape
    bp, mp, pp = -(-b // BLOCK) * BLOCK, next_pow2(m), next_pow2(n_out)
    xt = jnp.pad(x.T, ((0, mp - m), (0, bp - b)))

    def kernel(x_ref, o_ref):
        outs = fn([x_ref[i, :] for i in range(m)])
        for j in range(pp):
            val = outs[j] if j < n_out else jnp.zeros((BLOCK,), x.dtype)
            o_ref[j, :] = jnp.broadcast_to(jnp.asarray(val, x.dtype), (BLOCK,))

    params = {}
    if not interpret:
        from jax.experimental.pallas import triton as plgpu  # noqa: PLC0415

        params["compiler_params"] = plgpu.CompilerParams(num_warps=BLOCK // 32, num_stages=1)
    out = pl.pallas_call(
        kernel,
        out_shape=jax.ShapeDtypeStruct((pp, bp), x.dtype),
        grid=(bp // BLOCK,),
        in_specs=[pl.BlockSpec((mp, BLOCK), lambda i: (0, i))],
        out_specs=pl.BlockSpec((pp, BLOCK), lambda i: (0, i)),
        interpret=interpret,
        **params,
    )(xt)
    return out[:n_out, :b].T


def vmap_kernel(reference: Callable, lanes_fn: Callable[[list], list], in_shape: Sequence[int], n_out: int):
    """A single-example function that is ``reference`` and whose ``jax.vmap`` runs ``lanes_fn``
    as a kernel (:func:`batched`); the caller decides where (:func:`kernels_on`).

    Derivatives are the reference's (a ``jax.custom_jvp`` whose rule differentiates
    ``reference``; the kernel has no derivative of its own). Whether the kernel runs is decided
    when the function is traced.

    Args:
      reference: ``x (in_shape) → (n_out,)``, the single-example meaning.
      lanes_fn: list of ``prod(in_shape)`` lanes (row-major) → list of ``n_out`` lanes.
      in_shape: the single example's input shape.
      n_out: the output's length.
    """
    m = 1
    for s in in_shape:
        m *= s
    return vmap_batched(reference, lambda x: batched(lanes_fn, x.reshape(x.shape[0], m), n_out), in_shape, n_out)


def vmap_batched(reference: Callable, batch_fn: Callable[[jax.Array], jax.Array], in_shape: Sequence[int], n_out: int):
    """A single-example function that is ``reference`` and whose ``jax.vmap`` calls ``batch_fn``
    on the whole batch (a kernel: :func:`vmap_kernel`, :mod:`jvs.geometry.tiles`); derivatives
    are the reference's.

    Args:
      reference: ``x (in_shape) → (n_out,)``, the single-example meaning.
      batch_fn: ``(B, *in_shape) → (B, n_out)``, the same for a batch.
      in_shape: the single example's input shape; n_out: the output's length.
    """

    @jax.custom_batching.custom_vmap
    def on_batch(x):
        return reference(x)

    @on_batch.def_vmap
    def _rule(axis_size, in_batched, x):
        if not in_batched[0]:
            return reference(x), False
        return batch_fn(x).reshape((axis_size, n_out)), True

    @jax.custom_jvp
    def fn(x):
        return on_batch(x)

    fn.defjvp(lambda primals, tangents: jax.jvp(reference, primals, tangents))

    @functools.wraps(reference)
    def dispatch(x):
        if tuple(x.shape) != tuple(in_shape):
            raise ValueError(f"this kernel takes inputs of shape {tuple(in_shape)}, got {tuple(x.shape)}")
        return fn(x)

    return dispatch


def unflatten(flat: list, shape: tuple[int, int]) -> Lanes:
    """A row-major flat list of lanes as an (n, k) matrix of lanes."""
    n, k = shape
    return [flat[i * k : (i + 1) * k] for i in range(n)]


def _gram_eigvec_reference(design: jax.Array) -> jax.Array:
    return linalg.smallest_eigvec_psd(linalg.gram(design))


def _psd_shift(dtype_name: str) -> float:
    return 3e-7 if dtype_name == "float32" else 1e-12  # linalg.smallest_eigvec_psd's default


@functools.cache
def _gram_eigvec_kernel(shape: tuple[int, int], dtype_name: str):
    def lanes_fn(flat):
        return smallest_eigvec_psd_lanes(gram_lanes(unflatten(flat, shape)), 5, _psd_shift(dtype_name))

    return vmap_kernel(_gram_eigvec_reference, lanes_fn, shape, shape[1])


@functools.cache
def _gram_eigvec_tile_kernel(shape: tuple[int, int], dtype_name: str):
    from jvs.geometry import tiles  # noqa: PLC0415 (tiles builds on this module)

    def batch_fn(d):
        return tiles.gram_smallest_eigvec(d, 5, _psd_shift(dtype_name), interpret=INTERPRET)

    return vmap_batched(_gram_eigvec_reference, batch_fn, shape, shape[1])


def gram_smallest_eigvec(design: jax.Array) -> jax.Array:
    """Unit eigenvector of the smallest eigenvalue of a design matrix's Gram ``DᵀD``:
    ``linalg.smallest_eigvec_psd(linalg.gram(design))`` (the DLT null vector of H∞, eq 6), whose
    ``jax.vmap`` runs :func:`gram_lanes` and :func:`smallest_eigvec_psd_lanes` in one kernel
    where :func:`kernels_on` (``"gram_eigvec"``). The Gram is formed as multiply-and-sum either
    way (full precision, no TF32). ``gram_eigvec_tile`` runs it as a tile of examples per
    program instead (:func:`jvs.geometry.tiles.gram_smallest_eigvec`).

    Args:
      design: (N, n) design matrix.

    Returns:
      (n,) unit vector (sign arbitrary).
    """
    if kernels_on("gram_eigvec_tile"):
        return _gram_eigvec_tile_kernel(tuple(design.shape), jnp.dtype(design.dtype).name)(design)
    if not kernels_on("gram_eigvec"):
        return _gram_eigvec_reference(design)
    return _gram_eigvec_kernel(tuple(design.shape), jnp.dtype(design.dtype).name)(design)
