"""The certificate of a :class:`jvs.app.studies.certify.Study`: :func:`certify`."""

from __future__ import annotations

import dataclasses
import math
import os
from collections.abc import Callable

import jax
import jax.numpy as jnp
import numpy as np

from jvs import outcomes, runtime
from jvs.app import calibfiles, report
from jvs.app.studies.certify.draws import draw_starts, group_draws, make_trials, run_parts, theorem1_margins
from jvs.app.studies.certify.loops import (
    LawLoop,
    applicable,
    control_section,
    describe,
    is_planar,
    loop_for,
    setup_law,
    true_cameras,
)
from jvs.app.studies.certify.page import draw_figures, draws_table, figure_file, html_page, markdown, pct_bound
from jvs.app.studies.certify.required import bisection, groups_of, lockstep, stated_sigmas
from jvs.app.studies.certify.schema import GROUPS, TARGET_SHARE, Study, StudyError, block_size, study_dict
from jvs.app.studies.certify.worst import search_worst
from jvs.batch import execution, stats
from jvs.batch.progress import Progress

# --------------------------------------------------------------------------- statistics


def share(k: int, n: int) -> dict:
    """k of n as a share with its 95 % Wilson interval (:func:`jvs.batch.stats.wilson_interval`)."""
    lo, hi = stats.wilson_interval(int(k), int(n)) if n else (0.0, 1.0)
    return dict(k=int(k), n=int(n), share=(k / n) if n else float("nan"), wilson_low=lo, wilson_high=hi)


def _quantiles(x: np.ndarray) -> dict:
    """Median and q95 of a sample (:mod:`jvs.batch.stats`); None for an empty one."""
    if x.size == 0:
        return dict(median=None, q95=None)
    return dict(median=stats.median(x), q95=stats.quantile(x, 0.95))


def law_stats(study: Study, res: dict, dt: float) -> dict:
    s = study.study
    codes = res["outcome"]
    conv = codes == outcomes.CONVERGED
    within = conv & (res["rot_err_deg"] <= s.tolerance_deg) & (res["trans_err_mm"] <= s.tolerance_mm)
    n = codes.size
    return dict(
        within_tolerance=share(int(within.sum()), n),
        stopped=share(int(conv.sum()), n),
        outcomes={outcomes.NAMES[int(c)]: stats.share(codes == c).value for c in np.unique(codes)},
        final_rot_deg=_quantiles(res["rot_err_deg"][conv]),
        final_trans_mm=_quantiles(res["trans_err_mm"][conv]),
        time_s=_quantiles(dt * res["steps"][conv].astype(np.float64)),
    )


def can_certify(n: int) -> bool:
    """``n`` draws can certify :data:`TARGET_SHARE`: with no failure, the 95 % Wilson lower bound
    reaches it (381 draws or more at 99 %)."""
    return n > 0 and share(n, n)["wilson_low"] >= TARGET_SHARE


def sigma_margin(scales: list[float], lows: list[float], ns: list[int] | None = None) -> float | None:
    """The largest scale up to which every tested share is certified: its 95 % Wilson lower bound
    ``lows`` ≥ TARGET_SHARE (None: not even the smallest). A scale point of ``ns`` draws too few to
    certify the target whatever its share (:func:`can_certify`) decides nothing and is passed over."""
    best = None
    for i, (sc, lo) in enumerate(zip(scales, lows)):
        if ns is not None and not can_certify(ns[i]):
            continue
        if lo >= TARGET_SHARE:
            best = sc
        else:
            break
    return best


