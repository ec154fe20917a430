"""``jvs sweep``: a Monte Carlo sweep of a config's trials, resumable (:func:`sweep_study`), and
what ``jvs compare`` and ``jvs reproduce`` share with it: the draws, the size check, the run on
the one runner (:func:`run_sweep`), the per-trial files."""

from __future__ import annotations

import math
import os
import threading
from collections.abc import Callable, Sequence

import numpy as np

from jvs import outcomes
from jvs.app import config as cfgmod
from jvs.app import factory, report
from jvs.batch import stats
from jvs.batch.progress import Progress


def sweep_trials(cfg: cfgmod.Config, setup: factory.Setup, n: int | None = None):
    """The trials and named parameters of the ``sweep`` section (the first ``n`` draws when ``n``
    is given and the sweep has no grid: trial i's draws do not depend on how many are drawn)."""
    from jvs.batch import sampling

    sw = cfg.sweep
    if sw.grid.x is not None and n is None:
        return sampling.grid(
            sw.distribution, setup.scene, sw.grid.x, sw.grid.y, sw.grid.per_cell, seed=sw.seed, gains=setup.gains
        )
    return sampling.sample(sw.distribution, setup.scene, n or sw.n_trials, seed=sw.seed, gains=setup.gains)


def n_trials(cfg: cfgmod.Config) -> tuple[int, str]:
    """How many trials the ``sweep`` section asks for, and the key that sets it."""
    sw = cfg.sweep
    if sw.grid.x is not None and sw.grid.y is not None:
        return sw.grid.x.n * sw.grid.y.n * sw.grid.per_cell, "sweep.grid.per_cell"
    return sw.n_trials, "sweep.n_trials"


#: what a sweep holds per trial besides its draws: the metrics, the complete parameters written to
#: trials.npz and the CSV row, in bytes (an upper bound)
PER_TRIAL_OUTPUT_BYTES = 8 * 64
#: peak memory of drawing a batch, in multiples of the batch's own bytes (the draws, the batch,
#: its host copy)
DRAW_FACTOR = 4


def check_size(cfg: cfgmod.Config, setup: factory.Setup) -> None:
    """Refuse, before anything is drawn, a sweep whose trials would not fit in memory
    (:class:`jvs.app.config.ConfigError`, one line naming the key that sets the trial count)."""
    import jax

    from jvs.batch import sampling, sweep

    n, key = n_trials(cfg)
    # the bytes of two trials from their shapes and dtypes alone (nothing drawn or compiled)
    sw = cfg.sweep
    probe = jax.eval_shape(lambda: sampling.draws(sw.distribution, setup.scene, 2, seed=sw.seed, gains=setup.gains))
    per = sum(math.prod(x.shape) * np.dtype(x.dtype).itemsize for x in jax.tree.leaves(probe)) / 2
    need = n * (DRAW_FACTOR * per + PER_TRIAL_OUTPUT_BYTES)
    free = [b for b in (sweep.free_bytes(), sweep.host_free_bytes()) if b is not None]
    if free and need > min(free):
        raise cfgmod.ConfigError(
            f"{key}: {n} trials need about {sweep.gigabytes(need)} to draw and hold "
            f"({DRAW_FACTOR * per + PER_TRIAL_OUTPUT_BYTES:.0f} bytes each), more than the "
            f"{sweep.gigabytes(min(free))} free; run fewer (sweeps with other sweep.seed values add up)"
        )


def sweep_setup(cfg: cfgmod.Config) -> factory.Setup:
    """The setup of a sweep config, checked to fit in memory (:func:`check_size`) before anything
    is drawn or written."""
    check_workers(cfg)
    setup = factory.build(cfg)
    check_size(cfg, setup)
    return setup


