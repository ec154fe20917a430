"""Tests of jvs.batch.sampling and jvs.batch.sweep: reproducible draws, chunking, sharding, resume, statistics.

Every sweep here uses the oracle estimator, ``max_steps=40`` and N = 24 in float32, and only two
compiled shapes (chunk 24 and chunk 10), so the whole file stays well under two minutes.
"""

from __future__ import annotations

import functools
import os
import subprocess
import sys
import textwrap

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jvs import loop, outcomes
from jvs.batch import metrics as metrics_mod
from jvs.batch import sampling, summary
from jvs.batch import sweep as sw
from jvs.control import stability, stopping
from jvs.plants.kinematic import KinematicPlant

N = 24
#: trials per compiled call in these tests (small: CPU)
BLOCK = 8
_sweep = functools.partial(sw.sweep, block_size=BLOCK)
CFG = loop.Loop(estimator="oracle", horizon=loop.Horizon(max_steps=40))
DIST = sampling.TrialDistribution(
    focal_scale_x=(0.7, 1.4),
    pp_offset_px=(0.0, 40.0),
    r_tilde_deg=(0.0, 120.0),
    t_tilde_mm=(0.0, 50.0),
    start_rot_deg=(2.0, 8.0),
    start_trans_mm=(5.0, 30.0),
)


@pytest.fixture(scope="module")
def scene():
    return loop.default_scene(dtype=jnp.float32)


@pytest.fixture(scope="module")
def batch(scene):
    return sampling.sample(DIST, scene, N, seed=3)


@pytest.fixture(scope="module")
def reference(scene, batch):
    """The uninterrupted, unchunked sweep (one chunk of 24)."""
    return _sweep(KinematicPlant(), scene, batch[0], CFG, chunk_size=N, progress=False)


def _assert_same(a, b):
    assert set(a) == set(b) == set(metrics_mod.METRICS)
    for k in metrics_mod.METRICS:
        np.testing.assert_array_equal(a[k], b[k], err_msg=k)


# --------------------------------------------------------------------------- sampling


def test_sampling_reproducible_by_seed(scene):
    t1, p1 = sampling.sample(DIST, scene, 16, seed=7)
    t2, p2 = sampling.sample(DIST, scene, 16, seed=7)
    t3, _ = sampling.sample(DIST, scene, 16, seed=8)
    t4, p4 = sampling.sample(DIST, scene, 5, seed=7)  # trial i does not depend on n
    for a, b, _c, d in zip(*(jax.tree.leaves(t) for t in (t1, t2, t3, t4))):
        np.testing.assert_array_equal(a, b)
        np.testing.assert_array_equal(np.asarray(a)[:5], d)
    assert not np.array_equal(t1.calibration.a_est, t3.calibration.a_est)
    for k in sampling.PARAMS:
        np.testing.assert_array_equal(p1[k], p2[k])
        np.testing.assert_array_equal(p1[k][:5], p4[k])
    assert all(np.shape(leaf)[0] == 16 for leaf in jax.tree.leaves(t1))


def test_sampled_calibration_matches_parameters(scene):
    trials, p = sampling.sample(DIST.with_(focal_scale_y=(0.5, 2.0), skew_px=(-3.0, 3.0)), scene, 16, seed=1)
    a = np.asarray(scene.camera.a, np.float64)
    a_est = np.asarray(trials.calibration.a_est, np.float64)
    np.testing.assert_allclose(a_est[:, 0, 0], a[0, 0] * p["focal_scale_x"], rtol=1e-6)
    np.testing.assert_allclose(a_est[:, 1, 1], a[1, 1] * p["focal_scale_y"], rtol=1e-6)
    np.testing.assert_allclose(a_est[:, 0, 1], p["skew_px"], atol=1e-5)
    off = np.hypot(a_est[:, 0, 2] - a[0, 2], a_est[:, 1, 2] - a[1, 2])
    np.testing.assert_allclose(off, p["pp_offset_px"], atol=1e-3)
    ang = np.degrees(
        np.arccos(np.clip((np.trace(np.asarray(trials.calibration.r_tilde), axis1=1, axis2=2) - 1) / 2, -1, 1))
    )
    np.testing.assert_allclose(ang, p["r_tilde_deg"], atol=0.05)
    np.testing.assert_allclose(np.linalg.norm(trials.calibration.t_tilde, axis=1) * 1e3, p["t_tilde_mm"], rtol=1e-5)
    np.testing.assert_allclose(np.linalg.norm(trials.start.trans, axis=1) * 1e3, p["start_trans_mm"], rtol=1e-5)