def verdict_of(summary: dict, study: Study) -> tuple[str, str | None]:
    """The one-line verdict, worded on the 95 % Wilson lower bound of the share within tolerance
    (a law is certified when that bound is at least :data:`TARGET_SHARE`), and the law it names
    (the highest lower bound, then the shortest median time; None: no law ran)."""
    laws = {k: v for k, v in summary["laws"].items() if v.get("status") == "ran"}
    tol = f"{study.study.tolerance_deg:g}° / {study.study.tolerance_mm:g} mm"
    target = f"{100 * TARGET_SHARE:.0f} %"
    if not laws:
        return "No asked law can run on this target.", None

    def key(item):
        name, v = item
        t = v["time_s"]["median"]
        return (-v["within_tolerance"]["wilson_low"], t if t is not None else math.inf)

    name, v = sorted(laws.items(), key=key)[0]
    w = v["within_tolerance"]
    text = (
        f"at least {pct_bound(w['wilson_low'])} of draws within {tol} (95 % Wilson lower bound; "
        f"{w['k']} of {w['n']} draws, {100 * w['share']:.1f} %)"
    )
    m = v.get("sigma_margin")
    few = (
        ""
        if can_certify(min(study.study.scale_draws, study.study.draws))
        else (
            f" (the sweep's {min(study.study.scale_draws, study.study.draws)} draws per other scale are too few to certify "
            f"{target}: at least 381 are needed)"
        )
    )
    if m is None:
        margin = f"not certified at {target} even at {min(study.study.scales):g}σ{few}"
    elif m >= max(study.study.scales):
        margin = f"certified at {target} up to {m:g}σ, the largest scale tested"
    else:
        margin = f"certified at {target} up to {m:g}σ (every σ × {m:g}){few}"
    t = v["time_s"]["median"]
    when = f", median {t:.1f} s to stop" if t is not None else ""
    if w["wilson_low"] >= TARGET_SHARE:
        return f"Use {name}: {text}{when}; {margin}.", name
    if w["share"] >= TARGET_SHARE:
        return (
            f"Not certified: {name} has {w['k']} of {w['n']} draws within {tol} ({100 * w['share']:.1f} %{when}), "
            f"but {w['n']} draws bound the share only to ≥ {pct_bound(w['wilson_low'])} (95 % Wilson lower bound), "
            f"below {target}; more draws (study.draws) can certify it.",
            name,
        )
    # why it fails: stopped outside the tolerance, or the most common outcome other than stopping
    causes = {k: x for k, x in v["outcomes"].items() if k != "converged"}
    causes[f"stopped outside {tol}"] = v["stopped"]["share"] - w["share"]
    cause, part = max(causes.items(), key=lambda kv: kv[1])
    return (
        f"Not certified: no asked law reaches {target} within {tol} at the stated uncertainty; the best is "
        f"{name}: {text}{when} (the largest failure: {cause}, {100 * part:.1f} % of draws); {margin}.",
        name,
    )


def _keep(arrays: dict, prefix: str, res: dict) -> dict:
    """Put the per-draw results ``res`` into ``arrays`` as ``prefix.outcome`` …; returns ``res``."""
    for k, v in res.items():
        arrays[f"{prefix}.{k}"] = v
    return res


def inputs_of(study: Study) -> dict:
    """The files the certificate read, each with its SHA-256: the study's config (when read from
    one), the camera and hand-eye files and the target's points file."""
    import hashlib

    files = dict(
        config=study.source,
        camera=study.camera.source,
        hand_eye=study.hand_eye.source,
        target=study.target.get("file", ""),
    )
    out = {}
    for role, path in files.items():
        if path and os.path.isfile(path):
            with open(path, "rb") as f:
                out[role] = dict(file=os.path.abspath(path), sha256=hashlib.sha256(f.read()).hexdigest())
    return out


