"""The draws of a certificate: one start per draw, the batched trials, their run on the sweep runner.

Every batch runs on :func:`jvs.batch.sweep.sweep` as queues over the draws, each with its own
true camera (the scene's intrinsics and lens are per draw), the controller believing the
nominal calibration; a process per core on the CPU (:class:`jvs.batch.execution.Workers`).
"""

from __future__ import annotations

import dataclasses
import functools

import jax
import jax.numpy as jnp
import numpy as np

from jvs.app import calibfiles
from jvs.app.studies.certify.loops import true_cameras
from jvs.app.studies.certify.schema import Study

# --------------------------------------------------------------------------- draws and trials


@dataclasses.dataclass(frozen=True)
class Starts:
    """``n`` start displacements (goal tool frame): (n, 3) rotation vectors (rad), (n, 3) translations (m)."""

    rotvec: np.ndarray
    trans: np.ndarray
    visible: np.ndarray


def _visible(scene, true, r_t, t_t, rvec, t):
    """() bool: the true camera (``true``: its intrinsics ``a`` and lens, :func:`true_cameras`;
    mount error ``r_t, t_t``) at the tool start ``(exp(rvec), t)`` sees every corner of the
    target (single example)."""
    from jvs import loop
    from jvs.geometry import camera as cam
    from jvs.geometry import lie

    sc = dataclasses.replace(scene, camera=dataclasses.replace(scene.camera, **true))
    calib = cam.Calibration(true["a"], r_t, t_t)
    tool = loop.goal_tool_pose(sc, calib).compose(lie.Pose(lie.so3_exp(rvec), t))
    pose = tool.compose(cam.mount_pose(calib))
    _, ok = cam.project(sc.camera, pose.inverse().apply(sc.target.corners))
    return jnp.all(ok)


# (draws, candidates) of visibility: vmapped over the draws, then over each draw's candidates
_visible_all = jax.jit(
    jax.vmap(jax.vmap(_visible, in_axes=(None, None, None, None, 0, 0)), in_axes=(None, 0, 0, 0, 0, 0))
)


@functools.partial(jax.jit, static_argnames=("n", "candidates", "rot_deg", "trans_mm"))
def _start_candidates(key, *, n, candidates, rot_deg, trans_mm):
    from jvs.geometry import lie

    def cand(i):
        k1, k2, k3, k4 = jax.random.split(jax.random.fold_in(key, i), 4)
        axis = lie.normalize(jax.random.normal(k1, (candidates, 3), jnp.float32))
        ang = jnp.deg2rad(jax.random.uniform(k2, (candidates, 1), jnp.float32, *rot_deg))
        dirn = lie.normalize(jax.random.normal(k3, (candidates, 3), jnp.float32))
        dist = 1e-3 * jax.random.uniform(k4, (candidates, 1), jnp.float32, *trans_mm)
        return ang * axis, dist * dirn

    return jax.vmap(cand)(jnp.arange(n, dtype=jnp.uint32))


#: start candidates per draw; the first one the draw's true camera sees the whole target from is used
START_CANDIDATES = 64


def draw_starts(study: Study, scene, draws: calibfiles.Draws, dtype, candidates: int = START_CANDIDATES) -> Starts:
    """One start per draw, the first of ``candidates`` from which that draw's true camera sees the
    whole target (seeded by ``study.seed``; draw i's candidates come from fold_in(key, i): the
    angle and distance uniform in the study's ranges, the axis and direction uniform)."""
    s = study.study
    n = draws.a_true.shape[0]
    key = jax.random.PRNGKey(1_000_003 + s.seed)
    rv, tr = _start_candidates(key, n=n, candidates=candidates, rot_deg=s.start_rot_deg, trans_mm=s.start_trans_mm)
    rv, tr = np.asarray(rv, np.float64), np.asarray(tr, np.float64)
    c = lambda x: jnp.asarray(x, dtype)  # noqa: E731
    true = true_cameras(study, draws, dtype)
    ok = np.asarray(_visible_all(scene, true, c(draws.r_tilde), c(draws.t_tilde), c(rv), c(tr)))
    first = np.where(ok.any(axis=1), ok.argmax(axis=1), 0)
    idx = np.arange(n)
    return Starts(rv[idx, first], tr[idx, first], ok[idx, first])


def noise_seed(study: Study, i) -> np.ndarray:
    """The integer seed of draw i's pixel noise (``jvs run``'s ``trial.seed``)."""
    return 1_000_000 * study.study.seed + np.asarray(i)


def make_trials(study: Study, draws: calibfiles.Draws, starts: Starts, gains, dtype):
    """The batched :class:`jvs.loop.Trial` of draws (the nominal belief, each draw's mount error)."""
    from jvs import loop
    from jvs.geometry import camera as cam
    from jvs.geometry import lie

    n = draws.a_true.shape[0]
    c = lambda x: jnp.asarray(x, dtype)  # noqa: E731
    a_est = jnp.broadcast_to(c(study.camera.a), (n, 3, 3))
    keys = jax.vmap(jax.random.PRNGKey)(jnp.asarray(noise_seed(study, np.arange(n)), jnp.uint32))
    return loop.Trial(
        calibration=cam.Calibration(a_est, c(draws.r_tilde), c(draws.t_tilde)),
        start=lie.Pose(jax.vmap(lie.so3_exp)(c(starts.rotvec)), c(starts.trans)),
        noise_px=jnp.full((n,), study.study.noise_px, dtype),
        key=keys,
        gains=jax.tree.map(lambda g: jnp.broadcast_to(g, (n,) + jnp.shape(g)), gains),
        lens_est=jax.tree.map(lambda k: jnp.broadcast_to(k, (n,)), study.camera.lens(dtype)),
    )


