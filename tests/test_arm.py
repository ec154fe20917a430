"""Puma 560 arm plants (jvs.plants.arm, jvs.plants.dh) against independent references.

References: MuJoCo C (``mj_kinematics``, ``mj_jacSite``, ``mj_step``) on the shipped MJCF, the
published DH/inertial table (Corke's Robotics Toolbox ``Puma560.py``), finite differences, and
the ideal SE(3) plant. MJX work is slow on the CPU (~1e3 steps/s, long compiles): it shares
module-scoped plants and keeps substep counts small.
"""

from __future__ import annotations

import dataclasses
import math

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest

from jvs import loop, outcomes
from jvs.control import laws as control
from jvs.control import stopping
from jvs.geometry import lie
from jvs.plants import arm, dh, reach
from jvs.plants import mjx_arm as mjx_arm_mod

# Named tolerances.
FK_TOL_C = 1e-9  # m / (rotation-matrix entry): MJCF (MuJoCo C, float64) vs DH in float64
FK_TOL_F32 = 2e-5  # DH in JAX float32 vs float64
JAC_TOL = 1e-9  # DH body Jacobian (float64 numpy rebuild) vs mj_jacSite
FD_TOL = 2e-3  # DH body Jacobian (float32) vs central finite differences, eps = 1e-3
MJX_VS_C_QPOS = 2e-4  # rad, after 50 physics steps (float32 MJX vs float64 C; ~1e-12 under x64)
MJX_VS_C_QVEL = 2e-3  # rad/s
TRACK_ROT_KIN = 2e-4  # rad: kinematic arm vs ideal exp(dt ξ), one 40 ms period
TRACK_TRANS_KIN = 5e-5  # m
TRACK_ROT_MJX = math.radians(0.5)  # MJX arm vs ideal after 0.4 s from rest (servo lag)
TRACK_TRANS_MJX = 3e-3  # m

# [RTB] Puma560.py: per link, mass and COM in the DH link frame.
RTB_MASS = (0.0, 17.4, 4.8, 0.82, 0.34, 0.09)
RTB_COM = (
    (0.0, 0.0, 0.0),
    (-0.3638, 0.006, 0.2275),
    (-0.0203, -0.0141, 0.070),
    (0.0, 0.019, 0.0),
    (0.0, 0.0, 0.0),
    (0.0, 0.0, 0.032),
)
A_EST_PAPER = (
    [[100.0, 0.0, 220.0], [0.0, 100.0, 340.0], [0.0, 0.0, 1.0]],
    [[200.0, 0.0, 320.0], [0.0, 200.0, 240.0], [0.0, 0.0, 1.0]],
)
START = dict(start_rotvec=(0.1, -0.15, 0.2), start_trans=(0.05, -0.03, 0.08))
# k_v three times the library default, so that d(T) < 1 px is reached well within 300 steps.
GAINS = control.Gains(jnp.asarray(1.0, jnp.float32), jnp.asarray(1.5e-3, jnp.float32))
START = dict(START, gains=GAINS)


def f32(x):
    """Test inputs are float32 like the plants (the suite runs with x64 and strict promotion)."""
    return jnp.asarray(x, jnp.float32)


#: the default scene's goal camera: the goal tool pose of an exact mount
GOAL = lie.Pose(jnp.eye(3, dtype=jnp.float32), jnp.array([0.0, 0.0, -0.5], jnp.float32))


def _check_start(plant, scene, trial):
    """The start joints of one trial, refusing an unreachable start (as the config builder does)."""
    start = jax.tree.map(lambda x: x[None], loop.start_tool_pose(scene, trial))
    return reach.check_reachable(plant, start, what="trial start")


def random_q(n, seed=0, margin=0.1):
    rng = np.random.default_rng(seed)
    lo = np.asarray(dh.PUMA560.qlim_lo) + margin
    hi = np.asarray(dh.PUMA560.qlim_hi) - margin
    return rng.uniform(lo, hi, (n, 6))


@pytest.fixture(scope="module")
def mj():
    m = mjx_arm_mod.load_mj_model()
    return m, mujoco.MjData(m)


@pytest.fixture(scope="module")
def scene():
    return loop.default_scene()


@pytest.fixture(scope="module")
def kin():
    return arm.make_kinematic_arm(GOAL)


@pytest.fixture(scope="module")
def kj(kin):
    """The kinematic arm's functions, jitted once (dt = 0.04 s)."""
    return dict(
        init=jax.jit(kin.init),
        step=jax.jit(lambda s, tw: kin.step(s, tw, 0.04)),
        tool=jax.jit(kin.tool_pose),
        fault=jax.jit(kin.fault),
    )


