"""``jvs compare``: one sweep for several control laws on the same trials (:func:`compare_study`)."""

from __future__ import annotations

import dataclasses
import os
from collections.abc import Callable

from jvs import outcomes
from jvs.app import config as cfgmod
from jvs.app import factory, report
from jvs.app.studies.sweep import check_size, check_workers, run_sweep, sweep_trials, trial_files
from jvs.batch import stats
from jvs.batch.progress import Progress

#: the estimator each law is compared with when ``--estimators`` names none: the paper's law
#: with the paper's vanishing-point estimator (docs/baselines.md); every other law that needs a
#: pose estimate takes ``loop.estimator``; a law that needs none runs none
PAPER_ESTIMATORS = {"taylor_ostrowski": "vanishing"}


def compare_estimators(laws: list[str], text: str | None, config_estimator: str) -> dict[str, str | None]:
    """law -> the estimator it runs with in ``jvs compare`` (None: the law needs no estimate).

    ``text``: LAW=ESTIMATOR pairs, comma-separated, that replace :data:`PAPER_ESTIMATORS` and
    ``config_estimator``."""
    from jvs.control import laws as control
    from jvs.vision import epipolar

    given = {}
    for item in [x for x in (text or "").split(",") if x]:
        law, _, est = item.partition("=")
        if law not in laws or est not in epipolar.ESTIMATORS:
            raise cfgmod.ConfigError(
                f"compare.estimators (--estimators): expected LAW=ESTIMATOR pairs of the compared laws ({', '.join(laws)}) and "
                f"{list(epipolar.ESTIMATORS)}, got {item!r}"
            )
        given[law] = est
    out = {}
    for law in laws:
        if not control.LAWS[law].needs_estimate:
            out[law] = None
        else:
            out[law] = given.get(law, PAPER_ESTIMATORS.get(law, config_estimator))
    return out


def with_estimators(cfg: cfgmod.Config) -> cfgmod.Config:
    """``cfg`` with ``compare.estimators`` naming the estimator of every compared law that runs
    one (what each row of the comparison ran, recorded in the run folder's ``config.yaml``)."""
    estimators = estimators_of(cfg)
    pairs = tuple(f"{law}={est}" for law, est in estimators.items() if est is not None)
    return dataclasses.replace(cfg, compare=dataclasses.replace(cfg.compare, estimators=pairs))


def estimators_of(cfg: cfgmod.Config) -> dict[str, str | None]:
    """law -> its estimator in the comparison of ``cfg`` (None: the law runs none)."""
    return compare_estimators(list(cfg.compare.laws), ",".join(cfg.compare.estimators), cfg.loop.estimator)


def compare_setups(cfg: cfgmod.Config, estimators: dict[str, str | None]) -> dict[str, factory.Setup]:
    """law -> the setup of ``cfg`` with that law, its default gains (``control`` holds one law's
    gains, so compare reads none) and its estimator (a law without one keeps the config's,
    unused); the sweep checked to fit in memory (:func:`jvs.app.studies.sweep.check_size`)."""
    check_workers(cfg)
    setups = {}
    for law in estimators:
        try:
            law_loop = dataclasses.replace(cfg.loop, law=law, estimator=estimators[law] or cfg.loop.estimator)
        except ValueError as e:  # a loop this law cannot run (jvs.loop.Loop's construction checks)
            raise cfgmod.ConfigError(f"compare.laws: {law}: loop.{e}") from None
        setups[law] = factory.build(dataclasses.replace(cfg, loop=law_loop, control={}))
        if len(setups) == 1:
            check_size(cfg, setups[law])
    return setups


