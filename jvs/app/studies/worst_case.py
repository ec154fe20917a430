"""``jvs worst-case``: the gradient search for the worst calibration error, its worst point
replayed as a ``jvs run`` (:func:`worst_case_study`); the setup the gradient studies share
(:func:`worst_case_setup`); and the plant whose gradient can steer a search on a costly one
(:func:`proxy_plant`)."""

from __future__ import annotations

import dataclasses
import os
from collections.abc import Callable

import numpy as np

from jvs.app import config as cfgmod
from jvs.app import factory, report
from jvs.app.studies.run import run_config, run_study
from jvs.batch import stats


def worst_case_setup(cfg: cfgmod.Config):
    """What `jvs worst-case`, `jvs sensitivity` and `jvs design` build from a config.

    Returns:
      ``(dtype, setup, base, loop)``: the dtype (``worst_case.dtype``; ``auto`` by the horizon;
      float64 needs JAX's x64, :func:`needs_x64`: a ConfigError says so when it is off), the setup, the base trial (checked reachable) and the loop with
      the stop rule off (a fixed horizon makes the objective smooth).
    """
    import jax
    import jax.numpy as jnp

    from jvs.search import worst_case

    dtype = cfg.worst_case.dtype_for(cfg.loop.max_steps)
    if dtype == jnp.float64 and not jax.config.jax_enable_x64:
        raise cfgmod.ConfigError(
            f"worst_case.dtype: the search runs in float64 ({cfg.worst_case.dtype!r} at "
            f"loop.horizon.max_steps={cfg.loop.max_steps}) and JAX's x64 is off: call "
            "jvs.runtime.init(x64=True) first (the jvs command does), or set worst_case.dtype=float32"
        )
    setup = factory.build(cfg, dtype)
    base = factory.build_trial(cfg, setup)
    factory.check_reachable(setup, base)
    return dtype, setup, base, worst_case.search_loop_config(setup.loop)


#: ``plant`` changes that turn a plant whose reverse pass is costly into the pure-JAX model of the
#: same arm and resolved-rate controller (:func:`proxy_plant`): the MJX arm's dynamics dropped.
PROXY_PLANTS = {"mjx_arm": {"kind": "arm"}, "mjcf": {"dynamics": "kinematic"}}


def proxy_plant(cfg: cfgmod.Config, setup: factory.Setup):
    """The plant whose gradient steers :func:`jvs.search.worst_case.search` (its ``proxy``) on
    ``cfg``'s plant, or None where that plant's own gradient is cheap.

    For the MJX arm (``plant.kind: mjx_arm``, or ``mjcf`` with ``dynamics: mjx``) it is the pure-JAX
    kinematic arm of the same config (:data:`PROXY_PLANTS`): the same arm, base, tool and
    resolved-rate controller (joint rates, speed and joint limits), the commanded joint rates
    held exactly instead of tracked by servos through the dynamics. Its reverse pass compiles
    and runs at a fraction of MJX's; the search still rolls every candidate out on the MJX arm
    and reports that value.
    """
    change = PROXY_PLANTS.get(cfg.plant.kind)
    if change is None or (cfg.plant.kind == "mjcf" and cfg.plant.dynamics != "mjx"):
        return None
    return factory.build_plant(dataclasses.replace(cfg, plant=dataclasses.replace(cfg.plant, **change)), setup.scene)


def needs_x64(cfg: cfgmod.Config) -> bool:
    """Whether the search of ``cfg`` runs in float64 (``worst_case.dtype``, by the horizon for auto)."""
    import jax.numpy as jnp

    return cfg.worst_case.dtype_for(cfg.loop.max_steps) == jnp.float64