@pytest.fixture(scope="module")
def mjx_arm():
    # One 10 ms physics step per 10 ms control period: no substep scan, the shortest compiles.
    return mjx_arm_mod.make_mjx_arm(GOAL, control_dt=0.01, timestep=0.01)


@pytest.fixture(scope="module")
def cfg():
    return loop.Loop(horizon=loop.Horizon(max_steps=300))


@pytest.fixture(scope="module")
def run():
    """``loop.run_trial`` jitted with the plant as an argument: plants that differ only in data
    (limits, base, thresholds) share one compilation."""
    return jax.jit(loop.run_trial)


@pytest.fixture(scope="module")
def run_kin(run, kin, scene, cfg):
    return lambda t: run(kin, scene, t, cfg)


# ----------------------------------------------------------------------------- model


def test_mjcf_fk_equals_dh(mj):
    m, d = mj
    sid = m.site("tool").id
    cid = m.site("camera").id
    for q in random_q(20):
        d.qpos[:] = q
        mujoco.mj_kinematics(m, d)
        t = dh.fk_numpy(dh.PUMA560, q)
        np.testing.assert_allclose(d.site_xpos[sid], t[:3, 3], atol=FK_TOL_C)
        np.testing.assert_allclose(d.site_xmat[sid].reshape(3, 3), t[:3, :3], atol=FK_TOL_C)
        np.testing.assert_allclose(d.site_xpos[cid], d.site_xpos[sid], atol=FK_TOL_C)
        pose = dh.fk(dh.PUMA560, jnp.asarray(q, jnp.float32))
        np.testing.assert_allclose(pose.trans, t[:3, 3], atol=FK_TOL_F32)
        np.testing.assert_allclose(pose.rot, t[:3, :3], atol=FK_TOL_F32)


def test_mjcf_inertials_match_published_table(mj):
    m, d = mj
    for q in random_q(3, seed=1):
        d.qpos[:] = q
        mujoco.mj_kinematics(m, d)
        for i in range(6):
            t = dh.fk_numpy(
                dataclasses.replace(
                    dh.PUMA560,
                    **{
                        k: getattr(dh.PUMA560, k)[: i + 1]
                        for k in ("d", "a", "alpha", "offset", "qlim_lo", "qlim_hi", "qd_max")
                    },
                ),
                q,
            )
            com = t[:3, :3] @ np.asarray(RTB_COM[i]) + t[:3, 3]
            bid = m.body(f"link{i + 1}").id
            np.testing.assert_allclose(d.xipos[bid], com, atol=1e-9, err_msg=f"link{i + 1} COM")
            # link 1's mass is 0 in the source; 1 g on its axis is the documented stand-in.
            np.testing.assert_allclose(m.body_mass[bid], RTB_MASS[i] or 1e-3, rtol=1e-12)
    # model settings the plants rely on
    assert np.all(m.geom_contype == 0) and np.all(m.geom_conaffinity == 0)
    np.testing.assert_allclose(m.opt.gravity, [0, 0, -9.81])
    np.testing.assert_allclose(m.jnt_range[:, 0], dh.PUMA560.qlim_lo, atol=1e-12)
    np.testing.assert_allclose(m.jnt_range[:, 1], dh.PUMA560.qlim_hi, atol=1e-12)


def test_jacobian_equals_mujoco_and_finite_differences(mj):
    m, d = mj
    sid = m.site("tool").id
    eps = 1e-3
    fk = jax.jit(lambda q: dh.fk(dh.PUMA560, q))
    fkj = jax.jit(lambda q: dh.fk_and_body_jacobian(dh.PUMA560, q))
    for q in random_q(5, seed=2):
        _, jb = fkj(jnp.asarray(q, jnp.float32))
        # MuJoCo C: world-frame site Jacobian → tool body frame.
        d.qpos[:] = q
        mujoco.mj_forward(m, d)
        jp, jr = np.zeros((3, 6)), np.zeros((3, 6))
        mujoco.mj_jacSite(m, d, jp, jr, sid)
        r = d.site_xmat[sid].reshape(3, 3)
        np.testing.assert_allclose(jb, np.concatenate([r.T @ jr, r.T @ jp]), atol=FD_TOL / 10)
        # central differences of FK, as body twists
        p0 = fk(jnp.asarray(q, jnp.float32))
        for i in range(6):
            dq = np.zeros(6)
            dq[i] = eps
            pp, pm = fk(jnp.asarray(q + dq, jnp.float32)), fk(jnp.asarray(q - dq, jnp.float32))
            col = np.concatenate(
                [
                    np.asarray(lie.so3_log(pm.rot.T @ pp.rot)),
                    np.asarray(p0.rot.T @ (pp.trans - pm.trans)),
                ]
            ) / (2 * eps)
            np.testing.assert_allclose(jb[:, i], col, atol=FD_TOL, err_msg=f"column {i}")