def test_grid_layout_and_margin_of_pure_rotation(scene):
    """With exact intrinsics, λmin(sym R̃) = cos θ̃: the margin is zero at 90° exactly."""
    x = sampling.Axis("r_tilde_deg", 0.0, 180.0, 5)
    y = sampling.Axis("focal_scale", 1.0, 1.0, 1)
    trials, p = sampling.grid(sampling.TrialDistribution(), scene, x, y, per_cell=3, seed=0)
    np.testing.assert_array_equal(p["grid_ix"], np.repeat(np.arange(5), 3))
    np.testing.assert_array_equal(p["grid_iy"], np.zeros(15, int))
    np.testing.assert_allclose(p["r_tilde_deg"], np.repeat(x.values, 3), atol=1e-5)
    margin = jax.vmap(stability.theorem1_margin, in_axes=(None, 0, 0))(
        scene.camera.a, trials.calibration.a_est, trials.calibration.r_tilde
    )
    np.testing.assert_allclose(margin, np.cos(np.radians(p["r_tilde_deg"])), atol=1e-5)


@pytest.mark.parametrize(
    "make, field",
    [
        (lambda: sampling.Range(2.0, 1.0), "low"),
        (lambda: sampling.Range(float("nan"), 1.0), "low"),
        (lambda: sampling.TrialDistribution(focal_scale_x=(0.0, 1.0)), "focal_scale_x"),
        (lambda: sampling.TrialDistribution(focal_scale_y=-1.0), "focal_scale_y"),
        (lambda: sampling.TrialDistribution(r_tilde_deg=(0.0, 200.0)), "r_tilde_deg"),
        (lambda: sampling.TrialDistribution(noise_px=-0.1), "noise_px"),
        (lambda: sampling.TrialDistribution(r_tilde_axis=(0.0, 0.0, 0.0)), "r_tilde_axis"),
        (lambda: sampling.TrialDistribution(start_trans_mm="far"), "start_trans_mm"),
        (lambda: sampling.Axis("focal", 0.5, 2.0, 4), "name"),
        (lambda: sampling.Axis("noise_px", 0.0, 1.0, 0), "n"),
    ],
)
def test_bad_distribution_raises_naming_field(make, field):
    with pytest.raises(ValueError, match=field):
        make()


def test_bad_sample_and_sweep_inputs_raise_naming_field(scene, batch):
    with pytest.raises(ValueError, match="n must"):
        sampling.sample(DIST, scene, 0)
    with pytest.raises(ValueError, match="seed"):
        sampling.sample(DIST, scene, 4, seed=-1)
    with pytest.raises(ValueError, match="focal_scale_x"):
        sampling.sample(DIST, scene, 2, overrides={"focal_scale": [1.0, -1.0]})
    with pytest.raises(ValueError, match="unknown parameter 'bogus'"):
        sampling.sample(DIST, scene, 2, overrides={"bogus": [1.0, 1.0]})
    ax = sampling.Axis("focal_scale", 0.5, 2.0, 2)
    with pytest.raises(ValueError, match="different parameters"):
        sampling.grid(DIST, scene, ax, sampling.Axis("focal_scale_x", 0.5, 2.0, 2), 1)
    trials = batch[0]
    with pytest.raises(ValueError, match="chunk_size"):
        _sweep(KinematicPlant(), scene, trials, CFG, chunk_size=0, progress=False)
    with pytest.raises(ValueError, match="save.trajectory"):
        _sweep(KinematicPlant(), scene, trials, loop.Loop(save=loop.SaveAt(trajectory=True)), progress=False)
    with pytest.raises(ValueError, match="cfg"):
        _sweep(KinematicPlant(), scene, trials, "oracle", progress=False)
    ragged = jax.tree.map(lambda x: x, trials)
    ragged = type(trials)(**{**vars(ragged), "noise_px": jnp.zeros(N + 1, jnp.float32)})
    with pytest.raises(ValueError, match="leading batch axis"):
        _sweep(KinematicPlant(), scene, ragged, CFG, progress=False)


