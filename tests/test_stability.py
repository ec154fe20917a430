"""jvs.stability: the Lyapunov function's evaluation near the goal and its continuous rate."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jvs import lie, loop, stability

F32 = jnp.float32


def test_lyapunov_is_accurate_near_the_goal_in_float32():
    """The trace form 2(3 − tr R) loses up to 15 % at θ ~ 1e-3 rad in float32; the Frobenius
    form that stability.lyapunov evaluates keeps ~1e-7 (issue 14's rising L)."""
    rng = np.random.default_rng(0)
    trace_err, frob_err = [], []
    for _ in range(50):
        axis = rng.normal(size=3)
        axis /= np.linalg.norm(axis)
        theta = rng.uniform(1e-3, 3e-3)
        r = lie.so3_exp(jnp.asarray(theta * axis, F32))
        truth = 8.0 * np.sin(theta / 2) ** 2  # ‖R − I‖²_F of the exact rotation
        trace_err.append(abs(float(2.0 * (3.0 - jnp.trace(r))) - truth) / truth)
        value = stability.lyapunov(lie.Pose(r, jnp.zeros(3, F32)), jnp.asarray(0.0, F32))
        frob_err.append(abs(float(value) - truth) / truth)
    assert max(trace_err) > 0.05
    assert max(frob_err) < 1e-5


def test_lyapunov_equals_eq12_away_from_the_goal():
    rot = lie.so3_exp(jnp.asarray([0.4, -0.3, 0.9]))
    trans = jnp.asarray([0.02, -0.05, 0.1])
    value = stability.lyapunov(lie.Pose(rot, trans), 3.0)
    assert float(value) == pytest.approx(2 * (3 - float(jnp.trace(rot))) + 3.0 * float(trans @ trans), rel=1e-12)


@pytest.fixture(scope="module")
def calibration():
    scene = loop.default_scene(jnp.float64)
    a_est = jnp.asarray([[420.0, 3.0, 350.0], [0.0, 560.0, 215.0], [0.0, 0.0, 1.0]])
    r_tilde = lie.so3_exp(jnp.deg2rad(30.0) * lie.normalize(jnp.asarray([0.3, 1.0, -0.2])))
    t_tilde = jnp.asarray([0.05, -0.03, 0.02])
    points = scene.goal_camera.inverse().apply(scene.target.corners)
    return scene.camera.a, a_est, r_tilde, t_tilde, points


def test_lyapunov_rate_is_the_derivative_along_the_flow(calibration):
    """L̇ of stability.lyapunov_rate against (L(x(h)) − L(x(−h)))/2h with the camera moved by the
    camera twist (eq 11) for ±h: an independent check of the kinematics and of eq 12's rate."""
    a, a_est, r_tilde, t_tilde, points = calibration
    at = jnp.linalg.solve(a_est, a)
    rng = np.random.default_rng(3)
    for _ in range(5):
        rel = lie.Pose(lie.so3_exp(jnp.asarray(rng.normal(size=3) * 0.3)), jnp.asarray(rng.normal(size=3) * 0.03))
        rate = stability.lyapunov_rate(rel, 2.0, a, a_est, r_tilde, t_tilde, points, 1.0, 3e-4)
        # the same twist, built here from eqs 9–11 (held fixed over ±h)
        theta = lie.rotation_angle(rel.rot)
        mu = lie.normalize(lie.so3_log(rel.rot))

        def proj(p):
            q = p @ a.T
            return q[:, :2] / q[:, 2:]

        d = jnp.linalg.norm(proj(points - rel.trans) - proj(points))
        xi_r = jnp.concatenate(
            [-jnp.sin(theta) * lie.normalize(at @ mu), -3e-4 * d * lie.normalize(at @ (rel.rot.T @ rel.trans))]
        )
        xi_c = lie.adjoint(lie.Pose(r_tilde, t_tilde)) @ xi_r
        h = 1e-6
        lp = stability.lyapunov(rel.compose(lie.se3_exp(h * xi_c)), 2.0)
        lm = stability.lyapunov(rel.compose(lie.se3_exp(-h * xi_c)), 2.0)
        assert float(rate) == pytest.approx(float(lp - lm) / (2 * h), rel=1e-6, abs=1e-12)


def test_lyapunov_rate_negative_below_the_gamma_bound_near_the_goal(calibration):
    """Theorem 1 with the corrected eq 14: L̇ < 0 at states near the goal for γ = bound / 2."""
    a, a_est, r_tilde, t_tilde, points = calibration
    bound = float(stability.gamma_bound(a, a_est, r_tilde, t_tilde, points, 1.0, 3e-4))
    rng = np.random.default_rng(1)
    n = 500
    rot = jax.vmap(lie.so3_exp)(jnp.asarray(rng.normal(size=(n, 3)) * rng.uniform(1e-4, 0.5, (n, 1))))
    trans = jnp.asarray(rng.normal(size=(n, 3)) * rng.uniform(1e-5, 2e-3, (n, 1)))
    rate = jax.jit(
        jax.vmap(
            lambda r, t: stability.lyapunov_rate(
                lie.Pose(r, t), 0.5 * bound, a, a_est, r_tilde, t_tilde, points, 1.0, 3e-4
            )
        )
    )(rot, trans)
    assert float(jnp.max(rate)) < 0