def test_ik_round_trip_and_reachability(kin, kj):
    goal = kj["tool"](kj["init"](lie.Pose(jnp.eye(3, dtype=jnp.float32), f32([0.0, 0.0, -0.5]))))
    np.testing.assert_allclose(goal.trans, [0, 0, -0.5], atol=1e-5)
    target = goal.compose(lie.Pose(lie.so3_exp(f32([0.3, -0.2, 0.4])), f32([0.1, -0.05, 0.15])))
    state = kj["init"](target)
    ang, dist = lie.pose_error(kj["tool"](state), target)
    assert ang < 1e-4 and dist < 1e-5 and not state.unreachable and not state.limit_hit
    assert int(kj["fault"](state)) == 0
    # a batch of poses at the API boundary (the IK is compiled once per plant configuration)
    both = jax.tree.map(lambda x, y: jnp.stack([x, y]), goal, target)
    q = reach.check_reachable(kin, both)
    np.testing.assert_allclose(q[1], state.q, atol=1e-5)
    far = lie.Pose(jnp.eye(3, dtype=jnp.float32), f32([0.0, 0.0, -3.0]))
    with pytest.raises(ValueError, match="unreachable"):
        reach.check_reachable(kin, jax.tree.map(lambda x, y: jnp.stack([x, y]), goal, far))
    # inside jit an unreachable start is an outcome, not an exception
    assert int(kj["fault"](kj["init"](far))) == outcomes.UNREACHABLE


def test_bad_arguments_raise():
    with pytest.raises(ValueError, match="q_nom"):
        arm.make_kinematic_arm(GOAL, q_nom=(0.0, 0.0, math.pi, 0.0, 0.0, 0.0))
    with pytest.raises(ValueError, match="substeps"):
        arm.make_kinematic_arm(GOAL, substeps=0)
    with pytest.raises(ValueError, match="whole multiple"):
        mjx_arm_mod.make_mjx_arm(GOAL, control_dt=0.04, timestep=0.003)
    with pytest.raises(ValueError, match="kv"):
        mjx_arm_mod.load_mj_model(kv=[1.0, 2.0])


# ----------------------------------------------------------------------------- tracking


def test_kinematic_arm_tracks_twist(kj):
    start = lie.Pose(lie.so3_exp(f32([0.1, 0.1, 0.0])), f32([0.02, 0.0, -0.45]))
    state = kj["init"](start)
    twist = f32([0.1, 0.2, -0.1, 0.05, 0.02, -0.03])
    new = kj["step"](state, twist)
    ideal = kj["tool"](state).compose(lie.se3_exp(0.04 * twist))
    ang, dist = lie.pose_error(kj["tool"](new), ideal)
    assert ang < TRACK_ROT_KIN and dist < TRACK_TRANS_KIN


def test_speed_limits_scale_command(kin, kj):
    state = kj["init"](lie.Pose(jnp.eye(3, dtype=jnp.float32), f32([0.0, 0.0, -0.5])))
    twist = f32([0.0, 0.0, 20.0, 0.0, 0.0, 0.0])  # 20 rad/s about the optical axis
    new = kj["step"](state, twist)
    assert int(new.saturated) == 1
    assert np.all(np.abs(np.asarray(new.qd)) <= np.asarray(dh.PUMA560.qd_max) * (1 + 1e-6))
    assert int(kj["fault"](new)) == 0
    strict = dataclasses.replace(kin, velocity_fault=True)
    assert int(jax.jit(strict.fault)(new)) == outcomes.JOINT_LIMIT


def test_latency_delays_one_period(kin, kj):
    lagged = dataclasses.replace(kin, latency=True)
    lstep = jax.jit(lambda s, tw: lagged.step(s, tw, 0.04))
    state = kj["init"](lie.Pose(jnp.eye(3, dtype=jnp.float32), f32([0.0, 0.0, -0.5])))
    twist = f32([0.0, 0.0, 0.1, 0.01, 0.0, 0.0])
    s1 = lstep(state, twist)
    np.testing.assert_allclose(s1.q, state.q, atol=1e-7)
    s2 = lstep(s1, f32(np.zeros(6)))
    np.testing.assert_allclose(s2.q, kj["step"](state, twist).q, atol=1e-6)


