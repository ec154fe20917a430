"""Gradient search for the worst calibration error."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jvs import loop, stability, worst_case
from jvs.plants.kinematic import KinematicPlant


@pytest.fixture(scope="module")
def setup():
    dtype = jnp.float64 if jax.config.jax_enable_x64 else jnp.float32
    scene = loop.default_scene(dtype)
    base = loop.make_trial(scene.camera.a, start_rotvec=(0.1, -0.1, 0.05), start_trans=(0.02, -0.01, 0.03), dtype=dtype)
    cfg = loop.LoopConfig(estimator="oracle", max_steps=15, stop_d_px=0.0, stop_theta_deg=0.0)
    return scene, base, cfg


def test_calibration_of_zero_is_exact(setup):
    scene, _, _ = setup
    cal = worst_case.calibration_of(jnp.zeros(len(worst_case.PARAMS), scene.camera.a.dtype), scene.camera.a)
    np.testing.assert_allclose(cal.a_est, scene.camera.a)
    np.testing.assert_allclose(cal.r_tilde, np.eye(3), atol=1e-12)
    z = jnp.asarray([np.log(2.0), 0, 3.0, 10.0, -5.0, 0, 0, 0, 0.01, 0], scene.camera.a.dtype)
    cal = worst_case.calibration_of(z, scene.camera.a)
    assert float(cal.a_est[0, 0]) == pytest.approx(2 * float(scene.camera.a[0, 0]), rel=1e-6)
    assert float(cal.a_est[0, 1]) == pytest.approx(3.0)
    assert float(cal.a_est[1, 2]) == pytest.approx(float(scene.camera.a[1, 2]) - 5.0)


def test_objective_gradient_is_finite_and_nonzero(setup):
    scene, base, cfg = setup
    z = jnp.full(len(worst_case.PARAMS), 0.05, scene.camera.a.dtype)
    g = jax.grad(lambda z: worst_case.objective(z, KinematicPlant(), scene, base, cfg)[0])(z)
    assert np.all(np.isfinite(g)) and np.abs(g).max() > 0


def test_search_increases_the_error_and_stays_in_the_pd_set(setup):
    scene, base, cfg = setup
    res = worst_case.search(KinematicPlant(), scene, base, cfg, n_starts=2, iterations=6, learning_rate=0.2)
    hist = np.asarray(res.history)
    assert hist.shape == (6, 2)
    assert np.all(np.asarray(res.value) >= hist[0] - 1e-6)  # best iterate kept
    assert np.all(np.asarray(res.value) > 1.2 * hist[0])  # the ascent found worse calibrations
    for z in np.asarray(res.z):
        cal = worst_case.calibration_of(jnp.asarray(z, scene.camera.a.dtype), scene.camera.a)
        assert float(stability.theorem1_margin(scene.camera.a, cal.a_est, cal.r_tilde)) > 0
    half = np.asarray(worst_case.Bounds().half_widths())
    assert np.all(np.abs(np.asarray(res.z)) <= half + 1e-9)


def test_bad_bounds_and_arguments(setup):
    scene, base, cfg = setup
    with pytest.raises(ValueError, match="Bounds.pp_px"):
        worst_case.Bounds(pp_px=-1.0)
    with pytest.raises(ValueError, match="n_starts"):
        worst_case.search(KinematicPlant(), scene, base, cfg, n_starts=0)