def compare_study(
    cfg: cfgmod.Config,
    out_dir: str,
    progress: Callable[[str], None] = lambda msg: None,
    setups: dict[str, factory.Setup] | None = None,
    bar: bool = False,
) -> report.Report:
    """The sweep of ``cfg`` for every law of ``compare.laws``, the same draws for each.

    Args:
      cfg: the config (its ``sweep`` section; its ``compare`` section: the laws in the order of
        the table and their estimators, :func:`estimators_of`).
      out_dir: the run folder: ``config.yaml`` is written first and each law's chunks go to
        ``out_dir/LAW/chunks`` as they finish (an interrupted comparison resumes).
      progress: called with a line of progress.
      setups: :func:`compare_setups` of ``cfg`` (None: built here).
      bar: a progress bar on stderr as well.

    Returns:
      The report of ``jvs compare``: per law the convergence rate, outcome counts, failures at
      step 0 and in transit and medians over the converged trials (``summary["laws"]``),
      ``LAW/trials.npz`` and ``LAW/trials.csv``, the comparison figure, the markdown and the config.
    """
    from jvs.app import plotting
    from jvs.batch import sweep

    estimators = estimators_of(cfg)
    laws = list(estimators)
    setups = setups or compare_setups(cfg, estimators)
    identity = report.resolved(cfg, "compare")
    report.write_identity(out_dir, identity)
    rows, headline, per_law = [], {}, {}
    arrays, tables = {}, {}
    for law in laws:
        setup = setups[law]
        trials, params = sweep_trials(cfg, setup)
        n = sweep.batch_size(trials)
        est = estimators[law] or "none (the law needs no pose estimate)"
        progress(
            f"{law} with estimator {est}: {n} trials of ≤ {setup.loop.max_steps} steps (the same draws for every law)…"
        )
        os.makedirs(os.path.join(out_dir, law), exist_ok=True)
        chunks = os.path.join(out_dir, law, "chunks")
        tracker = Progress(n, progress, f"{law}: ", bar=bar)
        try:
            m = run_sweep(setup, trials, cfg.sweep, chunks, tracker)
        finally:
            tracker.close()
        files = trial_files(m, params, trials)
        arrays.update({os.path.join(law, k): v for k, v in files["arrays"].items()})
        tables.update({os.path.join(law, k): v for k, v in files["tables"].items()})
        per_law[law] = m
        codes = m["outcome"]
        conv = codes == outcomes.CONVERGED
        med = lambda k, m=m, conv=conv: stats.median(m[k][conv]) if conv.any() else None
        failed = ~conv & (codes != outcomes.TIMEOUT)  # a time-out is slow, not lost
        headline[law] = dict(
            estimator=estimators[law],
            n_trials=int(codes.size),
            convergence_rate=stats.share(conv).value,
            outcomes=stats.outcome_counts(codes),
            failed_at_step_0=int((failed & (m["steps"] == 0)).sum()),
            failed_in_transit=int((failed & (m["steps"] > 0)).sum()),
            median_steps=med("steps"),
            median_rot_err_deg=med("rot_err_deg"),
            median_trans_err_mm=med("trans_err_mm"),
        )
        h = headline[law]
        fmt = lambda v, f: "–" if v is None else format(v, f)
        rows.append(
            f"| {law} | {estimators[law] or 'none'} | {h['convergence_rate']:.3f} | "
            f"{stats.share(codes == outcomes.FEATURE_LOST).value:.3f} | {h['failed_at_step_0']} / "
            f"{h['failed_in_transit']} | {fmt(h['median_steps'], '.0f')} | {fmt(h['median_rot_err_deg'], '.3f')} / "
            f"{fmt(h['median_trans_err_mm'], '.2f')} |"
        )
    figures = []
    if cfg.output.figures:
        draw = lambda d: plotting.compare_figure(per_law, estimators, os.path.join(d, "compare.png"))
        figures.append(report.Figure(("compare.png",), draw))
    markdown = (
        f"# jvs compare\n\nThe same {headline[laws[0]]['n_trials']} trials for every law, each with its "
        "default gains, its own stop rule and the estimator it is compared with (the paper's law with "
        "the paper's vanishing-point estimator, the other pose-based laws with `loop.estimator`, unless "
        "`--estimators` says otherwise; medians over the converged trials).\n\n"
        "| law | estimator | converged | feature lost | failed at step 0 / in transit | median steps "
        "| median final error (° / mm) |\n|---|---|---|---|---|---|---|\n"
        + "\n".join(rows)
        + "\n\nPer trial: `LAW/trials.csv` and `LAW/trials.npz`.\n\n"
        + report.image_links(figures)
    )
    return report.Report(
        command="compare",
        summary=dict(laws=headline),
        markdown=markdown,
        config=identity,
        arrays=arrays,
        tables=tables,
        figures=tuple(figures),
    )