def test_mjx_matches_mujoco_c(mjx_arm):
    """Same model, same initial state and servo commands: MJX vs mj_step."""
    m = mjx_arm_mod.load_mj_model(timestep=0.01)
    m.opt.disableflags |= int(mujoco.mjtDisableBit.mjDSBL_LIMIT)
    m.opt.integrator = int(mujoco.mjtIntegrator.mjINT_IMPLICITFAST)  # make_mjx_arm's default
    d = mujoco.MjData(m)
    q0 = np.asarray(dh.PUMA560_QN) + 0.1
    ctrl = np.array([0.3, -0.2, 0.4, 0.5, -0.6, 0.7])
    d.qpos[:] = q0
    d.ctrl[:] = ctrl
    n = 50
    for _ in range(n):
        mujoco.mj_step(m, d)
    phys = mjx_arm.data0.qpos.dtype  # MJX follows jax_enable_x64
    data = mjx_arm.data0.replace(qpos=jnp.asarray(q0, phys), ctrl=jnp.asarray(ctrl, phys))
    model = mjx_arm.model.tree_replace({"opt.timestep": jnp.asarray(0.01, phys)})
    data, _ = jax.jit(lambda x: jax.lax.scan(lambda c, _: (mjx_arm_mod._mjx_step(model, c), None), x, None, length=n))(
        data
    )
    np.testing.assert_allclose(data.qpos, d.qpos, atol=MJX_VS_C_QPOS)
    np.testing.assert_allclose(data.qvel, d.qvel, atol=MJX_VS_C_QVEL)
    # servos settle: qvel ≈ ctrl · kv/(kv + b) (no friction feed-forward here)
    kv = m.actuator_gainprm[:, 0]
    np.testing.assert_allclose(d.qvel, ctrl * kv / (kv + m.dof_damping), rtol=0.05, atol=0.02)


@pytest.mark.slow
def test_mjx_arm_tracks_twist(mjx_arm):
    start = lie.Pose(lie.so3_exp(f32([0.1, 0.1, 0.0])), f32([0.02, 0.0, -0.45]))
    state = jax.jit(mjx_arm.init)(start)
    twist = f32([0.1, 0.2, -0.1, 0.05, 0.02, -0.03])
    roll = jax.jit(lambda s: jax.lax.scan(lambda c, _: (mjx_arm.step(c, twist, 0.01), None), s, None, length=40)[0])
    s = roll(state)
    ideal = mjx_arm.tool_pose(state).compose(lie.se3_exp(0.4 * twist))
    ang, dist = lie.pose_error(mjx_arm.tool_pose(s), ideal)
    assert ang < TRACK_ROT_MJX and dist < TRACK_TRANS_MJX
    # the servos track the resolved rates (friction feed-forward): small steady velocity error
    qvel = np.asarray(s.physics.qvel, np.float64)
    np.testing.assert_allclose(qvel, s.qd, atol=0.02 * float(jnp.max(jnp.abs(s.qd))) + 1e-3)
    assert int(mjx_arm.fault(s)) == 0


@pytest.mark.slow
def test_mjx_grad_through_steps(mjx_arm):
    """Reverse-mode AD through MJX steps (limits in the plant, no constraint rows)."""
    state = jax.jit(mjx_arm.init)(lie.Pose(jnp.eye(3, dtype=jnp.float32), f32([0.0, 0.0, -0.5])))

    def loss(twist):
        s, _ = jax.lax.scan(lambda c, _: (mjx_arm.step(c, twist, 0.01), None), state, None, length=3)
        return jnp.sum(mjx_arm.tool_pose(s).trans)

    g = jax.jit(jax.grad(loss))(f32([0.1, 0.0, 0.0, 0.05, 0.0, 0.0]))
    assert np.all(np.isfinite(g)) and float(jnp.max(jnp.abs(g))) > 1e-4


# ----------------------------------------------------------------------------- closed loop


@pytest.mark.parametrize("a_est", A_EST_PAPER, ids=["A_est1", "A_est2"])
def test_closed_loop_converges_intrinsic_error(run_kin, kin, scene, a_est):
    trial = loop.make_trial(a_est, **START)
    _check_start(kin, scene, trial)
    r = run_kin(trial)
    assert int(r.outcome) == outcomes.CONVERGED, outcomes.NAMES[int(r.outcome)]
    assert float(r.rot_err_deg) < 0.5 and float(r.trans_err_mm) < 2.0


