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