# --------------------------------------------------------------------------- sweep


def test_reference_is_plausible(reference):
    assert reference["outcome"].shape == (N,)
    assert set(np.unique(reference["outcome"])) <= set(range(len(outcomes.NAMES)))
    assert np.all(reference["steps"] <= CFG.max_steps)
    assert np.all(np.isfinite(reference["margin"]))


def test_chunked_equals_unchunked(scene, batch, reference):
    chunked = _sweep(KinematicPlant(), scene, batch[0], CFG, chunk_size=10, progress=False)
    _assert_same(chunked, reference)


def test_resume_after_interruption_equals_uninterrupted(scene, batch, reference, tmp_path):
    out = str(tmp_path / "run")
    seen = []

    def stop_after_two(i, data):
        seen.append(i)
        if i == 1:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        _sweep(
            KinematicPlant(), scene, batch[0], CFG, chunk_size=10, out_dir=out, progress=False, on_chunk=stop_after_two
        )
    names = sorted(os.listdir(out))
    assert names == ["chunk_00000.npz", "chunk_00001.npz", "manifest.json"], names  # no partial file

    resumed_seen = []
    resumed = _sweep(
        KinematicPlant(),
        scene,
        batch[0],
        CFG,
        chunk_size=10,
        out_dir=out,
        progress=False,
        on_chunk=lambda i, d: resumed_seen.append(i),
    )
    assert resumed_seen == [2]  # only the missing chunk ran
    _assert_same(resumed, reference)

    # A deleted chunk and a stale temporary file: recomputed and removed, same answer.
    os.remove(os.path.join(out, "metrics.npz"))
    os.remove(os.path.join(out, "chunk_00001.npz"))
    with open(os.path.join(out, "chunk_00002.npz.tmp.999"), "wb") as fh:
        fh.write(b"half a file")
    again_seen = []
    again = _sweep(
        KinematicPlant(),
        scene,
        batch[0],
        CFG,
        chunk_size=10,
        out_dir=out,
        progress=False,
        on_chunk=lambda i, d: again_seen.append(i),
    )
    assert again_seen == [1]
    assert not any(".tmp." in n for n in os.listdir(out))
    _assert_same(again, reference)

    # Different inputs or chunking into the same folder: refused before anything runs.
    other = sampling.sample(DIST, scene, N, seed=4)[0]
    with pytest.raises(ValueError, match="inputs_hash"):
        _sweep(KinematicPlant(), scene, other, CFG, chunk_size=10, out_dir=out, progress=False)
    with pytest.raises(ValueError, match="chunk_size"):
        _sweep(KinematicPlant(), scene, batch[0], CFG, chunk_size=12, out_dir=out, progress=False)
    with pytest.raises(ValueError, match="inputs_hash"):
        _sweep(
            KinematicPlant(),
            scene,
            batch[0],
            loop.Loop(estimator="oracle", horizon=loop.Horizon(max_steps=41)),
            chunk_size=10,
            out_dir=out,
            progress=False,
        )


_SHARDED = textwrap.dedent(
    """
    import jax, jax.numpy as jnp, numpy as np
    assert len(jax.devices()) == 4, jax.devices()
    from jvs import loop
    from jvs.batch import execution, sampling, sweep as sw
    from jvs.batch.metrics import METRICS
    from jvs.plants.kinematic import KinematicPlant
    scene = loop.default_scene(dtype=jnp.float32)
    dist = sampling.TrialDistribution(focal_scale_x=(0.7, 1.4), r_tilde_deg=(0.0, 120.0),
                                      start_rot_deg=(2.0, 8.0), start_trans_mm=(5.0, 30.0))
    trials, _ = sampling.sample(dist, scene, 22, seed=5)
    cfg = loop.Loop(estimator="oracle", horizon=loop.Horizon(max_steps=40))
    many = sw.sweep(KinematicPlant(), scene, trials, cfg, chunk_size=10, block_size=3, progress=False)  # 4 x 3
    one = sw.sweep(KinematicPlant(), scene, trials, cfg, chunk_size=10, block_size=3,
                   execution=execution.InProcess(tuple(jax.devices()[:1])))
    for k in METRICS:
        np.testing.assert_array_equal(many[k], one[k], err_msg=k)
    print("SHARDED_OK", np.bincount(many["outcome"]).tolist())
    """
)


