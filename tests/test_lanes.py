"""jvs.geometry.lanes: the lane-by-lane algorithms against their references in jvs.geometry.linalg
and jvs.vision.nullspace, and a kernel behind a single-example function (Pallas' interpreter on
the CPU): its vmap, its value on one example and its derivative are the reference's."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jvs.geometry import lanes, linalg
from jvs.vision import nullspace

EPS32 = float(jnp.finfo(jnp.float32).eps)


def _as_lanes(x):
    """(B, n, k) → an (n, k) matrix of (B,) lanes."""
    return [[x[:, i, j] for j in range(x.shape[2])] for i in range(x.shape[1])]


def _stack(v):
    return np.stack([np.asarray(jnp.broadcast_to(x, (x.shape[0],) if jnp.ndim(x) else (1,))) for x in v], axis=1)


def _sign_free(a, b):
    return np.abs(1.0 - np.abs(np.sum(a * b, axis=1)))


def test_null_vector_lanes_match_reference():
    rng = np.random.default_rng(0)
    d = rng.normal(size=(64, 24, 9))
    d[:8, :, 8] = d[:8, :, 0]  # rank 8: an exact null vector
    d[8] = 0.0  # zero matrix: the first basis vector
    d = jnp.asarray(d, jnp.float32)
    ref = np.asarray(jax.vmap(nullspace.smallest_right_singular_vector)(d))
    out = _stack(lanes.smallest_right_singular_vector_lanes(_as_lanes(d), nullspace.INVERSE_SQUARINGS, EPS32))
    assert np.all(np.isfinite(out))
    assert _sign_free(out, ref).max() < 1e-5
    # the same sign convention where the largest entry is unique (not the rank-8 rows' ±1/√2 pair)
    np.testing.assert_allclose(out[9:], ref[9:], atol=2e-5)
    np.testing.assert_array_equal(out[8], np.eye(9)[0])


def test_gram_eigvec_lanes_match_reference():
    rng = np.random.default_rng(1)
    d = jnp.asarray(rng.normal(size=(64, 18, 9)), jnp.float32)
    ref = np.asarray(jax.vmap(lambda x: linalg.smallest_eigvec_psd(linalg.gram(x)))(d))
    out = _stack(lanes.smallest_eigvec_psd_lanes(lanes.gram_lanes(_as_lanes(d)), 5, 3e-7))
    assert _sign_free(out, ref).max() < 1e-5


def test_spd_inverse_lanes():
    rng = np.random.default_rng(2)
    a = rng.normal(size=(16, 5, 5))
    a = jnp.asarray(a @ np.swapaxes(a, 1, 2) + 5 * np.eye(5))
    inv = np.stack([_stack(row) for row in lanes.spd_inverse_lanes(_as_lanes(a))], axis=1)
    np.testing.assert_allclose(inv, np.linalg.inv(np.asarray(a)), rtol=1e-10, atol=1e-12)


def test_kernels_on_names_and_default(monkeypatch):
    with pytest.raises(ValueError, match="kernel name"):
        lanes.kernels_on("svd")
    monkeypatch.setattr(lanes, "KERNELS", True)
    assert not lanes.kernels_on("null_vector")  # no GPU and no interpreter: the reference
    monkeypatch.setattr(lanes, "INTERPRET", True)
    assert lanes.kernels_on("null_vector")
    monkeypatch.setattr(lanes, "KERNELS", frozenset({"gram_eigvec"}))
    assert lanes.kernels_on("gram_eigvec") and not lanes.kernels_on("null_vector")


def test_kernel_behind_single_example_function(monkeypatch):
    """``jax.vmap`` runs the kernel (Pallas' interpreter), equal to the reference to rounding; one
    example and the derivative are the reference's own."""
    monkeypatch.setattr(lanes, "KERNELS", frozenset({"gram_eigvec"}))
    monkeypatch.setattr(lanes, "INTERPRET", True)
    lanes._gram_eigvec_kernel.cache_clear()
    rng = np.random.default_rng(3)
    d = jnp.asarray(rng.normal(size=(200, 4, 3)), jnp.float32)  # 200: not a multiple of the block
    ref_fn = jax.vmap(lambda x: linalg.smallest_eigvec_psd(linalg.gram(x)))
    jaxpr = str(jax.make_jaxpr(jax.vmap(lanes.gram_smallest_eigvec))(d))
    assert "pallas_call" in jaxpr
    out = np.asarray(jax.jit(jax.vmap(lanes.gram_smallest_eigvec))(d))
    assert np.all(np.isfinite(out))
    assert _sign_free(out, np.asarray(ref_fn(d))).max() < 1e-5
    one = lanes.gram_smallest_eigvec(d[0])
    np.testing.assert_array_equal(one, linalg.smallest_eigvec_psd(linalg.gram(d[0])))

    def loss(fn):
        return lambda x: jnp.sum(fn(x) ** 2 * jnp.arange(1.0, 4.0, dtype=jnp.float32))

    g = jax.grad(loss(lanes.gram_smallest_eigvec))(d[1])
    g_ref = jax.grad(loss(lambda x: linalg.smallest_eigvec_psd(linalg.gram(x))))(d[1])
    np.testing.assert_allclose(g, g_ref, rtol=1e-6, atol=1e-7)
    lanes._gram_eigvec_kernel.cache_clear()


def test_tile_kernel_is_the_null_vector_step_for_step():
    # the tile kernel (Pallas' interpreter) on designs of the eight-point F's shape and others:
    # rank 8 (an exact null vector), zero (the first basis vector), near rank 8, plain noise
    from jvs.geometry import tiles

    rng = np.random.default_rng(4)
    d = rng.normal(size=(40, 24, 9))
    d[:8, :, 8] = d[:8, :, 0]
    d[8] = 0.0
    d[9:20] = rng.normal(size=(11, 24, 8)) @ rng.normal(size=(11, 8, 9)) + 1e-3 * rng.normal(size=(11, 24, 9))
    for dtype, tol in ((jnp.float32, 1e-5), (jnp.float64, 1e-12)):
        x = jnp.asarray(d, dtype)
        ref = np.asarray(jax.vmap(nullspace.smallest_right_singular_vector)(x))
        out = np.asarray(tiles.smallest_right_singular_vector(x, nullspace.INVERSE_SQUARINGS, interpret=True))
        assert out.shape == (40, 9) and np.all(np.isfinite(out))
        assert _sign_free(out, ref).max() < tol, dtype
        np.testing.assert_allclose(out[9:], ref[9:], atol=20 * np.sqrt(tol))  # the same sign
        np.testing.assert_allclose(out[8], np.eye(9)[0], rtol=0, atol=2 * float(jnp.finfo(dtype).eps))  # D = 0
    # another shape: 12 × 5 (padded to a 16 × 8 tile)
    x = jnp.asarray(rng.normal(size=(20, 12, 5)))
    ref = np.asarray(jax.vmap(nullspace.smallest_right_singular_vector)(x))
    assert _sign_free(np.asarray(tiles.smallest_right_singular_vector(x, 8, interpret=True)), ref).max() < 1e-12


def test_tile_kernel_behind_the_null_vector(monkeypatch):
    """``jax.vmap(nullspace.smallest_right_singular_vector)`` runs the tile kernel where it is
    named; one example and the derivative stay the reference's."""
    monkeypatch.setattr(lanes, "KERNELS", frozenset({"null_vector_tile"}))
    monkeypatch.setattr(lanes, "INTERPRET", True)
    nullspace._tile_kernel.cache_clear()
    d = jnp.asarray(np.random.default_rng(5).normal(size=(24, 24, 9)), jnp.float32)
    fn = jax.vmap(nullspace.smallest_right_singular_vector)
    assert "pallas_call" in str(jax.make_jaxpr(fn)(d))
    ref = np.asarray(jax.vmap(nullspace._reference)(d))
    assert _sign_free(np.asarray(jax.jit(fn)(d)), ref).max() < 1e-5
    np.testing.assert_array_equal(nullspace.smallest_right_singular_vector(d[0]), nullspace._reference(d[0]))

    def loss(f):
        return lambda x: jnp.sum(f(x) * jnp.arange(1.0, 10.0, dtype=jnp.float32))

    g = jax.grad(loss(nullspace.smallest_right_singular_vector))(d[1])
    np.testing.assert_allclose(g, jax.grad(loss(nullspace._reference))(d[1]), rtol=1e-6, atol=1e-7)
    nullspace._tile_kernel.cache_clear()


def test_tile_kernel_is_the_gram_eigenvector(monkeypatch):
    """The H∞ DLT's Gram eigenvector as a tile kernel (Pallas' interpreter): the reference's value,
    sign included, in float32 and float64, on designs of the loop's shape (4 vanishing points: 12
    × 9) with near-rank-8 ones, and behind ``jax.vmap(lanes.gram_smallest_eigvec)`` where named."""
    from jvs.geometry import tiles

    rng = np.random.default_rng(6)
    d = rng.normal(size=(37, 12, 9))
    d[:6] = rng.normal(size=(6, 12, 8)) @ rng.normal(size=(6, 8, 9)) + 1e-4 * rng.normal(size=(6, 12, 9))
    for dtype, shift, tol in ((jnp.float32, 3e-7, 2e-6), (jnp.float64, 1e-12, 1e-13)):
        x = jnp.asarray(d, dtype)
        ref = np.asarray(jax.vmap(lambda m, s=shift: linalg.smallest_eigvec_psd(linalg.gram(m), 5, s))(x))
        out = np.asarray(tiles.gram_smallest_eigvec(x, 5, shift, interpret=True))
        assert out.shape == (37, 9)
        np.testing.assert_allclose(out, ref, rtol=0, atol=tol)
    monkeypatch.setattr(lanes, "KERNELS", frozenset({"gram_eigvec_tile"}))
    monkeypatch.setattr(lanes, "INTERPRET", True)
    lanes._gram_eigvec_tile_kernel.cache_clear()
    x = jnp.asarray(d[:, :5, :3], jnp.float32)  # another shape: 5 × 3 (an 8 × 4 tile)
    fn = jax.vmap(lanes.gram_smallest_eigvec)
    assert "pallas_call" in str(jax.make_jaxpr(fn)(x))
    ref = np.asarray(jax.vmap(lambda m: linalg.smallest_eigvec_psd(linalg.gram(m)))(x))
    np.testing.assert_allclose(np.asarray(jax.jit(fn)(x)), ref, rtol=0, atol=2e-6)
    lanes._gram_eigvec_tile_kernel.cache_clear()


def test_the_loop_with_both_tile_kernels_is_the_xla_loop(monkeypatch):
    """The kinematic closed loop with the eight-point F's and H∞'s tile kernels on (Pallas'
    interpreter) ends where the XLA loop ends: final translation errors equal to float32
    rounding through the loop. The kernel run has 7 trials and the reference the same trials and
    two more, so neither reads the other's traced program."""
    from jvs import loop
    from jvs.app import config as cfgmod
    from jvs.app import factory, paper

    # the loop of BENCHMARKS.md's kinematic row (every trial steps to the horizon), 5 steps
    loop_section = dict(stop=dict(kind="never"), horizon=dict(max_steps=5), rollout=dict(kind="early_exit"))
    setup = factory.build(cfgmod.from_dict(dict(plant=dict(kind="kinematic"), loop=loop_section)), jnp.float32)
    plant, scene, cfg = setup.plant, setup.scene, setup.loop
    trials = paper.trials_for(paper.SETS[0], 9, 0, setup.gains, 0.1, dtype=jnp.float32)
    first7 = jax.tree.map(lambda x: x[:7], trials)
    run = lambda tr: loop.run_batch(plant, scene, tr, cfg).trans_err_mm  # noqa: E731
    monkeypatch.setattr(lanes, "KERNELS", frozenset({"null_vector_tile", "gram_eigvec_tile"}))
    monkeypatch.setattr(lanes, "INTERPRET", True)
    assert str(jax.make_jaxpr(run)(first7)).count("pallas_call") == 2
    out = np.asarray(jax.jit(run)(first7))
    monkeypatch.setattr(lanes, "KERNELS", frozenset())
    ref = np.asarray(jax.jit(run)(trials))[:7]
    assert np.all(np.isfinite(out)) and np.median(ref) > 1.0
    np.testing.assert_allclose(out, ref, rtol=0, atol=2e-3)
