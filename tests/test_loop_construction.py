"""A :class:`jvs.loop.Loop` whose parts cannot work together is refused when it is built, with a
``ValueError`` that starts with the field's name and says why; every recipe, shipped config and
certificate candidate still builds."""

from __future__ import annotations

import dataclasses
import glob
import os

import jax.numpy as jnp
import pytest

from jvs import loop
from jvs.app import config as cfgmod
from jvs.control import dwell, stopping
from jvs.control import laws as control
from jvs.loop import recipes
from jvs.loop.types import reads_estimate
from jvs.vision import epipolar, filtering

CONFIGS = os.path.join(os.path.dirname(__file__), "..", "configs")
#: the registered laws that run no pose estimator (est is the placeholder)
BLIND_LAWS = [name for name, law in control.LAWS.items() if not law.needs_estimate]
#: the registered estimators that read the true pose
TRUTH_ESTIMATORS = [name for name, est in epipolar.ESTIMATORS.items() if est.reads_truth]


def refused(field: str, reason: str, **fields):
    """Build ``Loop(**fields)`` and check it is refused naming ``field`` first, with ``reason``."""
    with pytest.raises(ValueError, match=rf"^{field} must be .*{reason}") as info:
        loop.Loop(**fields)
    return str(info.value)


def test_the_registries_hold_the_combinations_refused_below():
    assert BLIND_LAWS and "ibvs" in BLIND_LAWS and TRUTH_ESTIMATORS == ["oracle"]


def test_an_unknown_estimator():
    assert "vanishing" in refused("estimator", "one of", estimator="vanishingg")


def test_an_unknown_law():
    assert "taylor_ostrowski" in refused("law", "one of", law="taylor")


def test_a_smoother_with_an_endgame():
    refused("smoother", "with an endgame", smoother=filtering.TemporalFilter(0.5), endgame=dwell.LookAndMove())


@pytest.mark.parametrize("law", BLIND_LAWS)
def test_a_smoother_with_a_law_that_runs_no_estimator(law):
    msg = refused("smoother", "runs no pose estimator", law=law, smoother=filtering.TemporalFilter(0.5))
    assert repr(law) in msg


@pytest.mark.parametrize("estimator", TRUTH_ESTIMATORS)
def test_a_smoother_with_an_estimator_that_reads_the_truth(estimator):
    msg = refused("smoother", "reads the truth", estimator=estimator, smoother=filtering.TemporalFilter(0.5))
    assert repr(estimator) in msg


@pytest.mark.parametrize("rule", [stopping.PoseStop(), stopping.NoiseAwareStop()], ids=lambda r: type(r).__name__)
@pytest.mark.parametrize("law", BLIND_LAWS)
def test_a_stop_rule_on_the_estimate_with_a_law_that_runs_no_estimator(law, rule):
    assert repr(law) in refused("stop", "reads no pose estimate", law=law, stop=rule)


def test_the_refused_rule_would_stop_at_once_on_the_placeholder_estimate():
    # what the loop hands a law that runs no estimator: d(T) = 0, θ̂ = 0, so the d(T) rule holds
    est = control.no_estimate(jnp.float64)
    thr = stopping.StopThresholds(jnp.float64(1.0), jnp.deg2rad(jnp.float64(0.5)), jnp.float64(0.0))
    holds, residual = stopping.PoseStop().check(thr, None, None, est)
    assert bool(holds) and float(residual) == 0.0


def test_a_law_whose_own_rule_reads_the_estimate_it_does_not_run(monkeypatch):
    blind = control.LAWS["ibvs"]._replace(stop=stopping.PoseStop())
    monkeypatch.setitem(control.LAWS, "blind_pose", blind)
    assert "the law's own, PoseStop" in refused("stop", "reads no pose estimate", law="blind_pose")
    # the law's own rule off (a fixed horizon) is no stop to be fooled
    loop.Loop(law="blind_pose", stop=stopping.NeverStop())


@dataclasses.dataclass(frozen=True)
class _DeclaredStop:
    """A rule that says whether it reads the estimate (:func:`jvs.loop.types.reads_estimate`)."""

    kind = "declared"
    reads_estimate: bool = True
    hold: int = 1


@pytest.mark.parametrize("declared", [True, False])
def test_a_rule_s_own_declaration_decides(monkeypatch, declared):
    monkeypatch.setitem(stopping.STOP_RULES, _DeclaredStop.kind, _DeclaredStop)
    rule = _DeclaredStop(reads_estimate=declared)
    assert reads_estimate(rule) is declared
    if declared:
        refused("stop", "reads no pose estimate", law="ibvs", stop=rule)
    else:
        assert loop.Loop(law="ibvs", stop=rule).stop is rule


