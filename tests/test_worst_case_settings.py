"""The worst-case studies' settings: the ``worst_case:`` config section is
:class:`jvs.search.worst_case.SearchSettings`, and the one draw inside Theorem 1's set."""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jvs import loop
from jvs.app import config as cfgmod
from jvs.search import design, worst_case

F64 = jnp.float64


def test_the_config_section_is_search_settings():
    cfg = cfgmod.from_dict({"worst_case": {"n_starts": 3, "dtype": "float64", "bounds": {"pp_px": 20.0}}})
    assert cfg.worst_case == worst_case.SearchSettings(
        n_starts=3, dtype="float64", bounds=worst_case.Bounds(pp_px=20.0)
    )
    assert cfgmod.from_dict({}).worst_case == worst_case.SearchSettings()  # one set of defaults
    assert cfg.worst_case.dtype_for(10) == jnp.float64
    assert worst_case.SearchSettings().dtype_for(worst_case.FLOAT64_FROM_STEPS - 1) == jnp.float32
    # the seed-, step- and replay-free key of the compiled step
    a = worst_case.SearchSettings(learning_rate=0.1, replay_factor=3, screen_draws=64, screen_scales=4, proxy=True)
    b = worst_case.SearchSettings(dtype="float32")
    assert worst_case.trace_key(a) == worst_case.trace_key(b)


@pytest.mark.parametrize(
    "section, key, fragment",
    [
        ({"n_starts": 0}, "worst_case.n_starts", "integer ≥ 1"),
        ({"dtype": "float16"}, "worst_case.dtype", "one of"),
        ({"replay_factor": 0}, "worst_case.replay_factor", "integer ≥ 1"),
        ({"margin_floor": 1.5}, "worst_case.margin_floor", "[0, 1)"),
        ({"bounds": {"pp_px": -1.0}}, "worst_case.bounds.pp_px", "≥ 0"),
        ({"starts": 4}, "worst_case.starts", "unknown key"),
        ({"screen_draws": -1}, "worst_case.screen_draws", "integer ≥ 0"),
        ({"screen_scales": 0}, "worst_case.screen_scales", "integer ≥ 1"),
        ({"proxy": 1}, "worst_case.proxy", "true or false"),
    ],
)
def test_bad_values_name_the_key(section, key, fragment):
    with pytest.raises(cfgmod.ConfigError) as info:
        cfgmod.from_dict({"worst_case": section})
    assert str(info.value).startswith(key) and fragment in str(info.value), str(info.value)


def test_draw_in_set_keeps_the_band_and_is_the_designs_draw():
    scene = loop.default_scene(F64)
    a = scene.camera.a
    s = worst_case.SearchSettings(margin_floor=0.05)
    margins = jax.jit(jax.vmap(lambda z: worst_case.margin_of(z, a)))
    key = jax.random.PRNGKey(4)
    z, key2 = worst_case.draw_in_set(key, 64, a, s)  # rounds of 8 · 64 = 512: one compiled draw below
    assert z.shape == (64, 10) and np.all(np.asarray(margins(z)) > 0.05)
    assert np.all(np.abs(np.asarray(z)) <= np.asarray(s.bounds.half_widths(F64)))
    assert not np.array_equal(np.asarray(key2), np.asarray(key))  # a key to draw on
    np.testing.assert_array_equal(np.asarray(design.draw_calibrations(key, 64, scene, s)), np.asarray(z))
    half, _ = worst_case.draw_in_set(key, 64, a, s, scale=0.5)
    assert np.all(np.abs(np.asarray(half)) <= 0.5 * np.asarray(s.bounds.half_widths(F64)) + 1e-15)
    band, _ = worst_case.draw_in_set(key, 64, a, s, band=(0.0, 0.1))
    mb = np.asarray(margins(band))
    assert np.all((mb > 0.0) & (mb < 0.1))
    with pytest.raises(ValueError, match="could not draw"):
        worst_case.draw_in_set(key, 64, a, s, band=(2.0, 3.0), max_rounds=2)  # margins ≤ 1: never
    with pytest.raises(ValueError, match="scale"):
        worst_case.draw_in_set(key, 5, a, s, scale=0.0)


def test_calibration_of_is_samplings_parameterisation():
    """A search point and the sweep's draw of the same error give the same calibration."""
    from jvs.batch import sampling

    scene = loop.default_scene(F64)
    a = scene.camera.a
    z = jnp.asarray([np.log(1.3), np.log(0.8), 2.0, 10.0, -4.0, 0.1, -0.2, 0.05, 0.01, -0.02], F64)
    cal = jax.jit(worst_case.calibration_of)(z, a)
    angle = float(jnp.linalg.norm(z[5:8]))
    scalars = dict(
        focal_scale_x=jnp.asarray(1.3, F64),
        focal_scale_y=jnp.asarray(0.8, F64),
        skew_px=jnp.asarray(2.0, F64),
        pp_offset_px=jnp.hypot(10.0, -4.0),
        pp_dir_deg=jnp.rad2deg(jnp.arctan2(-4.0, 10.0)),
        r_tilde_deg=jnp.asarray(np.rad2deg(angle), F64),
        t_tilde_mm=jnp.asarray(1e3 * np.hypot(0.01, -0.02), F64),
        start_rot_deg=jnp.asarray(0.0, F64),
        start_trans_mm=jnp.asarray(0.0, F64),
        noise_px=jnp.asarray(0.0, F64),
    )
    t_dir = jnp.asarray([0.01, -0.02, 0.0], F64) / np.hypot(0.01, -0.02)
    vectors = dict(r_tilde_axis=z[5:8] / angle, t_tilde_dir=t_dir, start_rot_axis=t_dir, start_trans_dir=t_dir)
    trial = jax.jit(sampling.build_trial, static_argnums=4)(a, scalars, vectors, jax.random.PRNGKey(0), None)
    for f in dataclasses.fields(cal):
        np.testing.assert_allclose(getattr(trial.calibration, f.name), getattr(cal, f.name), rtol=1e-12, atol=1e-12)