def test_sharded_over_four_devices_equals_single_device():
    # four host devices, on top of the suite's own XLA flags (its cheaper backend optimisation)
    flags = f"{os.environ.get('XLA_FLAGS', '')} --xla_force_host_platform_device_count=4".strip()
    env = dict(os.environ, XLA_FLAGS=flags, JAX_PLATFORMS="cpu")
    res = subprocess.run([sys.executable, "-c", _SHARDED], env=env, capture_output=True, text=True, timeout=300)
    assert res.returncode == 0, res.stderr[-3000:]
    assert "SHARDED_OK" in res.stdout


# --------------------------------------------------------------------------- statistics


def test_cell_summary_hand_checked():
    m = dict(
        outcome=np.array([0, 0, 1, 2, 0, 3]),
        steps=np.array([10, 30, 40, 0, 7, 5]),
        rot_err_deg=np.array([0.1, 0.3, 9.0, 9.0, 0.2, 9.0]),
        trans_err_mm=np.array([1.0, 3.0, 90.0, 90.0, 2.0, 90.0]),
        d_final=np.zeros(6),
        lyap_rate_max=np.array([-1.0, 0.5, 1.0, -1.0, -1.0, -1.0]),
        lyap_rate_min=np.full(6, -2.0),
        margin=np.array([0.5, 0.4, -0.1, 0.2, -0.3, -0.5]),
        gamma_bound=np.zeros(6),
    )
    s = summary.cell_summary(m, np.array([0, 0, 0, 0, 2, 2]), 3)
    np.testing.assert_array_equal(s["n"], [4, 0, 2])
    np.testing.assert_allclose(s["convergence_rate"], [0.5, np.nan, 0.5])
    # Wilson 95 % of 2/4 and 1/2: centre (p + z²/2n)/(1 + z²/n) = 0.5, half-widths 0.3500 and 0.4055
    np.testing.assert_allclose(s["convergence_low"], [0.1500, np.nan, 0.0945], atol=1e-4)
    np.testing.assert_allclose(s["convergence_high"], [0.8500, np.nan, 0.9055], atol=1e-4)
    np.testing.assert_allclose(s["median_steps"], [20.0, np.nan, 7.0])
    np.testing.assert_allclose(s["median_rot_err_deg"], [0.2, np.nan, 0.2])
    np.testing.assert_allclose(s["median_trans_err_mm"], [2.0, np.nan, 2.0])
    np.testing.assert_allclose(s["median_margin"], [0.3, np.nan, -0.4])
    np.testing.assert_allclose(s["median_rot_err_all_deg"], [4.65, np.nan, 4.6])
    np.testing.assert_allclose(s["median_trans_err_all_mm"], [46.5, np.nan, 46.0])
    np.testing.assert_allclose(s["pd_fraction"], [0.75, np.nan, 0.0])
    np.testing.assert_allclose(s["lyap_increase_fraction"], [0.5, np.nan, 0.0])
    np.testing.assert_array_equal(s["counts"][0], [2, 1, 1] + [0] * (len(outcomes.NAMES) - 3))
    np.testing.assert_array_equal(s["counts"][2], [1, 0, 0, 1] + [0] * (len(outcomes.NAMES) - 4))
    with pytest.raises(ValueError, match="cell"):
        summary.cell_summary(m, np.array([0, 0, 0, 0, 2, 3]), 3)
    rows = summary.failures(m)
    assert [r["index"] for r in rows] == [2, 3, 5]
    assert [r["outcome"] for r in rows] == ["timeout", "feature_lost", "degenerate"]


