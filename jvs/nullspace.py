"""Null vectors of small design matrices without squaring their condition number.

The eight-point F (and the H∞ DLT) need the right singular vector of the smallest singular value
of an N × 9 design matrix D. Taking it from the Gram DᵀD (``jvs.linalg.smallest_eigvec_psd``)
squares D's condition number: with ``κ₈ = σ₁/σ₈`` the computed null vector is off by about
``ε κ₈²`` instead of the ``ε κ₈`` of a backward-stable SVD, which loses F entirely at small
baselines and in float32. Here the null vector comes from D itself:

1. a Householder QR of D, ``D = Q R`` (unrolled over the k columns; N static), which is
   backward stable and leaves the k × k triangle R with D's singular values and right singular
   vectors;
2. the smallest right singular vector of R, by one of
   * (default, ``method="inverse"``) inverse iteration through R's own inverse: ``X = R⁻¹`` by
     back substitution (pivots below ``ε‖R‖`` replaced by ``±ε‖R‖``), ``B = X Xᵀ``, repeated
     squaring ``B ← B²/tr B²``. DᵀD is never formed; each column of X has its rounding error
     amplified along the wanted vector only (the classical inverse-iteration argument), so the
     error is ``O(ε κ₈)``; convergence ``(σ₉/σ₈)^(2^(k+1))`` for k squarings;
   * (``method="jacobi"``) a one-sided (Hestenes) Jacobi SVD of R: plane rotations
     ``R ← R G``, ``V ← V G`` that orthogonalise the columns of R pairwise, in a round-robin
     (parallel) ordering, for a fixed number of sweeps; at the end ``R V = U Σ``. Each rotation
     reads ``α = ‖r_p‖², β = ‖r_q‖², γ = r_p·r_q`` of the current columns only, and one-sided
     Jacobi is backward stable (Demmel & Veselić 1992): error ``O(ε κ₈)``, no gap needed, about
     2× the inverse route's time.

   Measured against LAPACK in docs/f_conditioning.md (both reach its accuracy; the Gram route
   is ``κ₈`` times worse).

Everything is plain unrolled ``jnp`` arithmetic on a single example (no LAPACK / cuSOLVER call,
no ``jnp.linalg``): batch with ``jax.vmap``. Products are written as multiply-and-sum so that a
GPU's TF32 default matmul precision cannot touch them. Divisions and square roots at singular
points are guarded with the double-``where`` trick, so zero or rank-deficient input gives a unit
vector and finite reverse-mode gradients.

:mod:`jvs.fundamental` builds the eight-point F and its Sampson refinement on it.

References: G. H. Golub, C. F. Van Loan, *Matrix Computations* §5.1 (Householder), §8.6.3
(one-sided Jacobi); J. Demmel, K. Veselić, "Jacobi's method is more accurate than QR", SIAM J.
Matrix Anal. Appl. 13 (1992); R. Hartley, A. Zisserman, *Multiple View Geometry* §11.4
(Sampson), §A6 (LM).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
from jax import lax

from jvs.linalg import canonical_sign, mm, normalize, safe_div, safe_norm

# Sweeps of the one-sided Jacobi SVD. Cyclic Jacobi is slow until the columns are nearly
# orthogonal and quadratic after; measured on R of random 12/24/50 × 9 matrices with random
# singular vectors (κ₈ = 1e2 … 1e10, 50 each, against numpy's SVD): the null vector reaches the
# rounding level after 6 round-robin sweeps in float32 and at κ ≤ 1e2 in float64, after 7 at
# κ ≤ 1e4, and needs 8 at κ = 1e6 … 1e10 (7 sweeps: 5e-6 … 0.76 off there). Column pivoting in
# the QR did not reduce this. 8 sweeps: the fewest that are right everywhere measured.
JACOBI_SWEEPS = 8

# Squarings of the inverse-iteration route: 2^k inverse-iteration steps, so the error left by
# the iteration is (σ_k/σ_{k−1})^(2^(k+1)). jvs.linalg.smallest_eigvec_psd uses k = 5 (64th
# power); that left 6e-5 on Gaussian 50 × 9 matrices (σ₉/σ₈ ≈ 0.93) and noisy small-baseline
# eight-point designs have σ₉/σ₈ that close to 1 too. k = 8 (512th power: 0.93⁵¹² ≈ 1e-16,
# 0.97⁵¹² ≈ 2e-7) costs three 9 × 9 products more. The Jacobi route needs no gap.
INVERSE_SQUARINGS = 8


# --------------------------------------------------------------------------- Householder QR


def householder_r(d: jax.Array) -> jax.Array:
    """The triangular factor R of a Householder QR, ``D = Q R`` (Q is not formed).

    For column j the reflector ``I − 2 v vᵀ/‖v‖²`` with ``v = x − α e_j``, ``x = D[j:, j]``,
    ``α = −sign(x_j)‖x‖`` zeroes ``x`` below the diagonal (the sign avoids cancellation in
    ``v_j = x_j + sign(x_j)‖x‖``, and ``‖v‖² = 2‖x‖(‖x‖ + |x_j|)``). A zero column is skipped
    (the reflector becomes the identity), so rank-deficient and zero D are fine. The products are
    multiply-and-sum (no TF32 on a GPU).

    Args:
      d: (N, k) matrix; N static. N < k is padded with zero rows (the extra singular values are 0).

    Returns:
      (k, k) upper-triangular R (entries below the diagonal set to 0) with ``RᵀR = DᵀD``: R has
      D's singular values and right singular vectors.
    """
    n, k = d.shape
    if n < k:
        d = jnp.concatenate([d, jnp.zeros((k - n, k), d.dtype)], axis=0)
        n = k
    rows = jnp.arange(n)
    a = d
    for j in range(min(k, n - 1)):
        x = jnp.where(rows >= j, a[:, j], 0.0)
        norm_x = safe_norm(x)
        x_j = a[j, j]
        sign = jnp.where(x_j >= 0, 1.0, -1.0).astype(d.dtype)
        v = x.at[j].add(sign * norm_x)
        v_sq = 2.0 * norm_x * (norm_x + jnp.abs(x_j))
        beta = safe_div(jnp.asarray(2.0, d.dtype), v_sq)
        a = a - beta * v[:, None] * jnp.sum(v[:, None] * a, axis=0)[None, :]
    return jnp.triu(a[:k])


# --------------------------------------------------------------------------- one-sided Jacobi


def _round_robin(m: int) -> list[tuple[tuple[int, ...], tuple[int, ...]]]:
    """Round-robin ("circle") ordering of the pairs of ``m`` (even) indices: m − 1 rounds of
    m/2 disjoint pairs, every pair exactly once per sweep. Returns per round (ps, qs), p < q."""
    players = list(range(m))
    rounds = []
    for _ in range(m - 1):
        pairs = [tuple(sorted((players[i], players[m - 1 - i]))) for i in range(m // 2)]
        rounds.append((tuple(p for p, _ in pairs), tuple(q for _, q in pairs)))
        players = [players[0], players[-1], *players[1:-1]]
    return rounds


def _jacobi_rotation(alpha: jax.Array, beta: jax.Array, gamma: jax.Array) -> tuple[jax.Array, jax.Array]:
    """Cosine and sine of the plane rotation that makes two columns orthogonal.

    With ``α = ‖a_p‖², β = ‖a_q‖², γ = a_p·a_q``, the columns ``c a_p − s a_q`` and
    ``s a_p + c a_q`` are orthogonal iff ``t = s/c`` solves ``γ t² + (β − α) t − γ = 0``; the
    root of smaller magnitude (|t| ≤ 1, Rutishauser) is ``t = 2γ / (d + sgn(d)√(d² + 4γ²))``,
    ``d = β − α``, ``sgn(0) = 1``. Both d and 2γ are first divided by ``m = max(|d|, 2|γ|)`` so
    that the squares can neither overflow nor underflow in float32 and the denominator is ≥ 1 in
    magnitude; ``m = 0`` (two zero or two equal orthogonal columns) gives the identity.
    """
    d = beta - alpha
    g2 = 2.0 * gamma
    m = jnp.maximum(jnp.abs(d), jnp.abs(g2))
    ok = m > 0
    m_safe = jnp.where(ok, m, 1.0)
    dn, gn = d / m_safe, g2 / m_safe
    sgn = jnp.where(dn >= 0, 1.0, -1.0).astype(d.dtype)
    t = gn / (dn + sgn * jnp.sqrt(dn * dn + gn * gn + jnp.where(ok, 0.0, 1.0)))
    t = jnp.where(ok, t, 0.0)
    c = 1.0 / jnp.sqrt(1.0 + t * t)
    return c, c * t


def jacobi_svd(a: jax.Array, sweeps: int = JACOBI_SWEEPS) -> tuple[jax.Array, jax.Array]:
    """One-sided (Hestenes) Jacobi SVD of a small square matrix: ``a V = U Σ``.

    Round-robin ordering: each sweep is k − 1 rounds (k padded to even with a zero column, which
    no rotation touches) of k/2 disjoint rotations applied at once; ``sweeps`` sweeps run inside
    a ``lax.fori_loop`` (fixed trip count: jittable and reverse-differentiable).

    Args:
      a: (n, k) matrix (typically the k × k triangle of :func:`householder_r`).
      sweeps: number of sweeps (see ``JACOBI_SWEEPS`` for why 8).

    Returns:
      ``(sigma, v)``: (k,) singular values in descending order and (k, k) the right singular
      vectors as the columns of ``v`` (orthogonal; signs arbitrary).
    """
    n, k = a.shape
    m = k + (k % 2)
    cols = a.T  # (k, n): row i is column i of a
    vt = jnp.eye(k, dtype=a.dtype)  # row i is column i of V
    if m > k:
        cols = jnp.concatenate([cols, jnp.zeros((1, n), a.dtype)], axis=0)
        vt = jnp.concatenate([vt, jnp.zeros((1, k), a.dtype)], axis=0)
    rounds = _round_robin(m)

    def sweep(_, state):
        cols, vt = state
        for ps, qs in rounds:
            ps_a, qs_a = jnp.asarray(ps), jnp.asarray(qs)
            ap, aq = cols[ps_a], cols[qs_a]
            c, s = _jacobi_rotation(jnp.sum(ap * ap, 1), jnp.sum(aq * aq, 1), jnp.sum(ap * aq, 1))
            c, s = c[:, None], s[:, None]
            vp, vq = vt[ps_a], vt[qs_a]
            # The pairs of a round are a perfect matching: write both halves back by one gather.
            order = jnp.asarray(_inverse_permutation(ps + qs))
            cols = jnp.concatenate([c * ap - s * aq, s * ap + c * aq], axis=0)[order]
            vt = jnp.concatenate([c * vp - s * vq, s * vp + c * vq], axis=0)[order]
        return cols, vt

    cols, vt = lax.fori_loop(0, sweeps, sweep, (cols, vt))
    sigma = safe_norm(cols[:k], axis=1)
    order = jnp.argsort(-sigma)
    return sigma[order], vt[:k][order].T


def _inverse_permutation(perm: tuple[int, ...]) -> list[int]:
    inv = [0] * len(perm)
    for i, p in enumerate(perm):
        inv[p] = i
    return inv


def smallest_right_singular_vector(
    d: jax.Array,
    method: str = "inverse",
    squarings: int = INVERSE_SQUARINGS,
    sweeps: int = JACOBI_SWEEPS,
) -> jax.Array:
    """Unit right singular vector of the smallest singular value of D: ``argmin_{‖x‖=1} ‖D x‖``.

    D is scaled by ``1/‖D‖_F`` (the singular vectors do not change; float32 squares stay in
    range), reduced to its k × k triangle by a Householder QR (:func:`householder_r`), and then

    * ``method="inverse"`` (default): inverse iteration through R's own inverse
      (:func:`_inverse_iteration_r`, ``squarings`` squarings);
    * ``method="jacobi"``: the one-sided Jacobi SVD of R (:func:`jacobi_svd`, ``sweeps`` sweeps).

    Neither forms DᵀD: both have the error ``O(ε σ₁/σ_{k−1})`` of LAPACK's SVD, not the
    ``O(ε (σ₁/σ_{k−1})²)`` of a Gram eigenvector (docs/f_conditioning.md); on the 2-core CPU
    (float32, batch 4096) "inverse" took 2.0× the Gram route's time for the null vector alone
    (1.2× for the whole eight-point F), "jacobi" 3.8×.

    Differentiable (reverse mode through reflectors, back substitution and squarings/rotations);
    the derivative of a singular vector is finite where ``σ_k`` is simple, as it must be.

    Args:
      d: (N, k) matrix, N static (8–50 rows in the eight-point and H∞ DLT uses; N < k is
        padded with zero rows).
      method: "inverse" or "jacobi" (static).
      squarings: squarings of the inverse route (``2^squarings`` inverse-iteration steps).
      sweeps: sweeps of the Jacobi route.

    Returns:
      (k,) unit vector, sign fixed so that its largest-magnitude entry is positive. Zero or
      rank-deficient D gives a unit vector (for D = 0: the first basis vector).
    """
    scale = safe_norm(d.reshape(-1))
    d = safe_div(d, scale)
    r = householder_r(d)
    if method == "jacobi":
        v = jacobi_svd(r, sweeps)[1][:, -1]
    elif method == "inverse":
        v = _inverse_iteration_r(r, squarings)
    else:
        raise ValueError(f"method must be 'inverse' or 'jacobi', got {method!r}")
    return canonical_sign(v)


def _triangular_inverse(r: jax.Array) -> jax.Array:
    """Inverse of an upper-triangular (k, k) R by unrolled back substitution (all columns at
    once). Pivots below ``ε‖R‖_F`` in magnitude are replaced by ``±ε‖R‖_F`` (a perturbation of
    R at the rounding level: it keeps a singular R invertible without moving its null vector)."""
    k = r.shape[0]
    eps = jnp.finfo(r.dtype).eps
    norm = safe_norm(r.reshape(-1))
    tiny = eps * jnp.where(norm > 0, norm, 1.0)
    diag = jnp.diagonal(r)
    diag = jnp.where(jnp.abs(diag) >= tiny, diag, jnp.where(diag >= 0, tiny, -tiny))
    eye = jnp.eye(k, dtype=r.dtype)
    rows = [None] * k
    for i in reversed(range(k)):
        acc = eye[i]
        for l in range(i + 1, k):
            acc = acc - r[i, l] * rows[l]
        rows[i] = acc / diag[i]
    return jnp.stack(rows)


def _inverse_iteration_r(r: jax.Array, squarings: int) -> jax.Array:
    """Smallest right singular vector of R by inverse iteration through R's own inverse.

    ``X = R⁻¹`` (back substitution), ``B = X Xᵀ = (RᵀR)⁻¹`` built from X, then ``B ← B²/tr B²``
    ``squarings`` times (``2^squarings`` inverse-iteration steps, convergence
    ``(σ_k/σ_{k−1})^(2^(squarings+1))``), B's largest column, and one more step
    ``x ← R⁻¹R⁻ᵀx`` by triangular solves. Unlike the Gram route, RᵀR is never formed: each
    column of the computed X has a direction error of ``O(ε σ₁/σ_{k−1})`` away from the wanted
    vector (the classical inverse-iteration argument: the solve's error is amplified along the
    wanted direction), so κ is not squared.
    """
    x = _triangular_inverse(r)
    x = safe_div(x, safe_norm(x.reshape(-1)))
    b = mm(x, x.T)
    for _ in range(squarings):
        b = safe_div(b, jnp.trace(b))
        b = mm(b, b)
    col = b[:, jnp.argmax(jnp.sum(b * b, axis=0))]
    v = normalize(jnp.sum(b * col[None, :], axis=1))
    v = normalize(jnp.sum(x * jnp.sum(x * v[:, None], axis=0)[None, :], axis=1))
    return v


def singular_values(d: jax.Array, sweeps: int = JACOBI_SWEEPS) -> jax.Array:
    """(k,) singular values of an (N, k) D in descending order (QR + one-sided Jacobi).

    Not rescaled: in float32 keep ‖D‖ within about 1e±18 (the Jacobi rotation squares column
    norms)."""
    return jacobi_svd(householder_r(d), sweeps)[0]
