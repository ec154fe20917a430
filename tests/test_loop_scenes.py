"""jvs.loop.scenes: the default scene's numbers and a trial from plain numbers, each argument
checked (a concrete value entry by entry, a traced one by its shape), the refusal naming it."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jvs.control import laws as control
from jvs.geometry import lie
from jvs.loop import scenes

A_EST = np.array([[430.0, 6.0, 290.0], [0.0, 560.0, 265.0], [0.0, 0.0, 1.0]])


@pytest.mark.parametrize("dtype", [jnp.float32, jnp.float64])
def test_default_scene(dtype):
    s = scenes.default_scene(dtype=dtype, distance=0.7)
    np.testing.assert_array_equal(s.camera.a, [[500.0, 0.0, 320.0], [0.0, 500.0, 240.0], [0.0, 0.0, 1.0]])
    np.testing.assert_array_equal(s.goal_camera.rot, np.eye(3))
    np.testing.assert_array_equal(s.goal_camera.trans, np.array([0.0, 0.0, -0.7], dtype))  # on the axis, looking at +z
    for leaf in jax.tree.leaves(s):
        if jnp.issubdtype(leaf.dtype, jnp.floating):
            assert leaf.dtype == dtype
    # the target's origin projects to the principal point
    p2 = s.goal_camera.rot.T @ (jnp.zeros(3, dtype) - s.goal_camera.trans)
    np.testing.assert_allclose(np.asarray(s.camera.a @ p2)[:2] / float(p2[2]), [320.0, 240.0])


@pytest.mark.parametrize("distance", [0.0, -0.5, float("inf"), float("nan"), "0.5", True, [0.5]])
def test_default_scene_refuses_a_bad_distance(distance):
    with pytest.raises(ValueError, match=r"distance must be a finite number > 0 \(m\), got "):
        scenes.default_scene(distance=distance)


def test_default_scene_under_vmap_checks_the_shape_only():
    s = jax.vmap(lambda d: scenes.default_scene(dtype=jnp.float64, distance=d))(jnp.array([0.4, 0.6]))
    np.testing.assert_array_equal(s.goal_camera.trans[:, 2], [-0.4, -0.6])
    with pytest.raises(
        ValueError, match=r"distance must be a finite number > 0 \(m\), got a traced value of shape \(2,\)"
    ):
        jax.vmap(lambda d: scenes.default_scene(distance=d))(jnp.ones((3, 2)))


def test_make_trial_values():
    t = scenes.make_trial(
        A_EST, (0.1, -0.2, 0.15), (0.03, -0.02, 0.05), (0.0, 0.0, 0.3), (0.01, 0.0, 0.02), 0.5, 7, dtype=jnp.float64
    )
    np.testing.assert_array_equal(t.calibration.a_est, A_EST)
    np.testing.assert_allclose(t.calibration.r_tilde, lie.so3_exp(jnp.array([0.0, 0.0, 0.3])))
    c, s = np.cos(0.3), np.sin(0.3)
    np.testing.assert_allclose(t.calibration.r_tilde, [[c, -s, 0], [s, c, 0], [0, 0, 1]], atol=1e-15)
    np.testing.assert_array_equal(t.calibration.t_tilde, [0.01, 0.0, 0.02])
    np.testing.assert_allclose(lie.so3_log(t.start.rot), [0.1, -0.2, 0.15], atol=1e-14)
    np.testing.assert_array_equal(t.start.trans, [0.03, -0.02, 0.05])
    assert float(t.noise_px) == 0.5 and t.noise_px.dtype == jnp.float64
    np.testing.assert_array_equal(t.key, jax.random.PRNGKey(7))
    assert isinstance(t.gains, control.Gains) and t.gains.k_omega.dtype == jnp.float64
    g = control.Gains(jnp.asarray(1.0), jnp.asarray(1e-3))
    assert scenes.make_trial(A_EST, gains=g).gains is g


@pytest.mark.parametrize(
    "kwargs, message",
    [
        (dict(start_rotvec=(0.1, 0.2)), "start_rotvec must be a finite 3-vector, got (0.1, 0.2)"),
        (dict(start_trans=(0.0, np.nan, 0.0)), "start_trans must be a finite 3-vector"),
        (dict(t_tilde="abc"), "t_tilde must be a finite 3-vector, got 'abc'"),
        (dict(r_tilde_rotvec=(0.0, 0.0, 3.2)), "r_tilde_rotvec is a rotation vector in radians; its angle must be ≤ π"),
        (dict(start_rotvec=(4.0, 0.0, 0.0)), "start_rotvec is a rotation vector in radians; its angle must be ≤ π"),
        (dict(noise_px=-1.0), "noise_px must be a finite number ≥ 0, got -1.0"),
        (dict(noise_px=True), "noise_px must be a finite number ≥ 0, got True"),
        (dict(noise_px=float("inf")), "noise_px must be a finite number ≥ 0, got inf"),
        (dict(seed=-1), "seed must be a non-negative integer, got -1"),
        (dict(seed=1.0), "seed must be a non-negative integer, got 1.0"),
        (dict(seed=False), "seed must be a non-negative integer, got False"),
    ],
)
def test_make_trial_refusals_name_the_argument(kwargs, message):
    with pytest.raises(ValueError) as e:
        scenes.make_trial(A_EST, **kwargs)
    assert str(e.value).startswith(message), str(e.value)


def test_make_trial_refuses_bad_intrinsics():
    with pytest.raises(ValueError, match="a_est"):
        scenes.make_trial(np.array([[430.0, 0, 290], [1.0, 560, 265], [0, 0, 1]]))


def test_make_trial_under_vmap():
    starts = jnp.array([[0.1, 0.0, 0.0], [0.0, 0.2, 0.0]])
    t = jax.vmap(lambda r: scenes.make_trial(A_EST, start_rotvec=r, dtype=jnp.float64))(starts)
    np.testing.assert_allclose(jax.vmap(lie.so3_log)(t.start.rot), starts, atol=1e-14)
    seeds = jnp.array([3, 4])
    keys = jax.vmap(lambda k: scenes.make_trial(A_EST, seed=k).key)(seeds)
    np.testing.assert_array_equal(keys[1], jax.random.PRNGKey(4))
    with pytest.raises(ValueError, match=r"start_trans must be a finite 3-vector, got a traced value of shape \(2,\)"):
        jax.vmap(lambda v: scenes.make_trial(A_EST, start_trans=v))(jnp.zeros((4, 2)))
    with pytest.raises(ValueError, match="seed must be a non-negative integer, got a traced value of dtype float"):
        jax.vmap(lambda k: scenes.make_trial(A_EST, seed=k))(jnp.array([1.0, 2.0]))
    with pytest.raises(ValueError, match=r"noise_px must be a finite number ≥ 0, got a traced value of shape \(3,\)"):
        jax.vmap(lambda n: scenes.make_trial(A_EST, noise_px=n))(jnp.zeros((2, 3)))
