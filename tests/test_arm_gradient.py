"""Gradients through the pure-JAX arm (jvs.plants.arm.KinematicArm) equal central finite differences.

In float64 (``jax.enable_x64``), ``jax.grad`` of a scalar of the tool pose reached after a few
resolved-rate steps (FK, body Jacobian, damped least squares, speed limits, joint clip) is compared
with central differences along the coordinate axes of its input, on the Puma 560's DH table and
on the joint chain of an MJCF arm (the Panda: 7 joints, the redundant DLS branch). The slow tier
checks the same through a short closed loop (vision, estimator, law, arm) with respect to the
mount error (R̃, T̃) of eq 11.

A wrong derivative anywhere (a Jacobian with a transposed block, a ``stop_gradient`` left in, a
custom rule off by a factor) gives a relative error of order one; the tolerances below are five
orders above what float64 differences reach here (measured ~1e-9 on the plant, ~1e-9 on the loop).
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jvs import loop
from jvs.control import stopping
from jvs.geometry import lie
from jvs.plants import arm, mjcf

#: central-difference step (float64: truncation ~eps², rounding ~1e-16/eps)
FD_EPS = 1e-6
#: largest |grad - fd| / max|grad| accepted on the plant step
PLANT_RTOL = 1e-5
#: the same through the closed loop
LOOP_RTOL = 1e-4
#: control period (s) and steps of the plant-step quantity
DT, STEPS = 0.04, 3
#: weights of the scalar of the final tool pose: rotation vector (rad) and position (m)
W_ROT, W_TRANS = (0.3, -0.2, 0.5), (1.0, 0.7, -0.4)
#: the tool twist (ω rad/s, v m/s) the quantity is differentiated at: inside every speed limit
TWIST = (0.1, -0.2, 0.15, 0.05, 0.03, -0.04)
START_ROT, START_TRANS = (0.05, -0.1, 0.08), (0.03, -0.02, 0.05)


def _central_differences(f, x: np.ndarray, eps: float = FD_EPS) -> np.ndarray:
    """(n,) central differences of the scalar ``f`` at ``x`` (n,) along each axis."""
    return np.array([(float(f(x + eps * e)) - float(f(x - eps * e))) / (2 * eps) for e in np.eye(x.size)])


def _relative_error(g: np.ndarray, fd: np.ndarray) -> float:
    return float(np.max(np.abs(g - fd)) / np.max(np.abs(g)))


def _puma(goal):
    return arm.make_kinematic_arm(goal, dtype=jnp.float64)


def _panda(goal):
    model = mjcf.load("panda.xml", "tcp", tuple(f"joint{i}" for i in range(1, 8)), qd_max=2.0)
    return mjcf.make_kinematic_arm(goal, model, dtype=jnp.float64)


@pytest.mark.parametrize("make", [_puma, _panda], ids=["puma560_dh", "panda_mjcf"])
def test_grad_of_arm_steps_equals_central_differences(make):
    """d/dξ of ``w_rot · log R + w_trans · t`` of the tool pose after 3 steps of holding ξ."""
    with jax.enable_x64(True):
        goal = loop.default_scene(dtype=jnp.float64).goal_camera
        plant = make(goal)
        start = lie.Pose(lie.so3_exp(jnp.asarray(START_ROT)), goal.trans + jnp.asarray(START_TRANS))
        s0 = plant.init(start)
        assert not bool(s0.unreachable) and int(plant.fault(s0)) == 0
        w_rot, w_trans = jnp.asarray(W_ROT), jnp.asarray(W_TRANS)

        def quantity(twist):
            s, _ = jax.lax.scan(lambda s, _: (plant.step(s, twist, DT), None), s0, length=STEPS)
            p = plant.tool_pose(s)
            return jnp.dot(w_rot, lie.so3_log(p.rot)) + jnp.dot(w_trans, p.trans)

        x = np.asarray(TWIST, np.float64)
        _, saturated = plant.joint_rates(s0.q, jnp.asarray(x))
        assert not bool(saturated)  # the speed limits' max() would be a kink, not a derivative
        value_and_grad = jax.jit(jax.value_and_grad(quantity))
        value, g = value_and_grad(jnp.asarray(x))
        assert value.dtype == jnp.float64 and g.dtype == jnp.float64
        fd = _central_differences(lambda y: value_and_grad(jnp.asarray(y))[0], x)
    g = np.asarray(g)
    assert np.max(np.abs(g)) > 1e-2  # the tool does move with the twist
    assert _relative_error(g, fd) < PLANT_RTOL, (g, fd)


@pytest.mark.slow
def test_grad_of_closed_loop_error_equals_central_differences():
    """d/d(R̃ rotation vector, T̃) of ``trans_err_mm + 10 rot_err_deg`` after 10 steps of the paper's
    loop (no noise, stop rule off) on the Puma arm, believed intrinsics far from the true ones."""
    with jax.enable_x64(True):
        scene = loop.default_scene(dtype=jnp.float64)
        plant = _puma(scene.goal_camera)
        cfg = loop.Loop(stop=stopping.PoseStop(d_px=0.0, theta_deg=0.0), horizon=loop.Horizon(max_steps=10))
        a_est = np.array([[430.0, 6.0, 290.0], [0.0, 560.0, 265.0], [0.0, 0.0, 1.0]])
        z0 = np.array([0.1, 0.05, -0.1, 0.0, 0.02, 0.03])
        trial = loop.make_trial(a_est, (0.1, -0.15, 0.2), (0.05, -0.03, 0.08), z0[:3], z0[3:], dtype=jnp.float64)

        def error(z):
            cal = dataclasses.replace(trial.calibration, r_tilde=lie.so3_exp(z[:3]), t_tilde=z[3:])
            r = loop.run_trial(plant, scene, dataclasses.replace(trial, calibration=cal), cfg)
            return r.trans_err_mm + 10.0 * r.rot_err_deg

        value_and_grad = jax.jit(jax.value_and_grad(error))
        value, g = value_and_grad(jnp.asarray(z0))
        fd = _central_differences(lambda y: value_and_grad(jnp.asarray(y))[0], z0, eps=1e-5)
    g = np.asarray(g)
    assert float(value) > 1.0 and np.max(np.abs(g)) > 1.0  # far from the goal: an informative objective
    assert _relative_error(g, fd) < LOOP_RTOL, (g, fd)