def test_tiny_sweep_statistics_hand_checked(scene):
    """Zero displacement converges at step 0; R̃ of 0° has margin 1 and of 180° margin −1."""
    dist = sampling.TrialDistribution(start_rot_deg=0.0, start_trans_mm=0.0)
    x = sampling.Axis("r_tilde_deg", 0.0, 180.0, 2)
    y = sampling.Axis("noise_px", 0.0, 0.0, 1)
    trials, p = sampling.grid(dist, scene, x, y, per_cell=N // 2, seed=0)  # N trials: shape reused
    m = _sweep(KinematicPlant(), scene, trials, CFG, chunk_size=N, progress=False)
    g = summary.grid_summary(m, p)
    np.testing.assert_array_equal(g["x"], [0.0, 180.0])
    np.testing.assert_array_equal(g["n"], [[N // 2, N // 2]])
    np.testing.assert_array_equal(g["convergence_rate"], [[1.0, 1.0]])
    np.testing.assert_array_equal(g["median_steps"], [[0.0, 0.0]])
    np.testing.assert_allclose(g["median_margin"], [[1.0, -1.0]], atol=1e-5)
    np.testing.assert_array_equal(g["pd_fraction"], [[1.0, 0.0]])
    assert g["counts"].shape == (1, 2, len(outcomes.NAMES))
    np.testing.assert_array_equal(g["counts"][0, :, outcomes.CONVERGED], [N // 2, N // 2])


def test_plotting_writes_pngs(reference, batch, tmp_path):
    from jvs.app import plotting

    p = batch[1]
    cell = (p["r_tilde_deg"] > 60).astype(int) * 2 + (p["focal_scale_x"] > 1.0).astype(int)
    params = dict(
        p,
        grid_ix=cell % 2,
        grid_iy=cell // 2,
        grid_x=np.where(cell % 2, 1.2, 0.9),
        grid_y=np.where(cell // 2, 90.0, 30.0),
    )
    g = summary.grid_summary(reference, params)
    path = plotting.heatmaps(g, "focal scale", "R̃ angle (deg)", str(tmp_path / "map.png"), title="t")
    assert os.path.getsize(path) > 1000
    path = plotting.margin_scatter({"oracle": reference}, str(tmp_path / "scatter.png"))
    assert os.path.getsize(path) > 1000


def test_grid_on_focal_scale_x_keeps_y_tied():
    scene = loop.default_scene()
    dist = sampling.TrialDistribution(focal_scale_x=(0.5, 2.0))  # focal_scale_y None: tied to x
    trials, params = sampling.grid(
        dist, scene, sampling.Axis("focal_scale_x", 0.5, 2.0, 3), sampling.Axis("skew_px", 0.0, 0.0, 1), per_cell=2
    )
    a = np.asarray(trials.calibration.a_est)
    np.testing.assert_allclose(a[:, 1, 1] / a[:, 0, 0], 1.0, rtol=1e-6)
    np.testing.assert_allclose(params["focal_scale_y"], params["focal_scale_x"])


def test_results_do_not_depend_on_chunk_size_vanishing(scene):
    """The docs' promise: a trial's result is bitwise independent of chunk_size (every compiled
    call runs one fixed block), here with the image-only estimator, noise and early exit."""
    dist = sampling.TrialDistribution(
        focal_scale_x=(0.7, 1.4),
        r_tilde_deg=(0.0, 40.0),
        noise_px=(0.0, 0.3),
        start_rot_deg=(2.0, 8.0),
        start_trans_mm=(5.0, 30.0),
    )
    trials, _ = sampling.sample(dist, scene, 13, seed=11)
    cfg = loop.Loop(
        estimator="vanishing",
        stop=stopping.PoseStop(d_px=15.0, theta_deg=180.0),
        horizon=loop.Horizon(max_steps=60),
        rollout=loop.EarlyExit(),
    )
    runs = [_sweep(KinematicPlant(), scene, trials, cfg, chunk_size=c, progress=False) for c in (3, 5, 13)]
    assert len(set(runs[0]["steps"].tolist())) > 1  # trials that stop at different steps
    for other in runs[1:]:
        for k in metrics_mod.METRICS:
            np.testing.assert_array_equal(other[k], runs[0][k], err_msg=k)
