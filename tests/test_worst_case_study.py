"""jvs.app.studies.worst_case, its checks before anything is built: the search's dtype by the
horizon, the refusal of a float64 search with JAX's x64 off (naming worst_case.dtype), and
which plants are searched through a proxy. The study itself runs in test_worst_case.py."""

from __future__ import annotations

import dataclasses

import jax
import pytest

from jvs.app import config as cfgmod
from jvs.app.studies import worst_case as study
from jvs.search import worst_case


def _cfg(max_steps: int, dtype: str = "auto", plant: str = "kinematic") -> cfgmod.Config:
    base = cfgmod.Config()
    return dataclasses.replace(
        base,
        loop=base.loop.with_horizon(max_steps),
        worst_case=dataclasses.replace(base.worst_case, dtype=dtype),
        plant=cfgmod.PlantConfig(kind=plant),
    )


def test_needs_x64_by_the_horizon_or_the_stated_dtype():
    n = worst_case.FLOAT64_FROM_STEPS
    assert not study.needs_x64(_cfg(n - 1)) and study.needs_x64(_cfg(n))
    assert not study.needs_x64(_cfg(10 * n, "float32")) and study.needs_x64(_cfg(5, "float64"))


def test_a_float64_search_with_x64_off_is_refused_naming_the_key():
    with jax.enable_x64(False):
        with pytest.raises(cfgmod.ConfigError) as e:
            study.worst_case_setup(_cfg(worst_case.FLOAT64_FROM_STEPS))
    msg = str(e.value)
    n = worst_case.FLOAT64_FROM_STEPS
    assert msg.startswith(f"worst_case.dtype: the search runs in float64 ('auto' at loop.horizon.max_steps={n})")
    assert "or set worst_case.dtype=float32" in msg


def test_only_the_mjx_plants_have_a_proxy():
    assert study.proxy_plant(_cfg(10), None) is None
    assert study.proxy_plant(_cfg(10, plant="arm"), None) is None
    assert study.PROXY_PLANTS["mjx_arm"] == {"kind": "arm"}


def test_the_configs_screen_starts_the_search_and_reruns_the_same(tmp_path):
    """``worst_case.screen_draws`` (with ``screen_batch``, ``screen_scales``): the search starts
    from a forward screen of that many draws and screens a batch beside each iteration; the
    screen runs a fixed number of batches, so the same config gives the same search."""
    import numpy as np

    def run(name):
        cfg = cfgmod.from_dict(
            dict(
                loop=dict(estimator="oracle", horizon=dict(max_steps=4)),
                worst_case=dict(
                    n_starts=2, iterations=2, replay_factor=1, screen_draws=8, screen_batch=4, screen_scales=2
                ),
                output=dict(figures=False, dir=str(tmp_path / name)),
            )
        )
        return study.worst_case_study(cfg).arrays["search.npz"]

    first, again = run("a"), run("b")
    assert first["screen_draws"].tolist() == [4, 8, 12, 16]  # 8 draws before the ascent, 4 beside each iteration
    assert np.all(np.diff(first["screen_best"]) >= 0) and first["history"].shape == (2, 2)
    assert set(first) == set(again)
    for k in first:
        np.testing.assert_array_equal(first[k], again[k], err_msg=k)
