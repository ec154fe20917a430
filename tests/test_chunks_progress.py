"""Tests of the sweep runner's chunk loop (jvs.batch.chunks) and its progress tracker
(jvs.batch.progress): a job's shares, per-trial scenes, the tracker's counts and time left."""

from __future__ import annotations

import dataclasses
import importlib.util
import os

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jvs import loop
from jvs.batch import chunks, sampling, sweep
from jvs.batch.progress import Progress
from jvs.plants.kinematic import KinematicPlant

N = 6
CFG = loop.Loop(estimator="oracle", horizon=loop.Horizon(max_steps=40), rollout=loop.Refill())


@pytest.fixture(scope="module")
def scene():
    return loop.default_scene(dtype=jnp.float32)


@pytest.fixture(scope="module")
def trials(scene):
    dist = sampling.TrialDistribution(focal_scale_x=(0.8, 1.25), r_tilde_deg=(0.0, 30.0))
    return sampling.sample(dist, scene, N, seed=2)[0]


def test_a_jobs_share_takes_its_trials_and_per_trial_scenes(scene, trials):
    scenes = jax.tree.map(lambda x: jnp.broadcast_to(x, (N, *jnp.shape(x))), scene)
    job = chunks.Job(KinematicPlant(), scenes, trials, CFG, 4, 2, per_trial_scene=True)
    part = job.on_host().share(np.array([4, 1]))
    assert part.n == 2 and part.chunk_size == 4 and part.block_size == 2
    np.testing.assert_array_equal(part.trials.noise_px, np.asarray(trials.noise_px)[[4, 1]])
    assert chunks.batch_size(part.scene) == 2
    shared = chunks.Job(KinematicPlant(), scene, trials, CFG, 4, 2).share(np.array([0]))
    assert shared.scene is scene  # a shared scene is not split


def test_per_trial_scenes_run_each_trials_own_camera(scene, trials):
    """Each trial's own true camera: copies of the shared scene give the shared scene's outcomes
    and steps; a per-trial focal length changes only the trials it is given to."""
    scenes = jax.tree.map(lambda x: jnp.broadcast_to(x, (N, *jnp.shape(x))), scene)
    shared = sweep.sweep(KinematicPlant(), scene, trials, CFG, block_size=3)
    copies = sweep.sweep(KinematicPlant(), scenes, trials, CFG, block_size=3, per_trial_scene=True)
    for k in ("outcome", "steps"):
        np.testing.assert_array_equal(shared[k], copies[k], err_msg=k)
    np.testing.assert_allclose(shared["rot_err_deg"], copies["rot_err_deg"], atol=1e-4)
    # trial 0 alone sees through a camera of half the focal length: its Theorem 1 margin changes
    a = np.array(scenes.camera.a)
    a[0, 0, 0] *= 0.5
    a[0, 1, 1] *= 0.5
    other = dataclasses.replace(scenes, camera=dataclasses.replace(scenes.camera, a=jnp.asarray(a)))
    mixed = sweep.sweep(KinematicPlant(), other, trials, CFG, block_size=3, per_trial_scene=True)
    assert mixed["margin"][0] != copies["margin"][0]
    np.testing.assert_array_equal(mixed["margin"][1:], copies["margin"][1:])
    with pytest.raises(ValueError, match="per_trial_scene: the scene's leading axis must be the 6 trials'"):
        sweep.sweep(KinematicPlant(), scene, trials, CFG, per_trial_scene=True)


def test_progress_counts_resumed_trials_apart_from_the_rate():
    lines = []
    p = Progress(100, lines.append, "map: ")
    assert p.left_s() != p.left_s()  # NaN: nothing run yet
    p.resumed(2, 5, 40)
    assert lines[-1] == "map: resuming: 2 of 5 chunks done (40/100 trials)"
    assert p.left_s() != p.left_s()  # resumed trials say nothing of this run's rate
    p._t0 -= 10.0  # ten seconds into this run
    p.chunk(2, {"outcome": np.zeros(20)})
    assert lines[-1].startswith("map: chunk 2: 60/100 trials (10 s; about 20 s left)")  # 20 trials in 10 s
    p.total = 80  # the plan shrinks
    assert p.total == 80 and p.bar.total == 80
    p.advance(20, "done: ")
    assert lines[-1].startswith("map: done: 80/80 trials") and lines[-1].endswith("about 0 s left)")
    p.close()


def test_the_runners_traced_program_is_stored_for_later_processes(scene, trials):
    """With the compilation cache on (the suite's), a sweep's runner goes through
    jvs.batch.exported: its traced program is a file in the cache's ``exported/`` folder."""
    from jvs.batch import exported

    if exported.cache_folder() is None or importlib.util.find_spec("flatbuffers") is None:
        pytest.skip("no compilation cache folder, or no flatbuffers for JAX's serialization")

    def stored():
        return {c.path for c in exported._MEMO.values() if isinstance(c, exported.Cached)}

    before = stored()
    cfg = dataclasses.replace(CFG, horizon=loop.Horizon(max_steps=7))  # a program of its own
    sweep.sweep(KinematicPlant(), scene, trials, cfg, block_size=3)
    new = stored() - before
    assert len(new) == 1 and os.path.isfile(new.pop())