def check_workers(cfg: cfgmod.Config) -> None:
    """``sweep.workers`` checked against this host (cores, backend) before anything is compiled
    or written: :class:`jvs.app.config.ConfigError` naming the key."""
    from jvs.batch import execution

    try:
        execution.resolve(cfg.sweep.workers)
    except ValueError as e:
        raise cfgmod.ConfigError(f"sweep.{e}") from None


def _unit(v: np.ndarray) -> np.ndarray:
    """Rows of ``v`` (N, 3) scaled to unit length; a zero row stays zero (no direction)."""
    norm = np.linalg.norm(v, axis=1, keepdims=True)
    return np.where(norm > 0, v / np.where(norm > 0, norm, 1.0), 0.0)


def trial_columns(trials) -> dict[str, np.ndarray]:
    """What every trial of a batch is, complete, from the batch itself: A_est (N, 3, 3); R̃ and the
    start rotation as rotation vectors (degrees) with their unit axes; T̃ and the start
    translation (m) with their unit directions; the pixel noise; the raw PRNG key (N, 2)."""
    import jax
    from scipy.spatial.transform import Rotation

    cal = trials.calibration

    def rotvec_deg(r):
        return Rotation.from_matrix(np.asarray(r, np.float64)).as_rotvec(degrees=True)

    r_tilde, start_rot = rotvec_deg(cal.r_tilde), rotvec_deg(trials.start.rot)
    t_tilde, start_trans = np.asarray(cal.t_tilde, np.float64), np.asarray(trials.start.trans, np.float64)
    key = trials.key
    if jax.dtypes.issubdtype(key.dtype, jax.dtypes.prng_key):
        key = jax.random.key_data(key)
    return dict(
        a_est=np.asarray(cal.a_est, np.float64),
        r_tilde_rotvec_deg=r_tilde,
        r_tilde_axis=_unit(r_tilde),
        t_tilde_m=t_tilde,
        t_tilde_dir=_unit(t_tilde),
        start_rotvec_deg=start_rot,
        start_rot_axis=_unit(start_rot),
        start_trans_m=start_trans,
        start_trans_dir=_unit(start_trans),
        noise_px=np.asarray(trials.noise_px, np.float64),
        key=np.asarray(key).astype(np.uint32),
    )


def trial_files(metrics: dict, params: dict, trials, name: str = "trials") -> dict:
    """The per-trial files of a batch: ``{"arrays": {NAME.npz: ...}, "tables": {NAME.csv: ...}}``.

    ``NAME.npz`` holds the metrics, the ``param_*`` draws, the complete trial columns
    (:func:`trial_columns`) and the outcome labels by code; ``NAME.csv`` one row per trial, the
    label beside the code, matrices and vectors one column per entry."""
    columns = trial_columns(trials)
    npz = dict(
        **metrics,
        **{f"param_{k}": np.asarray(v) for k, v in params.items()},
        **columns,
        outcome_names=np.asarray(outcomes.NAMES),
    )
    codes = np.asarray(metrics["outcome"])
    flat: dict[str, np.ndarray] = {"trial": np.arange(codes.size), "outcome": codes}
    flat["outcome_label"] = np.asarray(outcomes.NAMES, dtype=object)[codes]
    flat.update({k: np.asarray(v) for k, v in metrics.items() if k != "outcome"})
    flat.update({k: np.asarray(v) for k, v in params.items()})
    for col, v in columns.items():
        if v.ndim == 1:
            flat[col] = v
        elif col == "a_est":
            for r in range(3):
                for c in range(3):
                    flat[f"a_est_{r}{c}"] = v[:, r, c]
        else:
            suffixes = "xyz" if v.shape[1] == 3 else [str(j) for j in range(v.shape[1])]
            for j, sfx in enumerate(suffixes):
                flat[f"{col}_{sfx}"] = v[:, j]
    return dict(arrays={f"{name}.npz": npz}, tables={f"{name}.csv": flat})


