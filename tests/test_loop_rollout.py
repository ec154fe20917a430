"""jvs.loop.rollout: a trial over its horizon, a batch as the vmapped trial, the trajectory's
goal, and the refusals of rollouts that cannot do what is asked (a gradient through an early
exit, a queue without a Refill, batch axes that disagree).

Short horizons and the ``oracle`` estimator keep the compiles small; the paper's pipeline is
tested through these same functions in test_loop.py and test_refill.py."""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jvs import outcomes
from jvs.control import stopping
from jvs.geometry import lie
from jvs.loop import EarlyExit, Horizon, Loop, Refill, SaveAt, rollout, scenes
from jvs.plants.kinematic import KinematicPlant

F64 = jnp.float64
A_EST = np.array([[470.0, 0.0, 330.0], [0.0, 520.0, 250.0], [0.0, 0.0, 1.0]])
STARTS = (
    ((0.05, -0.1, 0.08), (0.03, -0.02, 0.05)),
    ((-0.1, 0.05, 0.0), (0.0, 0.04, -0.03)),
    ((0.0, 0.0, 0.2), (0.02, 0.0, 0.0)),
)
STEPS = 25
LOOP = Loop(estimator="oracle", stop=stopping.NeverStop(), horizon=Horizon(max_steps=STEPS))
#: the same loop saving its trajectory (one compiled trial serves every test of a single trial)
TRAJ = dataclasses.replace(LOOP, save=SaveAt(trajectory=True))


@pytest.fixture(scope="module")
def setup():
    scene = scenes.default_scene(dtype=F64)
    trials = [scenes.make_trial(A_EST, r, t, dtype=F64) for r, t in STARTS]
    batch = jax.tree.map(lambda *x: jnp.stack(x), *trials)
    return KinematicPlant(), scene, trials, batch


@pytest.fixture(scope="module")
def one(setup):
    plant, scene, _, _ = setup
    return jax.jit(lambda tr, lp: rollout.run_trial(plant, scene, tr, lp), static_argnums=1)


def test_run_trial_runs_the_horizon_and_reports_the_tool_error(setup, one):
    plant, scene, trials, _ = setup
    r = one(trials[0], TRAJ)
    assert int(r.outcome) == outcomes.TIMEOUT and int(r.steps) == STEPS  # never stops: the whole horizon
    traj = r.trajectory
    assert traj["tool_trans"].shape == (STEPS, 3) and bool(np.all(traj["active"]))
    # the goal recorded with the trajectory is the goal camera (an exact mount), imaged by the true camera
    np.testing.assert_allclose(traj["goal_tool_trans"], scene.goal_camera.trans, atol=1e-12)
    np.testing.assert_allclose(traj["goal_tool_rot"], scene.goal_camera.rot, atol=1e-12)
    p2 = jnp.einsum("ji,nj->ni", scene.goal_camera.rot, scene.target.corners - scene.goal_camera.trans)
    uv = jnp.einsum("ij,nj->ni", scene.camera.a, p2)
    np.testing.assert_allclose(traj["goal_corners"], uv[:, :2] / uv[:, 2:], atol=1e-9)
    # the result's errors are those of the pose the last step's twist reaches from that step's start
    last = lie.Pose(traj["tool_rot"][-1], traj["tool_trans"][-1])
    final = plant.tool_pose(plant.step(plant.init(last), traj["twist"][-1], LOOP.dt))
    rot, trans = lie.pose_error(scene.goal_camera, final)
    assert float(r.rot_err_deg) == pytest.approx(float(jnp.rad2deg(rot)), rel=1e-9)
    assert float(r.trans_err_mm) == pytest.approx(1e3 * float(trans), rel=1e-9)
    start_err = np.linalg.norm(STARTS[0][1]) * 1e3
    assert float(r.trans_err_mm) < 0.5 * start_err  # the loop moved towards the goal


def test_run_batch_is_run_trial_per_trial(setup, one):
    plant, scene, trials, batch = setup
    res = jax.jit(lambda b: rollout.run_batch(plant, scene, b, LOOP))(batch)
    assert res.rot_err_deg.shape == (len(STARTS),)
    for i, tr in enumerate(trials):
        r = one(tr, TRAJ)  # saving the trajectory changes no result
        assert int(res.outcome[i]) == int(r.outcome) and int(res.steps[i]) == int(r.steps)
        np.testing.assert_allclose(float(res.trans_err_mm[i]), float(r.trans_err_mm), rtol=1e-9)
        np.testing.assert_allclose(float(res.rot_err_deg[i]), float(r.rot_err_deg), rtol=1e-9)
    assert len({round(float(x), 6) for x in res.trans_err_mm}) == len(STARTS)  # three different trials


def test_a_gradient_through_an_early_exit_says_why_it_cannot_pass(setup):
    plant, scene, trials, _ = setup
    for rollout_kind in (EarlyExit(), Refill()):
        loop = dataclasses.replace(LOOP, rollout=rollout_kind)

        def error(t, loop=loop):
            tr = dataclasses.replace(trials[0], calibration=dataclasses.replace(trials[0].calibration, t_tilde=t))
            return rollout.run_trial(plant, scene, tr, loop).trans_err_mm

        with pytest.raises(
            ValueError, match=r"reverse-mode autodiff cannot pass: differentiate a loop with rollout=Scan\(\)"
        ):
            jax.grad(error)(jnp.zeros(3, F64))


def test_run_queue_refusals(setup):
    plant, scene, trials, batch = setup
    with pytest.raises(ValueError, match="loop.rollout must be a Refill for run_queue, got Scan"):
        rollout.run_queue(plant, scene, batch, LOOP)
    queue = dataclasses.replace(LOOP, rollout=Refill())
    ragged = dataclasses.replace(batch, noise_px=jnp.zeros(2, F64))
    with pytest.raises(
        ValueError, match=r"trials must have one leading batch axis on every leaf, got leading sizes \[2, 3\]"
    ):
        rollout.run_queue(plant, scene, ragged, queue)
    with pytest.raises(ValueError, match="trials must have one leading batch axis on every leaf"):
        rollout.run_queue(plant, scene, trials[0], queue)  # one trial: no batch axis
    two_scenes = jax.tree.map(lambda *x: jnp.stack(x), scene, scene)
    with pytest.raises(ValueError, match="scene_per_trial: the scene's leading axis must be the 3 trials', got 2"):
        rollout.run_queue(plant, two_scenes, batch, queue, scene_per_trial=True)