#: draws per queue (a sweep chunk), in multiples of the slots (``block_size``): a queue's last
#: trials run with slots idle, so a longer queue wastes less
QUEUE_BLOCKS = 8


def draw_scenes(scene, true):
    """(n,) scenes: ``scene`` with each draw's true camera (``true``, :func:`true_cameras`)."""
    n = true["a"].shape[0]
    scenes = jax.tree.map(lambda x: jnp.broadcast_to(x, (n, *jnp.shape(x))), scene)
    return dataclasses.replace(scenes, camera=dataclasses.replace(scenes.camera, **true))


def run_draws(plant, scene, true, trials, cfg, block: int, progress=None, workers="auto") -> dict:
    """Every draw, each with its own true camera (``true``, :func:`true_cameras`), on the one
    sweep runner (:func:`jvs.batch.sweep.sweep`): queues of ``QUEUE_BLOCKS × block`` draws over
    ``block`` slots, under ``workers`` (:class:`jvs.batch.execution.Workers`). ``progress``: a
    :class:`jvs.batch.progress.Progress` told of each queue. Returns the (n,) ``outcome``,
    ``steps``, ``rot_err_deg`` and ``trans_err_mm``."""
    from jvs.batch import execution, sweep

    n = true["a"].shape[0]
    m = sweep.sweep(
        plant,
        draw_scenes(scene, true),
        trials,
        cfg,
        execution=execution.Workers(workers),
        chunk_size=min(QUEUE_BLOCKS * block, n),
        block_size=block,
        progress=progress,
        per_trial_scene=True,
    )
    return {k: m[k] for k in ("outcome", "steps", "rot_err_deg", "trans_err_mm")}


def run_parts(plant, scene, parts, cfg, block: int, progress=None, workers="auto") -> list[dict]:
    """:func:`run_draws` of several sets of draws in one sweep: ``parts`` is a list of
    ``(true, trials)`` (each as for :func:`run_draws`), run as one set of queues, so the sets
    share the queues' slots and their idle tails; returns each part's results in order. A
    draw's result does not depend on the draws it shares a queue with (the runner's results are
    bitwise independent of chunking and slot order)."""
    sizes = [int(true["a"].shape[0]) for true, _ in parts]

    def join(first, *rest):
        return jnp.concatenate([first, *rest]) if rest else first

    true = jax.tree.map(join, *[t for t, _ in parts])
    trials = jax.tree.map(join, *[tr for _, tr in parts])
    res = run_draws(plant, scene, true, trials, cfg, block, progress, workers)
    cuts = np.cumsum(sizes)[:-1]
    split = {k: np.split(np.asarray(v), cuts) for k, v in res.items()}
    return [{k: split[k][i] for k in res} for i in range(len(parts))]


@jax.jit
def theorem1_margins(a_true, a_est, r_tilde):
    """(n,) Theorem 1's margin λmin(sym(R̃Ã)) of n draws (the belief ``a_est`` shared)."""
    from jvs.control import stability

    return jax.vmap(lambda a, r: stability.theorem1_margin(a, a_est, r))(a_true, r_tilde)


def subset(d: calibfiles.Draws, idx) -> calibfiles.Draws:
    idx = np.asarray(idx)
    return dataclasses.replace(
        d,
        **{f.name: getattr(d, f.name)[idx] for f in dataclasses.fields(d) if f.name != "scale"},
    )


def subset_starts(s: Starts, idx) -> Starts:
    idx = np.asarray(idx)
    return Starts(s.rotvec[idx], s.trans[idx], s.visible[idx])


def group_draws(study: Study, z: np.ndarray, group: str | None, scale: float) -> calibfiles.Draws:
    """The true calibrations of standard normals ``z`` with one parameter group's uncertainty
    scaled: every σ × ``scale`` for ``group`` None (:func:`jvs.app.calibfiles.calibrations_from_normals`),
    else that group's deviations × ``scale`` and the others' as stated (a group of
    :data:`jvs.app.studies.certify.schema.GROUPS`; with a joint covariance of intrinsics and
    distortion the two groups' deviations scale apart, their correlation kept)."""
    cam, he = study.camera, study.hand_eye
    if group is None:
        return calibfiles.calibrations_from_normals(cam, he, z, scale)
    z = np.array(z, np.float64)
    if group == "hand_eye_rotation":
        z[:, 4:7] *= scale
    elif group == "hand_eye_translation":
        z[:, 7:10] *= scale
    d = calibfiles.calibrations_from_normals(cam, he, z, 1.0)
    if group == "intrinsics":
        d_int = scale * d.d_intrinsics
        p = cam.params + d_int
        if np.any(p[:, :2] <= 0):
            raise ValueError(f"intrinsics at scale {scale:g}: a focal length ≤ 0")
        a_true = d.a_true.copy()
        a_true[:, 0, 0], a_true[:, 1, 1], a_true[:, 0, 2], a_true[:, 1, 2] = p.T
        d = dataclasses.replace(d, a_true=a_true, d_intrinsics=d_int)
    elif group == "distortion":
        d_lens = scale * d.d_distortion
        d = dataclasses.replace(d, distortion=cam.lens_nominal + d_lens, d_distortion=d_lens)
    elif group not in ("hand_eye_rotation", "hand_eye_translation"):
        raise ValueError(f"unknown parameter group {group!r}")
    return dataclasses.replace(d, scale=float(scale))