def certify(study: Study, progress: Callable[[str], None] | None = None, command: str | None = None) -> report.Report:
    """Run the certificate of a :class:`Study` (see :mod:`jvs.app.studies.certify`).

    Args:
      study: the calibration, target, plant and what to run.
      progress: called with a line of progress now and then (e.g. to print on stderr).
      command: the command line that runs it, for the report.

    Returns:
      The report of ``jvs certify`` (:class:`jvs.app.report.Report`): ``summary`` (per law the shares,
      errors, times, Theorem 1, the scale sweep, the worst draw; the ``verdict`` line and the
      ``recommended_law``), ``draws.npz`` (per law ``<law>.outcome``, ``.steps``,
      ``.rot_err_deg``, ``.trans_err_mm``, ``<law>.scale_<s>.…``; ``margin``, ``sigmas``,
      ``d_intrinsics``, ``d_rot``, ``d_trans``, the starts), the figures ``share_vs_scale.png``
      and ``errors.png``, the markdown, the study as ``config.yaml`` (:func:`study_dict`) and per
      searched law the child ``worst_<law>`` holding the worst draw as a ``jvs run`` config.
    """
    from jvs.plants import arms

    s = study.study
    dtype = getattr(jnp, s.dtype)
    if dtype == jnp.float64 and not jax.config.jax_enable_x64:
        raise StudyError("study.dtype: float64 needs jax_enable_x64")
    say = progress or (lambda msg: None)
    try:
        execution.resolve(s.workers)
    except ValueError as e:
        raise StudyError(f"study.{e}") from None
    target = calibfiles.target_from_spec(study.target, "target", dtype=dtype)
    planar = is_planar(target)
    n_corners = int(target.corners.shape[0])
    out_dir = study.output.dir
    horizon = study.worst_case.horizon

    # the draws (scale 1) and one start per draw, shared by every law
    z = calibfiles.standard_normals(s.draws, s.seed, calibfiles.normals_width(study.camera))
    draws = calibfiles.calibrations_from_normals(study.camera, study.hand_eye, z, 1.0)
    laws: dict[str, LawLoop] = {}
    skipped: dict[str, tuple[str, LawLoop]] = {}
    for name in s.laws:
        ll = loop_for(
            name, s.noise_px, s.modern_max_steps if name == "modern" else s.max_steps, s.dt, n_corners, planar, horizon
        )
        why = applicable(name, ll.law, target, ll.loop)
        if why is None:
            laws[name] = ll
        else:
            skipped[name] = (why, ll)
    summary: dict = dict(
        calibration=calibfiles.describe(study.camera, study.hand_eye),
        target=dict(study.target),
        plant=dict(kind=study.plant.kind),
        study={f.name: getattr(s, f.name) for f in dataclasses.fields(s)},
        laws={},
    )
    arrays: dict = dict(sigmas=draws.sigmas, d_intrinsics=draws.d_intrinsics, d_rot=draws.d_rot, d_trans=draws.d_trans)
    if study.camera.lens_names():  # the distortion drawn: true minus nominal coefficients
        arrays["d_distortion"] = draws.d_distortion
    a_est = jnp.asarray(study.camera.a, dtype)
    margins = np.asarray(
        theorem1_margins(jnp.asarray(draws.a_true, dtype), a_est, jnp.asarray(draws.r_tilde, dtype)), np.float64
    )
    arrays["margin"] = margins
    summary["theorem1"] = dict(share_inside=stats.share(margins > 0).value, min_margin=float(margins.min()))
    if study.plant.kind == "mjcf":
        from jvs.app.studies.certify.schema import mjcf_model

        model = mjcf_model(study.plant)
        summary["plant"].update(
            file=os.path.abspath(str(model.path)),
            tool=study.plant.tool,
            joints=list(study.plant.joints),
            held=list(model.held),
            q_nom_deg=[float(x) for x in np.rad2deg(model.q_nom)],
            dynamics=study.plant.dynamics,
            note=(
                f"the MJCF arm `{os.path.relpath(str(model.path))}` ({len(study.plant.joints)} driven joints "
                f"{', '.join(study.plant.joints)}; held: {', '.join(model.held) or 'none'}; {study.plant.dynamics} dynamics), "
                f"the camera at its `{study.plant.tool}` ∘ the nominal hand-eye; the goal is reached at q_nom "
                f"({model.nominal_from}); unreachable starts, joint limits (the model's ranges) and singularities end "
                "a draw as `unreachable`, `joint_limit` and `singular` (the outcome shares)."
            ),
        )
    elif study.plant.kind != "kinematic":
        arm = arms.get(study.plant.arm)
        summary["plant"].update(
            arm=arm.name,
            title=arm.title,
            q_nom_deg=[float(x) for x in np.rad2deg(arm.q_nom)],
            manipulability_nominal=arms.nominal_manipulability(arm),
            note=(
                f"{arm.title} ({arm.source}); the goal is reached at its nominal configuration; unreachable starts, joint "
                "limits and singularities end a draw as `unreachable`, `joint_limit` and `singular` (the outcome shares)."
            ),
        )
    else:
        summary["plant"]["note"] = (
            "the ideal SE(3) body: no reach, joint limits or singularities (use plant.kind arm, mjx_arm or mjcf)."
        )
    starts = None
    results: dict[str, dict] = {}
    setups: dict = {}
    block = min(block_size(s), s.draws)
    m = min(s.scale_draws, s.draws)
    rq = study.required
    mr = min(rq.draws, s.draws)
    planned = len(laws) * (s.draws + m * sum(sc != 1.0 for sc in s.scales))
    if rq.laws == "best" and laws:
        planned += mr * ((mr < s.draws) + (1 + len(groups_of(study))) * rq.points)
    clock = Progress(planned, say, "certificate: ", unit="rollout")

    def scaled_part(name: str, group: str | None, sc: float, n: int) -> tuple:
        """``(true, trials)`` of the first ``n`` standard normals with ``group``'s σ (None: every σ)
        × ``sc``, each from a start its own true camera sees the target from, for law ``name``.
        Raises ValueError where the scale leaves no pinhole camera (a focal length ≤ 0)."""
        setup = setups[name]
        d_s = group_draws(study, z[:n], group, sc)
        tr = make_trials(study, d_s, draw_starts(study, setup.scene, d_s, dtype), setup.gains, dtype)
        return true_cameras(study, d_s, dtype), tr

    def run_all(name: str, parts: list) -> list[dict]:
        """Law ``name`` over every ``(true, trials)`` of ``parts`` in one sweep (:func:`run_parts`)."""
        setup = setups[name]
        return run_parts(setup.plant, setup.scene, parts, laws[name].loop, block, clock, s.workers)

    others = [sc for sc in s.scales if sc != 1.0]  # the sweep's scales but the stated one
    for name, ll in laws.items():
        cfg, setup = setup_law(study, ll, dtype)
        ll = ll._replace(control=control_section(ll.law, setup.scene))
        laws[name] = ll
        cfg, setup = setup_law(study, ll, dtype)
        setups[name] = setup
        if starts is None:
            starts = draw_starts(study, setup.scene, draws, dtype)
            arrays["start_rotvec"], arrays["start_trans"], arrays["start_visible"] = (
                starts.rotvec,
                starts.trans,
                starts.visible,
            )
            summary["starts_visible"] = stats.share(np.asarray(starts.visible, bool)).value
        trials = make_trials(study, draws, starts, setup.gains, dtype)
        sweep_note = f" and {m} at each of {', '.join(f'{sc:g}σ' for sc in others)}" if others else ""
        say(
            f"{name} ({ll.law}): {s.draws} draws{sweep_note}, each of ≤ {ll.loop.max_steps} steps on the "
            f"{study.plant.kind} plant, in one sweep (compiling first)"
        )
        # the stated uncertainty's draws and the scale sweep's (the first scale_draws normals and
        # starts, every σ times the scale) share the queues
        parts = [(true_cameras(study, draws, dtype), trials), *(scaled_part(name, None, sc, m) for sc in others)]
        res, *scaled = run_all(name, parts)
        results[name] = res
        for k, v in res.items():
            arrays[f"{name}.{k}"] = v
        st = law_stats(study, res, s.dt)
        # the scale sweep: the first scale_draws normals and starts, every σ times the scale
        rows = []
        by_scale = dict(zip(others, scaled))
        for sc in s.scales:
            sub = res if sc == 1.0 else by_scale[sc]  # scale 1: every draw of the main run
            w = law_stats(study, sub, s.dt)["within_tolerance"]
            rows.append(dict(scale=sc, **w))
            for k, v in sub.items():
                arrays[f"{name}.scale_{sc:g}.{k}"] = v
        summary["laws"][name] = dict(
            status="ran",
            jvs_law=ll.law,
            description=describe(ll),
            loop={k: v for k, v in ll.run_section.items() if k not in ("save", "rollout")},
            control=ll.control,
            theorem1_within=share(
                int(np.sum((margins > 0) & (res["outcome"] == outcomes.CONVERGED))), int(np.sum(margins > 0))
            ),
            scales=rows,
            sigma_margin=sigma_margin(
                [r["scale"] for r in rows], [r["wilson_low"] for r in rows], [r["n"] for r in rows]
            ),
            **st,
        )
    for name, (why, ll) in skipped.items():
        summary["laws"][name] = dict(status="not applicable", reason=why, jvs_law=ll.law, description=describe(ll))
    verdict, best = verdict_of(summary, study)
    summary["verdict"] = verdict
    summary["recommended_law"] = best
    # the gradient search for the worst draw
    wl = study.worst_case.laws
    which = (
        []
        if wl == "none" or best is None
        else [best]
        if wl == "best"
        else list(laws)
        if wl == "all"
        else [x for x in wl if x in laws]
    )
    worst_cfgs = {}
    for name in which:
        info, cfg_dict = search_worst(study, laws[name], results[name], draws, starts, out_dir, say)
        info["config"] = os.path.join(out_dir, f"worst_{name}", "config.yaml")
        summary["laws"][name]["worst"] = info
        worst_cfgs[name] = cfg_dict
    # the required calibration: where the recommended law's certified share crosses the target
    if rq.laws == "best" and best is not None:
        base = (
            results[best]
            if mr == s.draws
            else _keep(arrays, f"{best}.required.all_1", run_all(best, [scaled_part(best, None, 1.0, mr)])[0])
        )
        one = law_stats(study, base, s.dt)["within_tolerance"]
        sweep = {r["scale"]: {k: r[k] for k in one} for r in summary["laws"][best]["scales"]} if mr == m else {}
        req: dict = dict(law=best, draws=mr, target=TARGET_SHARE, groups={})

        def evaluate(asked: dict) -> dict:
            """The round's point of every group still bisecting (``{group: scale}``) in one sweep."""
            out, parts, keys = {}, [], []
            for group, sc in asked.items():
                try:
                    parts.append(scaled_part(best, group, sc, mr))
                    keys.append(group)
                except ValueError as e:  # no pinhole camera at this scale (a focal length ≤ 0): it fails
                    clock.total -= mr
                    out[group] = dict(share(0, mr), invalid=str(e))
            if not parts:
                return out
            say(
                f"{best}: required calibration, "
                + ", ".join(f"{GROUPS.get(g or 'all', 'every σ')} × {asked[g]:.3g}" for g in keys)
            )
            for group, res_g in zip(keys, run_all(best, parts)):
                _keep(arrays, f"{best}.required.{group or 'all'}_{asked[group]:.6g}", res_g)
                out[group] = law_stats(study, res_g, s.dt)["within_tolerance"]
            return out

        def done(group, found):  # the points the bisection did not need leave the plan
            clock.total -= (rq.points - found["new_points"]) * mr

        searches = {
            group: bisection({**(sweep if group is None else {}), 1.0: one}, rq.points, rq.resolution, rq.range)
            for group in [None, *groups_of(study)]
        }
        found_all = lockstep(searches, evaluate, done)
        for group, found in found_all.items():
            found["stated_sigma"] = stated_sigmas(study, group)
        req["overall"] = found_all.pop(None)
        req["groups"] = {g: found_all[g] for g in groups_of(study)}
        # improve first the group that tolerates the least scaling
        req["order"] = sorted(req["groups"], key=lambda g: req["groups"][g]["low"] or 0.0)
        summary["required"] = req
        clock.advance(0, "done: ")  # the plan as run: nothing left
    summary["inputs"] = inputs_of(study)
    figures = draw_figures(summary, arrays, study) if study.output.figures else {}
    md = markdown(summary, study, figures, command)
    return report.Report(
        command="certify",
        summary=summary,
        markdown=md,
        config={**study_dict(study), "ran_with": runtime.provenance()},
        arrays={"draws.npz": arrays},
        tables={"draws.csv": draws_table(study, summary, arrays)},
        texts={"report.html": html_page(md, figures)},
        figures=tuple(figure_file(fig, name) for name, fig in figures.items()),
        children={f"worst_{law}": report.Report(command="run", config=c) for law, c in worst_cfgs.items()},
    )