def test_closed_loop_converges_mount_error(run_kin, kin, scene):
    """~30° and 10 cm camera mount error (the paper's second experiment), exact intrinsics."""
    trial = loop.make_trial(
        np.asarray(scene.camera.a), r_tilde_rotvec=(0.3, 0.3, 0.3), t_tilde=(0.0, 0.06, 0.08), **START
    )
    assert abs(math.degrees(math.sqrt(0.27)) - 30) < 1 and abs(math.hypot(0.06, 0.08) - 0.1) < 1e-9
    _check_start(kin, scene, trial)
    r = run_kin(trial)
    assert int(r.outcome) == outcomes.CONVERGED, outcomes.NAMES[int(r.outcome)]
    assert float(r.rot_err_deg) < 0.5 and float(r.trans_err_mm) < 2.0


@pytest.mark.slow
def test_mjx_closed_loop_smoke(mjx_arm, scene):
    cfg = loop.Loop(horizon=loop.Horizon(max_steps=1000, dt=0.01))  # the plant's control period
    trial = loop.make_trial(A_EST_PAPER[1], **START)
    r = jax.jit(lambda t: loop.run_trial(mjx_arm, scene, t, cfg))(trial)
    assert int(r.outcome) == outcomes.CONVERGED, outcomes.NAMES[int(r.outcome)]
    assert float(r.rot_err_deg) < 1.0 and float(r.trans_err_mm) < 5.0


def test_joint_limit_ends_as_outcome(run, kin, scene, cfg):
    trial = loop.make_trial(A_EST_PAPER[1], **START)
    q0 = _check_start(kin, scene, trial)[0]
    # joint 4 may not move more than 1° either way from its start (it must move to reach qn)
    lo = np.asarray(kin.q_lo).copy()
    hi = np.asarray(kin.q_hi).copy()
    lo[3], hi[3] = q0[3] - math.radians(1), q0[3] + math.radians(1)
    tight = dataclasses.replace(kin, q_lo=f32(lo), q_hi=f32(hi))
    r = run(tight, scene, trial, cfg)
    assert int(r.outcome) == outcomes.JOINT_LIMIT and 0 < int(r.steps) < 300
    assert np.isfinite(float(r.rot_err_deg)) and np.isfinite(float(r.trans_err_mm))


def test_singularity_ends_as_outcome(kin):
    """Drive the wrist bend q5 to 0 (axes 4 and 6 aligned): SINGULAR, every value finite."""
    state = kin.init(lie.Pose(jnp.eye(3, dtype=jnp.float32), f32([0.0, 0.0, -0.5])))

    def body(s, _):
        # joint 5 halves its angle every period: q5 → 0 geometrically
        twist = kin.jacobian(s.q) @ (f32([0.0, 0.0, 0.0, 0.0, -0.5, 0.0]) * s.q[4] / 0.04)
        s = kin.step(s, twist, 0.04)
        return s, (kin.fault(s), s.manip, s.q)

    _, (faults, manip, qs) = jax.lax.scan(body, state, None, length=40)
    faults = np.asarray(faults)
    assert np.all(np.isfinite(np.asarray(qs))) and np.all(np.isfinite(np.asarray(manip)))
    assert faults[0] == 0 and np.any(faults == outcomes.SINGULAR)
    first = int(np.argmax(faults == outcomes.SINGULAR))
    assert float(manip[first]) < float(kin.w_min) <= float(manip[first - 1])


@pytest.mark.slow
def test_grad_through_kinematic_arm_loop(kin, scene):
    cfg = loop.Loop(stop=stopping.PoseStop(d_px=0.0, theta_deg=0.0), horizon=loop.Horizon(max_steps=20))
    trial = loop.make_trial(A_EST_PAPER[1], r_tilde_rotvec=(0.3, 0.3, 0.3), t_tilde=(0.0, 0.06, 0.08), **START)

    def loss(a_est):
        cal = dataclasses.replace(trial.calibration, a_est=a_est)
        return loop.run_trial(kin, scene, dataclasses.replace(trial, calibration=cal), cfg).trans_err_mm

    g = np.asarray(jax.jit(jax.grad(loss))(trial.calibration.a_est))
    assert np.all(np.isfinite(g)) and np.max(np.abs(g)) > 0


def test_mjx_arm_has_a_stable_program_key(mjx_arm):
    """The MJX arm's pytree holds the model's static arrays; the stored-program key names them by
    content (``jvs.batch.exported.tree_text``), so a traced program of the MJX plant is stored:
    no object address in the key, and a second plant of the same model gives the same text."""
    from jvs.batch import exported

    text = exported.tree_text(jax.tree.structure(mjx_arm))
    assert " at 0x" not in text and "ndarray(" in text
    other = mjx_arm_mod.make_mjx_arm(GOAL, control_dt=0.01, timestep=0.01)
    assert exported.tree_text(jax.tree.structure(other)) == text
