"""jvs.app.studies.design and jvs.app.studies.sensitivity, their pure parts: the design settings
of a config (a bad value named by its config key) and the sensitivity grid's points."""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np
import pytest

from jvs.app import config as cfgmod
from jvs.app.studies import design, sensitivity
from jvs.search import worst_case


def test_design_settings_of_the_section():
    s = design.design_settings(cfgmod.DesignConfig(alpha=0.5, iterations=12, learning_rate=0.05))
    assert (s.cvar_alpha, s.iterations, s.learning_rate) == (0.5, 12, 0.05)


def test_design_settings_name_the_config_key():
    # the section accepts any number > 0; the search needs an integer count of steps
    with pytest.raises(cfgmod.ConfigError, match=r"^design.iterations: iterations must be an integer ≥ 1, got 2.5$"):
        design.design_settings(cfgmod.DesignConfig(iterations=2.5))


def test_box_half_widths_in_params_order():
    wc = worst_case.SearchSettings()
    half = sensitivity.box_half_widths(wc, jnp.float64)
    b = wc.bounds
    expected = [b.log_focal, b.log_focal, b.skew_px, b.pp_px, b.pp_px, *[b.r_tilde_rad] * 3, b.t_tilde_m, b.t_tilde_m]
    assert half.dtype == np.float64 and half.shape == (len(worst_case.PARAMS),)
    np.testing.assert_allclose(half, expected)
    np.testing.assert_allclose(sensitivity.box_half_widths(wc, jnp.float32), expected, rtol=1e-7)  # computed in float32


def test_grid_points_span_the_box_around_the_point():
    at = np.arange(10.0)
    half = np.full(10, 2.0)
    half[3] = 4.0
    xs, ys, pts = sensitivity.grid_points(at, half, i=1, j=3, points=3, scale=0.5)
    np.testing.assert_array_equal(xs, [-1.0, 0.0, 1.0])  # ±scale · half[i]
    np.testing.assert_array_equal(ys, [-2.0, 0.0, 2.0])
    assert pts.shape == (9, 10)
    np.testing.assert_array_equal(pts[:, 1], np.repeat(xs, 3))  # x slow
    np.testing.assert_array_equal(pts[:, 3], np.tile(ys, 3))  # y fast
    others = [k for k in range(10) if k not in (1, 3)]
    np.testing.assert_array_equal(pts[:, others], np.tile(at[others], (9, 1)))  # the rest stays at the point
    assert not np.shares_memory(pts, at)
