"""jvs.app.studies.sweep, its pure parts: how many trials a sweep section asks for (and the key
that sets it), every trial's columns read back from the batch, the per-trial files, and the
outcome table."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from jvs import outcomes
from jvs.app import config as cfgmod
from jvs.app.studies import sweep as study
from jvs.batch import sampling
from jvs.loop import scenes

A_EST = np.array([[470.0, 2.0, 330.0], [0.0, 520.0, 250.0], [0.0, 0.0, 1.0]])


def _batch():
    trials = [
        scenes.make_trial(
            A_EST, (0.1, 0.0, 0.0), (0.0, 0.0, 0.05), (0.0, -0.2, 0.0), (0.0, 0.0, 0.0), 0.5, 3, dtype=jnp.float64
        ),
        scenes.make_trial(
            A_EST, (0.0, 0.0, -0.3), (0.03, -0.04, 0.0), (0.0, 0.0, 0.0), (0.01, 0.0, 0.0), 0.0, 4, dtype=jnp.float64
        ),
    ]
    return jax.tree.map(lambda *x: jnp.stack(x), *trials)


def test_n_trials_and_its_key():
    assert study.n_trials(cfgmod.Config(sweep=cfgmod.SweepConfig(n_trials=123))) == (123, "sweep.n_trials")
    grid = cfgmod.GridConfig(
        x=sampling.Axis("focal_scale", 0.8, 1.2, 3), y=sampling.Axis("r_tilde_deg", 0.0, 30.0, 4), per_cell=5
    )
    assert study.n_trials(cfgmod.Config(sweep=cfgmod.SweepConfig(n_trials=123, grid=grid))) == (
        60,
        "sweep.grid.per_cell",
    )


def test_trial_columns_read_the_batch_back():
    c = study.trial_columns(_batch())
    np.testing.assert_array_equal(c["a_est"], np.broadcast_to(A_EST, (2, 3, 3)))
    np.testing.assert_allclose(c["start_rotvec_deg"], np.rad2deg([[0.1, 0.0, 0.0], [0.0, 0.0, -0.3]]), atol=1e-12)
    np.testing.assert_allclose(c["start_rot_axis"], [[1.0, 0.0, 0.0], [0.0, 0.0, -1.0]], atol=1e-12)
    np.testing.assert_allclose(c["r_tilde_rotvec_deg"], np.rad2deg([[0.0, -0.2, 0.0], [0.0, 0.0, 0.0]]), atol=1e-12)
    np.testing.assert_array_equal(c["r_tilde_axis"][1], [0.0, 0.0, 0.0])  # no rotation: no axis
    np.testing.assert_allclose(c["start_trans_dir"], [[0.0, 0.0, 1.0], [0.6, -0.8, 0.0]])
    np.testing.assert_array_equal(c["t_tilde_dir"], [[0.0, 0.0, 0.0], [1.0, 0.0, 0.0]])
    np.testing.assert_array_equal(c["noise_px"], [0.5, 0.0])
    np.testing.assert_array_equal(c["key"], np.stack([jax.random.PRNGKey(3), jax.random.PRNGKey(4)]).astype(np.uint32))
    assert c["key"].dtype == np.uint32


def test_trial_files_one_row_per_trial():
    metrics = dict(outcome=np.array([outcomes.CONVERGED, outcomes.TIMEOUT]), steps=np.array([40, 600]))
    files = study.trial_files(metrics, {"focal_scale_x": np.array([0.9, 1.1])}, _batch(), name="set1")
    npz, csv = files["arrays"]["set1.npz"], files["tables"]["set1.csv"]
    assert list(npz["outcome_names"]) == list(outcomes.NAMES)
    np.testing.assert_array_equal(npz["param_focal_scale_x"], [0.9, 1.1])
    assert npz["a_est"].shape == (2, 3, 3)
    np.testing.assert_array_equal(csv["trial"], [0, 1])
    assert list(csv["outcome_label"]) == [outcomes.NAMES[outcomes.CONVERGED], outcomes.NAMES[outcomes.TIMEOUT]]
    np.testing.assert_array_equal(csv["a_est_01"], [2.0, 2.0])  # a matrix: one column per entry
    np.testing.assert_array_equal(csv["key_1"], npz["key"][:, 1])  # a pair: columns 0 and 1
    np.testing.assert_allclose(csv["start_trans_m_y"], [0.0, -0.04])  # a 3-vector: x, y, z
    assert all(np.ndim(v) == 1 and len(v) == 2 for v in csv.values())


def test_outcome_rows_split_the_first_image_from_transit():
    codes = np.array(
        [outcomes.CONVERGED, outcomes.CONVERGED, outcomes.UNREACHABLE, outcomes.TIMEOUT, outcomes.UNREACHABLE]
    )
    steps = np.array([30, 45, 0, 600, 12])
    rows, split = study.outcome_rows(codes, steps)
    names = outcomes.NAMES
    assert rows[:2] == ["| outcome | at step 0 | in transit | total |", "|---|---|---|---|"]
    assert f"| {names[outcomes.UNREACHABLE]} | 1 | 1 | 2 |" in rows
    assert f"| {names[outcomes.CONVERGED]} | 0 | 2 | 2 |" in rows and len(rows) == 5
    assert split[names[outcomes.TIMEOUT]] == dict(at_step_0=0, in_transit=1)


def test_check_size_counts_the_bytes_of_drawn_trials(monkeypatch):
    """The size check reads the per-trial bytes from the shapes of two trials (nothing drawn): the
    bytes of two trials that :func:`jvs.batch.sampling.sample` does draw, parameters included."""
    import pytest

    from jvs import loop
    from jvs.app import factory
    from jvs.batch import sweep as sweep_mod

    dist = sampling.TrialDistribution(noise_px=0.5, r_tilde_deg=(0.0, 30.0))
    cfg = cfgmod.Config(sweep=cfgmod.SweepConfig(n_trials=1000, seed=4, distribution=dist))
    setup = factory.Setup(scene=loop.default_scene(), plant=None, gains=None, loop=None)
    trials, params = sampling.sample(dist, setup.scene, 2, seed=4)
    per = sum(np.asarray(x).nbytes for x in jax.tree.leaves(trials)) / 2 + sum(v.nbytes for v in params.values()) / 2
    each = study.DRAW_FACTOR * per + study.PER_TRIAL_OUTPUT_BYTES
    monkeypatch.setattr(sweep_mod, "free_bytes", lambda device=None: int(1000 * each) - 1)
    monkeypatch.setattr(sweep_mod, "host_free_bytes", lambda: None)
    with pytest.raises(cfgmod.ConfigError, match=rf"^sweep.n_trials: 1000 trials need .* \({each:.0f} bytes each\)"):
        study.check_size(cfg, setup)
    monkeypatch.setattr(sweep_mod, "free_bytes", lambda device=None: int(1000 * each) + 1)
    study.check_size(cfg, setup)  # fits: no error


def test_draws_are_the_sampled_trials_and_trace_to_their_shapes():
    """:func:`jvs.batch.sampling.draws` is what ``sample`` returns (bitwise), as JAX arrays, and
    ``jax.eval_shape`` of it gives the same shapes and dtypes."""
    from jvs import loop

    dist = sampling.TrialDistribution(focal_scale_x=(0.5, 2.0), noise_px=0.5, r_tilde_deg=(0.0, 30.0))
    scene = loop.default_scene()
    trials, params = sampling.sample(dist, scene, 5, seed=2)
    drawn, scalars = sampling.draws(dist, scene, 5, seed=2)
    shapes = jax.eval_shape(lambda: sampling.draws(dist, scene, 5, seed=2))
    assert list(scalars) == list(params) == list(sampling.PARAMS)
    for a, b, s in zip(jax.tree.leaves((trials, params)), jax.tree.leaves((drawn, scalars)), jax.tree.leaves(shapes)):
        assert isinstance(b, jax.Array) and np.asarray(a).tobytes() == np.asarray(b).tobytes()
        assert (s.shape, s.dtype) == (np.shape(a), np.asarray(a).dtype)


def test_import_in_background_loads_modules_and_keeps_failures_quiet():
    import sys

    thread = study.import_in_background(["jvs.app.plotting", "jvs_no_such_module"])
    thread.join(timeout=120)
    assert not thread.is_alive() and "jvs.app.plotting" in sys.modules and "jvs_no_such_module" not in sys.modules