def replay_config(cfg: cfgmod.Config, z, setup: factory.Setup, horizon: int, run_dir: str) -> cfgmod.Config:
    """The ``jvs run`` config of the calibration error ``z`` (10,): ``cfg``'s trial with that
    calibration, ``horizon`` steps with the config's stop rule, written to ``run_dir``."""
    from jvs.search import worst_case

    trial_section = {k: getattr(cfg.trial, k) for k in ("start_rotvec_deg", "start_trans_m", "noise_px", "seed")}
    trial_cfg = cfgmod.TrialConfig(
        **{
            k: tuple(tuple(r) for r in v) if k == "a_est" else (tuple(v) if isinstance(v, list) else v)
            for k, v in worst_case.run_config_of(z, setup.scene.camera.a, trial_section).items()
        }
    )
    return run_config(
        dataclasses.replace(
            cfg,
            trial=trial_cfg,
            loop=cfg.loop.with_horizon(horizon),
            output=dataclasses.replace(cfg.output, dir=run_dir),
        )
    )


def worst_case_study(
    cfg: cfgmod.Config,
    progress: Callable[[str], None] = lambda msg: None,
    *,
    screen=None,
    steer_by_proxy: bool = False,
) -> report.Report:
    """The search of ``cfg``'s ``worst_case`` section from ``cfg``'s trial, its worst point
    replayed over ``worst_case.replay_factor`` × the horizon with the config's stop rule.

    ``screen`` (a :class:`jvs.search.worst_case.Screen`, None: uniform starts) and
    ``steer_by_proxy`` (the gradient of :func:`proxy_plant`, where the plant has one) are
    :func:`jvs.search.worst_case.search`'s options; the reported values are the config's plant's.

    Returns:
      The report of ``jvs worst-case``: the objective, the feasible share, the worst point (its
      value, margin, outcome, γ bound and replay) and every start, worst first
      (:func:`jvs.search.worst_case.ranked_starts`); ``search.npz`` (the
      :class:`jvs.search.worst_case.SearchResult` but its wall-clock times, which the summary's
      ``wall_s`` sums up); the objective figure; the markdown; the config; and
      the replay as the child report ``worst_run`` (a ``jvs run`` folder that runs again).
    """
    import jax.numpy as jnp

    from jvs.app import plotting
    from jvs.search import worst_case

    out = cfg.output.dir
    settings = cfg.worst_case
    dtype, setup, base, lcfg = worst_case_setup(cfg)
    progress(
        f"{settings.n_starts} starts × {settings.iterations} iterations of {settings.objective} through "
        f"{lcfg.max_steps}-step rollouts, {jnp.dtype(dtype).name}, constraint {settings.constraint} "
        "(compiling first)…"
    )
    best = {"value": -np.inf}

    def on_iteration(i, values, feasible):
        v = np.where(np.asarray(feasible) & np.isfinite(np.asarray(values)), np.asarray(values), -np.inf)
        best["value"] = max(best["value"], float(v.max()))
        progress(
            f"iteration {i + 1}/{settings.iterations}: best feasible {best['value']:.4g}, "
            f"{int(np.sum(np.asarray(feasible)))}/{settings.n_starts} candidates feasible"
        )

    if screen is None and settings.screen_draws:  # the config's screen: a fixed number of batches
        screen = worst_case.Screen(
            draws=settings.screen_draws,
            batch=settings.screen_batch or None,
            while_compiling=False,
            scales=settings.screen_scales,
        )
    proxy = proxy_plant(cfg, setup) if steer_by_proxy or settings.proxy else None
    res = worst_case.search(
        setup.plant,
        setup.scene,
        base,
        lcfg,
        settings,
        seed=cfg.trial.seed,
        on_iteration=on_iteration,
        screen=screen,
        proxy=proxy,
    )
    nonfinite = int(np.sum(np.asarray(res.nonfinite_grad)))
    if nonfinite:
        progress(f"warning: {nonfinite} non-finite gradient entries (zeroed for their update; see search.npz)")
    starts = worst_case.ranked_starts(res)
    w = starts[0]
    z_worst = np.array([w[name] for name in worst_case.PARAMS])
    gamma_bound = float(worst_case.gamma_bound_of(z_worst, setup.scene, base.gains))
    # the worst calibration replayed as a `jvs run` folder (the replay is that run: its config
    # runs again as printed), over replay_factor × the horizon with the config's stop rule
    run_dir = os.path.join(out, "worst_run")
    horizon = lcfg.max_steps * settings.replay_factor
    replay = run_study(replay_config(cfg, z_worst, setup, horizon, run_dir), progress)
    rs = replay.summary or {}
    replay_info = dict(
        horizon_steps=horizon,
        outcome=rs["outcome"],
        steps=rs["steps"],
        time_s=rs["steps"] * lcfg.dt,
        rot_err_deg=rs["rot_err_deg"],
        trans_err_mm=rs["trans_err_mm"],
        lyap_rate_max=rs["lyap_rate_max"],
        dtype="float32",
        run_dir=run_dir,
    )
    summary = dict(
        objective=settings.objective,
        units=worst_case.OBJECTIVES[settings.objective],
        dtype=jnp.dtype(dtype).name,
        horizon_s=lcfg.max_steps * lcfg.dt,
        constraint=settings.constraint,
        search_loop=dict(stop="never (a fixed horizon)", max_steps=lcfg.max_steps),
        feasible_fraction=stats.share(np.asarray(res.feasible, bool)).value,
        nonfinite_grad_entries=nonfinite,
        wall_s=float(res.wall_s[-1]),
        screened_draws=int(res.screen_draws[-1]) if len(res.screen_draws) else 0,
        steered_by="the plant's own gradient" if proxy is None else f"the gradient of {type(proxy).__name__}",
        worst=dict(w, gamma_bound=gamma_bound, gamma=setup.loop.gamma, replay=replay_info),
        starts=starts,
    )
    # the wall-clock arrays go to the summary's wall_s, not to search.npz: `jvs rerun` compares
    # the .npz byte for byte, and only the computed arrays repeat
    clocks = ("wall_s", "screen_wall_s")
    search = {f.name: np.asarray(getattr(res, f.name)) for f in dataclasses.fields(res) if f.name not in clocks}
    figures, links = [], []
    if cfg.output.figures:
        history = np.asarray(res.history)
        figures.append(
            report.Figure(("objective.png",), lambda d: plotting.worst_case_figures(history, d, settings.objective))
        )
        links = ["objective.png"] + [os.path.join("worst_run", f) for f in ("features.png", "errors.png")]
    where = {"project": "inside Theorem 1's set", "penalty": "with a penalty outside Theorem 1's set"}
    conv = (
        f"converges after {replay_info['time_s']:.2f} s ({replay_info['steps']} steps)"
        if replay_info["outcome"] == "converged"
        else f"ends {replay_info['outcome']} after {replay_info['time_s']:.2f} s"
    )
    markdown = (
        f"# jvs worst-case\n\nObjective `{settings.objective}`: {summary['units']}; searched "
        f"{where.get(settings.constraint, 'anywhere in the box')} ({summary['dtype']}, stop rule off, "
        f"{summary['horizon_s']:.2f} s horizon). The worst point found: **{w['value']:.4g}**, outcome "
        f"{w['outcome']}{' (a failure: the value is where the trial stopped)' if w['failed'] else ''}, Theorem 1 "
        f"margin {w['margin']:.4f}, γ bound {gamma_bound:.3g} (loop γ = {setup.loop.gamma:g}). Replayed as a jvs run "
        f"(float32) over {settings.replay_factor}× the horizon with the stop rule it {conv}, final tool error "
        f"{replay_info['rot_err_deg']:.3g}° / {replay_info['trans_err_mm']:.3g} mm "
        f"(`{run_dir}`: `jvs run {os.path.join(run_dir, 'config.yaml')}` runs it again). "
        f"{summary['feasible_fraction']:.0%} of "
        f"the candidates were feasible; {nonfinite} non-finite gradient entries.\n\n"
        "| parameter | value | unit | that is |\n|---|---|---|---|\n"
        + "".join(
            f"| {k} | {w[k]:.4g} | {worst_case.PARAM_UNITS[k]} | {worst_case.readable(k, w[k])} |\n"
            for k in worst_case.PARAMS
        )
        + "\n"
        + "".join(f"![]({f})\n" for f in links)
    )
    return report.Report(
        command="worst-case",
        summary=summary,
        markdown=markdown,
        config=report.resolved(cfg, "worst-case"),
        arrays={"search.npz": dict(search, params=np.asarray(worst_case.PARAMS))},
        figures=tuple(figures),
        children={"worst_run": replay},
    )