def import_in_background(modules: Sequence[str]) -> threading.Thread:
    """Import ``modules`` on a thread of their own, started here (join it before relying on
    them): a study imports what its report needs while its main thread waits for the device.
    An import that fails there is left for the main thread's own import to raise."""
    import importlib

    def load() -> None:
        for name in modules:
            try:
                importlib.import_module(name)
            except Exception:  # noqa: BLE001 - the caller's own import raises it where it belongs
                pass

    thread = threading.Thread(target=load, name="jvs-imports", daemon=True)
    thread.start()
    return thread


def outcome_rows(codes: np.ndarray, steps: np.ndarray) -> tuple[list[str], dict]:
    """The report's outcome table, a failure at step 0 (the first image) apart from one in transit."""
    rows = ["| outcome | at step 0 | in transit | total |", "|---|---|---|---|"]
    split = {}
    for c in np.unique(codes):
        sel = codes == c
        at0, later = int((sel & (steps == 0)).sum()), int((sel & (steps > 0)).sum())
        split[outcomes.NAMES[c]] = dict(at_step_0=at0, in_transit=later)
        rows.append(f"| {outcomes.NAMES[c]} | {at0} | {later} | {at0 + later} |")
    return rows, split


def run_sweep(
    setup: factory.Setup,
    trials,
    sw,
    out_dir: str,
    progress: Progress,
    process: tuple[int, int] = (0, 1),
) -> dict:
    """:func:`jvs.batch.sweep.sweep` of a config's trials under the execution its ``sweep``
    section and the process layout ask for (:func:`jvs.batch.execution.from_settings`), chunks in
    ``out_dir`` (a rerun resumes); its errors as :class:`jvs.app.config.ConfigError`, one line
    naming the key. Returns the metrics (of all the trials, on every process)."""
    from jvs.batch import execution, sweep

    try:
        how = execution.from_settings(sw.workers, process)
    except ValueError as e:
        raise cfgmod.ConfigError(f"sweep.{e}") from None
    try:
        return sweep.sweep(
            setup.plant,
            setup.scene,
            trials,
            setup.loop,
            execution=how,
            chunk_size=sw.chunk_size,
            block_size=sw.block_size,
            out_dir=out_dir,
            progress=progress,
        )
    except sweep.TooLarge as e:
        raise cfgmod.ConfigError(f"sweep.{e}") from None
    except (ValueError, TimeoutError) as e:  # e.g. resuming into a folder that holds a different sweep
        raise cfgmod.ConfigError(f"output.dir: {e}") from None