@pytest.mark.parametrize(
    "measure", [stopping.NeverStop(), "pose", stopping.NeverStop(measure=stopping.PoseStop())], ids=repr
)
def test_a_fixed_horizon_that_measures_no_stop_rule(measure):
    refused("stop", "a NeverStop whose measure is null", stop=stopping.NeverStop(measure=measure))


@pytest.mark.parametrize("rollout", [loop.EarlyExit(), loop.Refill()], ids=lambda r: r.kind)
def test_a_trajectory_from_a_rollout_that_stops_early(rollout):
    assert rollout.stops_early
    refused("rollout", r"Scan\(\) when save.trajectory is on", rollout=rollout, save=loop.SaveAt(trajectory=True))


@pytest.mark.parametrize(
    "field, value",
    [("stop", "pose"), ("smoother", 0.5), ("endgame", "look_and_move"), ("rollout", None), ("horizon", 400)],
)
def test_a_part_that_is_not_one_of_its_kind(field, value):
    refused(field, "", **{field: value})


@pytest.mark.parametrize(
    "section, key",
    [
        ({"law": "ibvs", "stop": {"kind": "pose"}}, "loop.stop"),
        ({"preset": "paper", "law": "pbvs_homography"}, "loop.stop"),
        ({"law": "ibvs", "smoother": {"kind": "temporal_filter"}}, "loop.smoother"),
        ({"estimator": "oracle", "smoother": {"kind": "temporal_filter"}}, "loop.smoother"),
        ({"stop": {"kind": "never", "measure": "pose"}}, "loop.stop"),
        ({"rollout": {"kind": "refill"}, "save": {"trajectory": True}}, "loop.rollout"),
    ],
)
def test_a_config_names_the_key(section, key):
    with pytest.raises(cfgmod.ConfigError, match=rf"^{key}: must be"):
        cfgmod.from_dict({"loop": section})


def test_what_works_together_is_built():
    for law in control.LAWS:  # every law with its own rule, a fixed horizon and an early exit
        for stop in (None, stopping.NeverStop(), stopping.FeatureStop()):
            loop.Loop(law=law, stop=stop, rollout=loop.EarlyExit())
    loop.Loop(law="ibvs", endgame=dwell.LookAndMove(frames=4))  # look-and-move on the feature error
    loop.Loop(estimator="oracle", oracle_noise=0.01, stop=stopping.NeverStop(measure=stopping.PoseStop()))
    loop.Loop(smoother=filtering.TemporalFilter(0.5), save=loop.SaveAt(trajectory=True))
    loop.Loop(rollout=loop.Scan(checkpoint=True), save=loop.SaveAt(trajectory=True))
    assert loop.Loop(rollout=loop.Refill()).with_trajectory().rollout == loop.Scan()
    for name, recipe in recipes.RECIPES.items():  # and what the gradient studies make of them
        assert dataclasses.replace(recipe, stop=stopping.NeverStop(measure=recipe.stop)).law == recipe.law, name


@pytest.mark.parametrize("path", sorted(glob.glob(os.path.join(CONFIGS, "*.yaml"))), ids=os.path.basename)
def test_the_shipped_configs_build(path):
    if os.path.basename(path).startswith("certify_"):
        from jvs.app.studies.certify import loops, schema

        study = schema.load_study(path)
        assert study.study.laws
        for name in schema.candidates():  # every candidate, noisy or not, planar target or not
            for noise_px in (0.0, 0.5):
                for planar in (False, True):
                    assert loops.loop_for(name, noise_px, 100, 0.04, 4 if planar else 24, planar, 50).loop.law
        return
    cfg = cfgmod.load(path)
    for law in cfg.compare.laws if os.path.basename(path).startswith("compare_") else ():
        dataclasses.replace(cfg.loop, law=law)  # jvs compare's loop of each law
    assert isinstance(cfg.loop, loop.Loop)


def test_compare_refuses_a_law_its_loop_cannot_run():
    """``jvs compare`` of a pose stop rule with a law that runs no estimator: one ConfigError
    naming ``compare.laws`` and the law, before anything is built."""
    from jvs.app import config as cfgmod
    from jvs.app.studies import compare

    cfg = cfgmod.from_dict({"loop": {"stop": {"kind": "pose"}}, "compare": {"laws": ["ibvs"]}}, command="compare")
    with pytest.raises(cfgmod.ConfigError, match=r"compare.laws: ibvs: loop.stop"):
        compare.compare_setups(cfg, compare.estimators_of(cfg))