def sweep_study(
    cfg: cfgmod.Config,
    out_dir: str,
    progress: Callable[[str], None] = lambda msg: None,
    setup: factory.Setup | None = None,
    bar: bool = False,
    process: tuple[int, int] = (0, 1),
) -> report.Report:
    """The sweep of ``cfg``'s ``sweep`` section.

    Args:
      cfg: the config.
      out_dir: the run folder: its ``config.yaml`` is written first and the chunks go to
        ``out_dir/chunks`` as they finish, so an interrupted sweep resumes when rerun.
      progress: called with a line of progress (and warnings).
      setup: :func:`sweep_setup` of ``cfg`` (None: built here).
      bar: a progress bar on stderr as well.
      process: ``(p, P)``: this process's index and the process count
        (:func:`jvs.batch.execution.initialize_from_env`); with P > 1 every process runs its block of
        the trials and returns the report of all of them, and only process 0 writes the folder's
        identity (the caller writes the report on process 0 alone).

    Returns:
      The report of ``jvs sweep``: the headline (convergence rate, outcome counts, failures at
      step 0 and in transit, the rate with and without a positive Theorem 1 margin),
      ``trials.npz`` and ``trials.csv`` (:func:`trial_files`), the maps (a grid) and the margin
      figure when ``output.figures``, the markdown and the config.
    """
    from jvs.batch import summary, sweep

    setup = setup or sweep_setup(cfg)
    trials, params = sweep_trials(cfg, setup)
    factory.check_reachable(setup, trials)
    n = sweep.batch_size(trials)
    hidden = factory.hidden_starts(setup, trials)
    if hidden.any():
        progress(
            f"warning: sweep.distribution: {int(hidden.sum())} of {n} starts do not see every target corner "
            "(behind the camera or outside the image); they end feature_lost at step 0 (the report counts "
            "them apart)"
        )
    sw = cfg.sweep
    identity = report.resolved(cfg, "sweep")
    if process[0] == 0:
        report.write_identity(out_dir, identity)
    progress(
        f"{n} trials of ≤ {setup.loop.max_steps} steps in chunks of {min(sw.chunk_size, n)} "
        f"(compiling first; interrupt and rerun the same command to resume)…"
    )
    chunks = os.path.join(out_dir, "chunks")
    tracker = Progress(n, progress, bar=bar)
    # what the report needs (trial_columns, the figures) is imported while the device runs the trials
    loading = import_in_background(["scipy.spatial.transform", *(["jvs.app.plotting"] if cfg.output.figures else [])])
    try:
        metrics = run_sweep(setup, trials, sw, chunks, tracker, process)
    finally:
        tracker.close()
        loading.join()
    codes, steps = metrics["outcome"], metrics["steps"]
    table, split = outcome_rows(codes, steps)
    failed = (codes != outcomes.CONVERGED) & (codes != outcomes.TIMEOUT)  # a time-out is slow, not lost
    pd = metrics["margin"] > 0
    converged = codes == outcomes.CONVERGED
    headline = dict(
        n_trials=int(codes.size),
        convergence_rate=stats.share(converged).value,
        outcomes=stats.outcome_counts(codes),
        failed_at_step_0=int((failed & (steps == 0)).sum()),
        failed_in_transit=int((failed & (steps > 0)).sum()),
        starts_not_seeing_the_target=int(hidden.sum()),
        outcomes_by_step=split,
        convergence_rate_pd=stats.share(converged[pd]).value if pd.any() else None,
        convergence_rate_not_pd=stats.share(converged[~pd]).value if (~pd).any() else None,
        n_pd=int(pd.sum()),
    )
    figures = []
    if cfg.output.figures:
        from jvs.app import plotting

        if sw.grid.x is not None and sw.grid.y is not None:
            gx, gy = sw.grid.x.name, sw.grid.y.name
            maps = lambda d: plotting.heatmaps(
                summary.grid_summary(metrics, params), gx, gy, os.path.join(d, "maps.png")
            )
            figures.append(report.Figure(("maps.png",), maps))
        margin = lambda d: plotting.margin_scatter({cfg.loop.estimator: metrics}, os.path.join(d, "margin.png"))
        figures.append(report.Figure(("margin.png",), margin))
    transit = np.flatnonzero(failed & (steps > 0))
    example = int(transit[0]) if transit.size else 0
    lines = [
        f"# jvs sweep\n\n{headline['n_trials']} trials; convergence rate {headline['convergence_rate']:.3f}; "
        f"{int((codes == outcomes.TIMEOUT).sum())} timed out; of the failures, {headline['failed_at_step_0']} "
        f"ended at step 0 (on the first image) and {headline['failed_in_transit']} in transit. "
        f"{int(hidden.sum())} starts did not see every target corner.\n",
        *table,
        "",
        "Per trial: `trials.csv` (outcome code and label, metrics, every drawn parameter) and `trials.npz`. "
        f"`jvs run --from-sweep {out_dir} --trial {example}` replays trial {example}"
        + (" (the first failure in transit)" if transit.size else "")
        + " with its trajectory and figures.",
    ]
    markdown = "\n".join(lines) + "\n\n" + report.image_links(figures)
    return report.Report(
        command="sweep",
        summary=headline,
        markdown=markdown,
        config=identity,
        figures=tuple(figures),
        **trial_files(metrics, params, trials),
    )
