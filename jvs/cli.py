"""The ``jvs`` command: ``jvs run``, ``jvs sweep``, ``jvs compare``, ``jvs reproduce``,
``jvs worst-case``, ``jvs sensitivity``, ``jvs design``, ``jvs plot``, ``jvs config``.

Each subcommand is a :class:`Command` in :data:`COMMANDS`; a new one (a worst-case search, a
benchmark) plugs in by adding an entry. Every command writes a run folder (default
``runs/<command>``, :func:`jvs.config.default_dir`)::

    RUN_DIR/config.yaml    the resolved config (every default spelled out), written first
    RUN_DIR/summary.json   headline numbers
    RUN_DIR/*.npz          per-trial (and, for ``run``, per-step) arrays
    RUN_DIR/*.csv          per-trial results, one row a trial (sweep, compare, reproduce)
    RUN_DIR/*.png          figures
    RUN_DIR/report.md      a short human-readable report; every command it names runs as printed

User errors (bad config, bad override, missing file, a sweep too large for memory) print one
line naming the key and value and exit with status 2, without a traceback. An interrupted
``jvs sweep`` or ``jvs compare`` resumes when the same command runs again.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import sys
from collections.abc import Callable

import numpy as np
import yaml

from jvs import config as cfgmod
from jvs import outcomes


@dataclasses.dataclass(frozen=True)
class Command:
    name: str
    help: str
    add_arguments: Callable[[argparse.ArgumentParser], None]
    run: Callable[[argparse.Namespace], int]


def _say(command: str, msg: str) -> None:
    """A progress line on stderr (also when it is not a terminal, e.g. in a log)."""
    print(f"jvs {command}: {msg}", file=sys.stderr, flush=True)


def _finite_or_none(value):
    """JSON has no ±Infinity or NaN: such a value is written as null."""
    if isinstance(value, dict):
        return {k: _finite_or_none(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_finite_or_none(v) for v in value]
    if isinstance(value, (float, np.floating)):
        return float(value) if np.isfinite(value) else None
    if isinstance(value, np.integer):
        return int(value)
    if isinstance(value, np.bool_):
        return bool(value)
    return value


#: what a command writes at the top of its run folder (replaced when the folder is reused)
_OUTPUT_GLOBS = ("config.yaml", "summary.json", "report.md", "*.png", "*.npz", "*.csv")


def _resolved(cfg: cfgmod.Config, command: str) -> dict:
    return dict(command=command, **cfgmod.to_dict(cfg, command))


def _prepare_out(cfg: cfgmod.Config, command: str, force: bool) -> str:
    """Check the run folder before any computation; returns it.

    A folder that holds a run of another command or another config is refused unless ``force``
    (then what that run wrote is removed); a rerun of the same command and config replaces its
    files (a sweep resumes from its chunks). A non-empty folder that holds no jvs run is refused
    unless ``force``.
    """
    import glob
    import shutil

    out = cfg.output.dir
    if os.path.exists(out) and not os.path.isdir(out):
        raise cfgmod.ConfigError(f"output.dir: {out!r} is a file, not a folder")
    if os.path.isdir(out) and os.listdir(out):
        old = None
        path = os.path.join(out, "config.yaml")
        if os.path.isfile(path):
            try:
                with open(path) as f:
                    old = yaml.safe_load(f)
            except (OSError, yaml.YAMLError):
                old = None
        if not isinstance(old, dict):
            if not force:
                raise cfgmod.ConfigError(
                    f"output.dir: {out!r} is not empty and holds no jvs run; use another --out, or --force to write there"
                )
        else:
            mine = _resolved(cfg, command)
            strip = lambda d: {k: v for k, v in d.items() if k != "output"}
            same = strip(old) == strip(mine)
            if not same and not force:
                what = f"`jvs {old.get('command', '?')}` run" + (
                    " of another config" if old.get("command") == command else ""
                )
                raise cfgmod.ConfigError(
                    f"output.dir: {out!r} holds a {what}; use another --out, or --force to replace it"
                )
            for pattern in _OUTPUT_GLOBS:
                for f in glob.glob(os.path.join(out, pattern)):
                    os.remove(f)
            if not same:  # another run's chunks (a sweep's, or each law's of a comparison)
                for chunks in [os.path.join(out, "chunks"), *glob.glob(os.path.join(out, "*", "chunks"))]:
                    shutil.rmtree(chunks, ignore_errors=True)
    try:
        os.makedirs(out, exist_ok=True)
        probe = os.path.join(out, f".jvs-write-test.{os.getpid()}")
        with open(probe, "w"):
            pass
        os.remove(probe)
    except OSError as e:
        raise cfgmod.ConfigError(f"output.dir: cannot write to {out!r}: {e.strerror or e}") from None
    return out


def _write_identity(out: str, cfg: cfgmod.Config, command: str) -> None:
    """The run's resolved config, written before any long computation: an interrupted run's folder
    is then recognised by a rerun of the same command (which resumes or replaces it)."""
    from jvs import store

    os.makedirs(out, exist_ok=True)
    text = yaml.safe_dump(_resolved(cfg, command), sort_keys=False)
    store.atomic_write(os.path.join(out, "config.yaml"), lambda fh: fh.write(text.encode()))


def _print_json(obj) -> None:
    """Standard JSON on stdout: ±inf and NaN are written as null (``json`` would write -Infinity)."""
    print(json.dumps(_finite_or_none(obj), indent=2, allow_nan=False))


def _write_common(out: str, cfg: cfgmod.Config, command: str, summary: dict, report: str) -> None:
    _write_identity(out, cfg, command)
    with open(os.path.join(out, "summary.json"), "w") as f:
        json.dump(_finite_or_none(summary), f, indent=2, allow_nan=False)
    with open(os.path.join(out, "report.md"), "w") as f:
        f.write(report)


def _load(args, command: str) -> cfgmod.Config:
    data = cfgmod.read_yaml(args.config)
    if data is None:
        _say(command, f"{args.config} is empty: every key takes its default (`jvs config --for {command}` lists them)")
    cfg = cfgmod.from_dict(data, list(args.overrides), command)
    if getattr(args, "out", None):
        cfg = dataclasses.replace(cfg, output=dataclasses.replace(cfg.output, dir=args.out))
    for warning in cfgmod.warnings_of(cfg, command):
        _say(command, f"warning: {warning}")
    return cfg


def _config_args(p: argparse.ArgumentParser, required: bool = True) -> None:
    p.add_argument("config", nargs=None if required else "?", help="YAML config file")
    p.add_argument("overrides", nargs="*", help="dotted overrides, e.g. loop.horizon.max_steps=200")
    p.add_argument("--out", help="run folder (overrides output.dir)")
    p.add_argument("--force", action="store_true", help="replace a run folder that holds another run")


class _Progress:
    """``on_chunk`` and ``on_resume`` callbacks of a sweep: a line per chunk with the count of
    trials done (those of a resumed run's chunks included) and an ETA from this run's rate."""

    def __init__(self, command: str, total: int, label: str = ""):
        import time

        self.command, self.total, self.label = command, total, label
        self.done = self.resumed_from = 0
        self.t0, self.time = time.monotonic(), time.monotonic

    def resumed(self, chunks: int, n_chunks: int, trials: int) -> None:
        self.done = self.resumed_from = trials
        self.t0 = self.time()
        _say(self.command, f"{self.label}resuming: {chunks} of {n_chunks} chunks done ({trials}/{self.total} trials)")

    def __call__(self, i: int, data: dict) -> None:
        self.done += len(data["outcome"])
        rate = (self.done - self.resumed_from) / max(self.time() - self.t0, 1e-9)
        eta = (self.total - self.done) / rate if rate > 0 else float("nan")
        _say(self.command, f"{self.label}chunk {i}: {self.done}/{self.total} trials (ETA {eta:.0f} s)")


def _non_negative_int(text):
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected an int, got {text!r}") from None
    if value < 0:
        raise argparse.ArgumentTypeError(f"must be ≥ 0, got {text}")
    return value


def _positive(kind):
    def parse(text):
        try:
            value = kind(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected a {kind.__name__}, got {text!r}") from None
        if not value > 0:
            raise argparse.ArgumentTypeError(f"must be > 0, got {text}")
        return value

    return parse


# --------------------------------------------------------------------------- run


def _run_config(cfg: cfgmod.Config) -> cfgmod.Config:
    """The config ``jvs run`` runs and records: the trajectory is saved (the figures need it)."""
    return dataclasses.replace(cfg, loop=cfg.loop.with_trajectory())


def _cmd_run(args) -> int:
    recorded = None
    if args.from_sweep is not None:
        cfg, recorded = _from_sweep_config(args)
    else:
        if args.trial is not None:
            raise cfgmod.ConfigError("--trial: names a trial of --from-sweep DIR; give --from-sweep too")
        if args.config is None:
            raise cfgmod.ConfigError("config: give a YAML config file, or --from-sweep DIR --trial I")
        cfg = _load(args, "run")
    cfg = _run_config(cfg)
    out = _prepare_out(cfg, "run", args.force)
    summary = _run_one(cfg, out, recorded=recorded)
    _print_json(summary)
    print(f"wrote {out}")
    return 0


def _corners_in_front(setup: cfgmod.Setup, trial, traj: dict) -> np.ndarray:
    """(T, N) bool: target corner i in front of the true camera at step t (from the tool poses)."""
    from jvs import camera

    mount = camera.mount_pose(trial.calibration)
    r_m, t_m = np.asarray(mount.rot, np.float64), np.asarray(mount.trans, np.float64)
    r_t, t_t = np.asarray(traj["tool_rot"], np.float64), np.asarray(traj["tool_trans"], np.float64)
    r_c = r_t @ r_m  # camera in the world: tool ∘ mount
    t_c = np.einsum("tij,j->ti", r_t, t_m) + t_t
    corners = np.asarray(setup.scene.target.corners, np.float64)
    depth = np.einsum("tij,tni->tnj", r_c, corners[None] - t_c[:, None])[..., 2]  # Rᵀ (P − t), z
    return depth > 1e-6


def _goal_image_valid(setup: cfgmod.Setup, trial) -> bool:
    """Whether every feature of the trial's goal image was measured (image mode tracks it)."""
    import jax

    from jvs import loop

    return bool(jax.jit(loop.prepare)(setup.scene, trial, setup.loop).ctx.goal.valid)


def _why(setup: cfgmod.Setup, trial, result, hidden: bool) -> str:
    """The outcome in words; a loss at step 0 says which image lost the features."""
    code, steps = int(result.outcome), int(result.steps)
    message = outcomes.Outcome(code).message
    if code != outcomes.FEATURE_LOST or steps > 0:
        return message
    if hidden:
        return "the camera at the start does not see every target corner (behind it or outside the image)"
    if setup.scene.imaging is not None and not _goal_image_valid(setup, trial):
        return "the tracker could not measure every corner and edge of the goal image (image mode)"
    return "the first image did not show every feature"


def _run_one(cfg: cfgmod.Config, out: str, recorded: dict | None = None, command: str = "run") -> dict:
    """One trial of a run config into the folder ``out`` (``config.yaml``, ``summary.json``,
    ``report.md``, ``trajectory.npz``, figures): what ``jvs run`` writes. Returns the summary.

    ``recorded``: a sweep's result for this trial (``jvs run --from-sweep``), reported beside.
    """
    import jax

    from jvs import loop, plotting

    setup = cfgmod.build(cfg)
    trial = cfgmod.build_trial(cfg, setup)
    cfgmod.check_reachable(setup, trial)
    hidden = bool(cfgmod.hidden_starts(setup, trial)[0])
    if hidden:
        _say(
            command,
            "warning: trial: from the start the camera does not see every target corner (behind it or "
            "outside the image); the trial ends feature_lost at step 0",
        )
    lp = setup.loop
    _say(command, f"compiling and running one trial of {lp.max_steps} steps ({cfg.plant.kind} plant)…")
    result = jax.jit(loop.run_trial)(setup.plant, setup.scene, trial, lp)
    traj = {k: np.asarray(v) for k, v in result.trajectory.items()}
    traj["corners_in_front"] = _corners_in_front(setup, trial, traj)
    stop = loop.stop_d_px(lp)
    cam_ = setup.scene.camera
    np.savez(
        os.path.join(out, "trajectory.npz"),
        dt=lp.dt,
        stop_d_px=np.nan if stop is None else stop,
        image_size=np.array([cam_.width, cam_.height]),
        **traj,
    )
    summary = dict(
        outcome=outcomes.NAMES[int(result.outcome)],
        outcome_message=_why(setup, trial, result, hidden),
        steps=int(result.steps),
        rot_err_deg=float(result.rot_err_deg),
        trans_err_mm=float(result.trans_err_mm),
        d_final_px=float(result.d_final),
        lyap_rate_max=float(result.lyap_rate_max),
    )
    if recorded is not None:
        summary["sweep"] = recorded
    figures = []
    if cfg.output.figures:
        figures = plotting.run_figures(traj, lp.dt, out, stop_d_px=stop, image_size=(cam_.width, cam_.height))
        if setup.scene.imaging is not None:
            figures.append(_image_frames(setup, trial, traj, int(result.steps), os.path.join(out, "frames.png")))
    again = f"`jvs run {os.path.join(out, 'config.yaml')}` runs it again; `jvs plot {out}` redraws the figures."
    sweep_line = ""
    if recorded is not None:
        sweep_line = (
            f"The sweep in `{recorded['dir']}` recorded trial {recorded['trial']} as **{recorded['outcome']}** "
            f"after {recorded['steps']} steps, {recorded['rot_err_deg']:.3f}° / {recorded['trans_err_mm']:.2f} mm "
            "(a single trial compiles to another program than the sweep's block of trials, and a closed loop "
            "can turn last-bit differences into other step counts).\n\n"
        )
    report = (
        f"# jvs run\n\nOutcome **{summary['outcome']}** after {summary['steps']} steps "
        f"({summary['steps'] * lp.dt:.2f} s): {summary['outcome_message']}. Final error at the tool: "
        f"{summary['rot_err_deg']:.3f}° / {summary['trans_err_mm']:.2f} mm; final d(T) "
        f"{summary['d_final_px']:.2f} px.\n\n"
        + sweep_line
        + again
        + "\n\n"
        + "".join(f"![]({os.path.basename(f)})\n" for f in figures)
    )
    _write_common(out, cfg, "run", summary, report)
    return summary


def _from_sweep_config(args) -> tuple[cfgmod.Config, dict]:
    """The run config of trial ``args.trial`` of the sweep folder ``args.from_sweep``: the sweep's
    camera, target, loop, control and plant, the trial as drawn (A_est, R̃, T̃, start, noise and its
    PRNG key), the folder ``DIR/trial_I`` (or ``--out``); and the sweep's result for that trial."""
    src = args.from_sweep
    if args.config is not None:
        raise cfgmod.ConfigError(f"config: {args.config!r} given with --from-sweep (the sweep's config is used)")
    path = os.path.join(src, "config.yaml")
    if not os.path.isfile(path):
        raise cfgmod.ConfigError(f"--from-sweep: {src!r} holds no sweep (no config.yaml)")
    data = cfgmod.read_yaml(path)
    if not isinstance(data, dict) or data.get("command") != "sweep":
        what = data.get("command") if isinstance(data, dict) else None
        raise cfgmod.ConfigError(f"--from-sweep: {src!r} holds a `jvs {what}` run, not a `jvs sweep` run")
    npz = os.path.join(src, "trials.npz")
    if not os.path.isfile(npz):
        raise cfgmod.ConfigError(
            f"--from-sweep: the sweep in {src!r} has not finished (no trials.npz); rerun it to finish it"
        )
    with np.load(npz) as z:
        if "a_est" not in z:
            raise cfgmod.ConfigError(f"--from-sweep: {npz!r} lacks the per-trial calibration (a_est); rerun the sweep")
        n = int(z["outcome"].shape[0])
        i = args.trial
        if i is None or not 0 <= i < n:
            raise cfgmod.ConfigError(f"--trial: expected a trial index in [0, {n}) of the sweep, got {i}")
        trial = dict(
            a_est=z["a_est"][i].tolist(),
            r_tilde_rotvec_deg=z["r_tilde_rotvec_deg"][i].tolist(),
            t_tilde_m=z["t_tilde_m"][i].tolist(),
            start_rotvec_deg=z["start_rotvec_deg"][i].tolist(),
            start_trans_m=z["start_trans_m"][i].tolist(),
            noise_px=float(z["noise_px"][i]),
            key=[int(k) for k in z["key"][i]],
        )
        recorded = dict(
            dir=src,
            trial=i,
            outcome=outcomes.NAMES[int(z["outcome"][i])],
            steps=int(z["steps"][i]),
            rot_err_deg=float(z["rot_err_deg"][i]),
            trans_err_mm=float(z["trans_err_mm"][i]),
        )
    run = {k: v for k, v in data.items() if k in cfgmod.USES["run"] and k not in ("trial", "output")}
    # a replay is for looking at one trial: figures on (output.figures=false turns them off)
    run.update(trial=trial, output=dict(dir=args.out or os.path.join(src, f"trial_{i}"), figures=True))
    return cfgmod.from_dict(run, list(args.overrides), "run"), recorded


def _run_args(p):
    _config_args(p, required=False)
    p.add_argument(
        "--from-sweep",
        dest="from_sweep",
        metavar="DIR",
        help="replay one trial of this `jvs sweep` folder, with figures",
    )
    p.add_argument("--trial", type=_non_negative_int, help="the trial index to replay (with --from-sweep)")


def _image_frames(setup: cfgmod.Setup, trial, traj: dict, steps: int, path: str) -> str:
    """First, middle and last rendered frame of an image-mode run, with the tracked corners."""
    import jax.numpy as jnp

    from jvs import camera, lie, plotting, render

    mount = camera.mount_pose(trial.calibration)
    frames = []
    for label, i in (("first", 0), ("middle", max(steps, 1) // 2), ("last", max(steps - 1, 0))):
        tool = lie.Pose(jnp.asarray(traj["tool_rot"][i]), jnp.asarray(traj["tool_trans"][i]))
        image = render.render_image(
            setup.scene.camera, tool.compose(mount), setup.scene.target, setup.scene.imaging.render
        )
        frames.append((np.asarray(image), traj["corners"][i], f"{label} frame (step {i})"))
    return plotting.image_frames(frames, path)


# --------------------------------------------------------------------------- sweep


def _sweep_trials(cfg: cfgmod.Config, setup: cfgmod.Setup, n: int | None = None):
    """The trials and named parameters of the ``sweep`` section (the first ``n`` draws when ``n``
    is given and the sweep has no grid: trial i's draws do not depend on how many are drawn)."""
    from jvs import sampling

    sw = cfg.sweep
    if sw.grid.x is not None and n is None:
        return sampling.grid(
            sw.distribution, setup.scene, sw.grid.x, sw.grid.y, sw.grid.per_cell, seed=sw.seed, gains=setup.gains
        )
    return sampling.sample(sw.distribution, setup.scene, n or sw.n_trials, seed=sw.seed, gains=setup.gains)


def _n_trials(cfg: cfgmod.Config) -> tuple[int, str]:
    """How many trials the ``sweep`` section asks for, and the key that sets it."""
    sw = cfg.sweep
    if sw.grid.x is not None and sw.grid.y is not None:
        return sw.grid.x.n * sw.grid.y.n * sw.grid.per_cell, "sweep.grid.per_cell"
    return sw.n_trials, "sweep.n_trials"


#: what a sweep holds per trial besides its draws: the metrics, the complete parameters written to
#: trials.npz and the CSV row, in bytes (an upper bound)
_PER_TRIAL_OUTPUT_BYTES = 8 * 64
#: peak memory of drawing a batch, in multiples of the batch's own bytes (the draws, the batch,
#: its host copy)
_DRAW_FACTOR = 4


def _check_size(cfg: cfgmod.Config, setup: cfgmod.Setup, command: str) -> None:
    """Refuse, before anything is drawn, a sweep whose trials would not fit in memory (one line
    naming the key that sets the trial count)."""
    import jax

    from jvs import sweep

    n, key = _n_trials(cfg)
    probe, params = _sweep_trials(cfg, setup, n=2)
    per = sum(np.asarray(x).nbytes for x in jax.tree.leaves(probe)) / 2
    per += sum(np.asarray(v).nbytes for v in params.values()) / 2
    need = n * (_DRAW_FACTOR * per + _PER_TRIAL_OUTPUT_BYTES)
    free = [b for b in (sweep.free_bytes(), sweep.host_free_bytes()) if b is not None]
    if free and need > min(free):
        raise cfgmod.ConfigError(
            f"{key}: {n} trials need about {sweep.gigabytes(need)} to draw and hold "
            f"({_DRAW_FACTOR * per + _PER_TRIAL_OUTPUT_BYTES:.0f} bytes each), more than the "
            f"{sweep.gigabytes(min(free))} free; run fewer (sweeps with other sweep.seed values add up)"
        )


def _unit(v: np.ndarray) -> np.ndarray:
    """Rows of ``v`` (N, 3) scaled to unit length; a zero row stays zero (no direction)."""
    norm = np.linalg.norm(v, axis=1, keepdims=True)
    return np.where(norm > 0, v / np.where(norm > 0, norm, 1.0), 0.0)


def _trial_columns(trials) -> dict[str, np.ndarray]:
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


def _write_trials(out: str, metrics: dict, params: dict, trials, name: str = "trials") -> tuple[str, str]:
    """``NAME.npz`` (the metrics, ``param_*`` draws, the complete trial columns and the outcome
    labels by code) and ``NAME.csv`` (one row per trial, the label beside the code)."""
    import csv

    columns = _trial_columns(trials)
    npz = os.path.join(out, f"{name}.npz")
    np.savez(
        npz,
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

    def plain(v: np.ndarray) -> list:  # Python values: csv writes floats by repr (exact)
        if v.dtype == object:
            return v.tolist()
        if np.issubdtype(v.dtype, np.floating):
            return v.astype(np.float64).tolist()
        return v.astype(np.int64).tolist()

    path = os.path.join(out, f"{name}.csv")
    with open(path, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(list(flat))
        w.writerows(zip(*(plain(np.asarray(v)) for v in flat.values())))
    return npz, path


def _outcome_rows(codes: np.ndarray, steps: np.ndarray) -> tuple[list[str], dict]:
    """The report's outcome table, a failure at step 0 (the first image) apart from one in transit."""
    rows = ["| outcome | at step 0 | in transit | total |", "|---|---|---|---|"]
    split = {}
    for c in np.unique(codes):
        sel = codes == c
        at0, later = int((sel & (steps == 0)).sum()), int((sel & (steps > 0)).sum())
        split[outcomes.NAMES[c]] = dict(at_step_0=at0, in_transit=later)
        rows.append(f"| {outcomes.NAMES[c]} | {at0} | {later} | {at0 + later} |")
    return rows, split


def _cmd_sweep(args) -> int:
    from jvs import plotting, summary, sweep

    cfg = _load(args, "sweep")
    setup = cfgmod.build(cfg)
    _check_size(cfg, setup, "sweep")  # before the folder is made: a refused sweep leaves nothing
    out = _prepare_out(cfg, "sweep", args.force)
    trials, params = _sweep_trials(cfg, setup)
    cfgmod.check_reachable(setup, trials)
    n = sweep.batch_size(trials)
    hidden = cfgmod.hidden_starts(setup, trials)
    if hidden.any():
        _say(
            "sweep",
            f"warning: sweep.distribution: {int(hidden.sum())} of {n} starts do not see every target corner "
            "(behind the camera or outside the image); they end feature_lost at step 0 (the report counts "
            "them apart)",
        )
    sw = cfg.sweep
    _write_identity(out, cfg, "sweep")
    _say(
        "sweep",
        f"{n} trials of ≤ {setup.loop.max_steps} steps in chunks of {min(sw.chunk_size, n)} "
        f"(compiling first; interrupt and rerun the same command to resume)…",
    )
    progress = _Progress("sweep", n)
    metrics = _run_sweep(setup, trials, sw, os.path.join(out, "chunks"), progress)
    _write_trials(out, metrics, params, trials)
    codes, steps = metrics["outcome"], metrics["steps"]
    counts = {outcomes.NAMES[c]: int((codes == c).sum()) for c in np.unique(codes)}
    table, split = _outcome_rows(codes, steps)
    failed = (codes != outcomes.CONVERGED) & (codes != outcomes.TIMEOUT)  # a time-out is slow, not lost
    pd = metrics["margin"] > 0
    headline = dict(
        n_trials=int(codes.size),
        convergence_rate=float(np.mean(codes == outcomes.CONVERGED)),
        outcomes=counts,
        failed_at_step_0=int((failed & (steps == 0)).sum()),
        failed_in_transit=int((failed & (steps > 0)).sum()),
        starts_not_seeing_the_target=int(hidden.sum()),
        outcomes_by_step=split,
        convergence_rate_pd=float(np.mean(codes[pd] == outcomes.CONVERGED)) if pd.any() else None,
        convergence_rate_not_pd=float(np.mean(codes[~pd] == outcomes.CONVERGED)) if (~pd).any() else None,
        n_pd=int(pd.sum()),
    )
    figures = []
    if cfg.output.figures:
        if sw.grid.x is not None and sw.grid.y is not None:
            summaries = summary.grid_summary(metrics, params)
            figures.append(plotting.heatmaps(summaries, sw.grid.x.name, sw.grid.y.name, os.path.join(out, "maps.png")))
        figures.append(plotting.margin_scatter({cfg.loop.estimator: metrics}, os.path.join(out, "margin.png")))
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
        f"`jvs run --from-sweep {out} --trial {example}` replays trial {example}"
        + (" (the first failure in transit)" if transit.size else "")
        + " with its trajectory and figures.",
    ]
    report = "\n".join(lines) + "\n\n" + "".join(f"![]({os.path.basename(f)})\n" for f in figures)
    _write_common(out, cfg, "sweep", headline, report)
    _print_json(headline)
    print(f"wrote {out}")
    return 0


def _run_sweep(setup: cfgmod.Setup, trials, sw, out_dir: str, progress) -> dict:
    """:func:`jvs.sweep.sweep` of a config's trials; its errors as one line naming the key."""
    from jvs import sweep

    try:
        return sweep.sweep(
            setup.plant,
            setup.scene,
            trials,
            setup.loop,
            chunk_size=sw.chunk_size,
            block_size=sw.block_size,
            out_dir=out_dir,
            progress=sys.stderr.isatty(),
            on_chunk=progress,
            on_resume=progress.resumed,
        )
    except sweep.TooLarge as e:
        raise cfgmod.ConfigError(f"sweep.{e}") from None
    except ValueError as e:  # e.g. resuming into a folder that holds a different sweep
        raise cfgmod.ConfigError(f"output.dir: {e}") from None


# --------------------------------------------------------------------------- reproduce


def _reproduce_config(args) -> cfgmod.Config:
    """The config of ``jvs reproduce``: the paper's section 3 settings first (``--modern``: jvs's
    method for the loop), the user's config and overrides on top."""
    from jvs import paper

    data = dict(loop=dict(horizon=dict(max_steps=600)), plant=dict(kind=args.plant), output=dict(dir=args.out))
    if args.paper_settings:
        data["loop"] = dict(preset="paper")
        data["trial"] = dict(noise_px=paper.NOISE_PX)
    if args.modern and args.handover:
        raise cfgmod.ConfigError("--modern, --handover: give one of them (each names a recipe)")
    if args.modern:
        data["loop"] = dict(preset="modern")
    if args.handover:
        data["loop"] = dict(preset="handover")
    if args.max_steps is not None:
        data["loop"]["horizon"] = dict(max_steps=args.max_steps)
    data["loop"]["rollout"] = dict(kind="refill")  # each set runs as a queue: it costs the steps its trials take
    if args.config:
        data = cfgmod.merge(data, cfgmod.read_yaml(args.config))
    return cfgmod.from_dict(data, list(args.overrides), "reproduce")


def _cmd_reproduce(args) -> int:
    import jax

    from jvs import loop, paper, plotting

    cfg = _reproduce_config(args)
    out = _prepare_out(cfg, "reproduce", args.force)
    setup = cfgmod.build(cfg)
    plant, scene, gains, lcfg = setup.plant, setup.scene, setup.gains, setup.loop
    run = jax.jit(lambda tr: loop.run_batch(plant, scene, tr, lcfg))
    rows, summary, per_trial = [], {}, []
    for i, ts in enumerate(paper.SETS):
        _say(
            "reproduce",
            f"set {i + 1}/{len(paper.SETS)} ({ts.name}): {ts.n_trials} trials"
            + (f" + {args.trials}" if args.trials > 0 else "")
            + f" on the {cfg.plant.kind} plant…",
        )
        # distinct seeds for every (seed, set, size): seed s never reuses another's draws
        # starts that see the whole target, as a real trial begins (paper.trials_for)
        trials = paper.trials_for(
            ts, ts.n_trials, 100 * cfg.trial.seed + 2 * i, gains, cfg.trial.noise_px, visible_in=scene
        )
        cfgmod.check_reachable(setup, trials)
        small = paper.summarize(run(trials))
        large, arrays = None, None
        if args.trials > 0:
            trials = paper.trials_for(
                ts, args.trials, 100 * cfg.trial.seed + 2 * i + 1, gains, cfg.trial.noise_px, visible_in=scene
            )
            cfgmod.check_reachable(setup, trials)
            res = run(trials)
            large = paper.summarize(res)
            arrays = {
                k: np.asarray(getattr(res, k)) for k in ("outcome", "steps", "rot_err_deg", "trans_err_mm", "d_final")
            }
            _write_trials(out, arrays, {}, trials, name=f"set{i + 1}")  # set{i}.npz and set{i}.csv
        per_trial.append((ts, arrays))
        rows.append((ts, small, large))
        summary[ts.name] = dict(paper_size=small, large=large)
    table = paper.table(rows)
    figures = plotting.reproduce_figures(per_trial, out) if cfg.output.figures else []
    rule = f"estimator `{lcfg.estimator}`; " + loop.describe(lcfg)
    report = (
        "# The paper's section 3 in simulation\n\n"
        f"Plant `{cfg.plant.kind}`; pixel noise σ = {cfg.trial.noise_px} px on every corner and edge "
        f"sample; {lcfg.samples_per_edge} samples per edge; {rule}; at most {lcfg.max_steps} steps of "
        f"{lcfg.dt} s. Every start sees the whole target. Errors at the end effector, degrees / "
        "millimetres.\n\n" + table + "\n\n" + "".join(f"![]({os.path.basename(f)})\n" for f in figures)
    )
    _write_common(out, cfg, "reproduce", summary, report)
    print(table)
    print(f"wrote {out}")
    return 0


def _reproduce_args(p):
    p.add_argument("overrides", nargs="*", help="dotted overrides, e.g. trial.noise_px=0.2")
    p.add_argument("--config", help="a YAML config (sections loop, control, plant, output; trial.seed, trial.noise_px)")
    p.add_argument(
        "--no-paper-settings",
        dest="paper_settings",
        action="store_false",
        help="use the config's noise, stop rule and samples instead of the paper's",
    )
    p.add_argument("--plant", default="arm", choices=cfgmod.PLANTS, help="plant (default: the pure-JAX Puma arm)")
    p.add_argument(
        "--trials", type=_non_negative_int, default=1000, help="trials per set for the large-n statistics (0: skip)"
    )
    p.add_argument(
        "--modern",
        action="store_true",
        help="jvs's method at the paper's task (the `modern` recipe of jvs.recipes: vanishing_f, averaged goal image, "
        "noise-aware stop, look-and-move); the noise stays the paper's unless --no-paper-settings",
    )
    p.add_argument(
        "--handover",
        action="store_true",
        help="the hand-over recipe of jvs.recipes (the paper's law far from the goal, image-based servoing on the "
        "goal image near it; docs/robustness.md, 'Precise and fast')",
    )
    p.add_argument(
        "--max-steps",
        type=_positive(int),
        default=None,
        dest="max_steps",
        help="step limit (600; 10000 with --modern, 1000 with --handover)",
    )
    p.add_argument("--out", default="runs/reproduce", help="run folder")
    p.add_argument("--force", action="store_true", help="replace a run folder that holds another run")


# --------------------------------------------------------------------------- worst case


def _worst_case_setup(cfg: cfgmod.Config):
    """What `jvs worst-case`, `jvs sensitivity` and `jvs design` build from a config: the dtype
    (``worst_case.dtype``; ``auto`` by the horizon), the setup, the base trial (checked reachable)
    and the loop with the stop rule off (a fixed horizon makes the objective smooth)."""
    import jax
    import jax.numpy as jnp

    from jvs import worst_case

    dtype = cfg.worst_case.dtype_for(cfg.loop.max_steps)
    if dtype == jnp.float64:
        jax.config.update("jax_enable_x64", True)
    setup = cfgmod.build(cfg, dtype)
    base = cfgmod.build_trial(cfg, setup)
    cfgmod.check_reachable(setup, base)
    return dtype, setup, base, worst_case.search_loop_config(setup.loop)


def _cmd_worst_case(args) -> int:
    import dataclasses as dc

    import jax.numpy as jnp

    from jvs import plotting, worst_case

    # the shortcut options are overrides of the worst_case section (the run folder records them)
    for flag, key in (("starts", "n_starts"), ("iterations", "iterations"), ("learning_rate", "learning_rate")):
        if getattr(args, flag) is not None:
            args.overrides = [*args.overrides, f"worst_case.{key}={getattr(args, flag)}"]
    if args.objective is not None:
        args.overrides = [*args.overrides, f"worst_case.objective={args.objective}"]
    if args.anywhere:
        args.overrides = [*args.overrides, "worst_case.constraint=none"]
    cfg = _load(args, "worst-case")
    out = _prepare_out(cfg, "worst-case", args.force)
    wc = cfg.worst_case
    settings = wc
    dtype, setup, base, lcfg = _worst_case_setup(cfg)
    _say(
        "worst-case",
        f"{settings.n_starts} starts × {settings.iterations} iterations of {settings.objective} through "
        f"{lcfg.max_steps}-step rollouts, {jnp.dtype(dtype).name}, constraint {settings.constraint} "
        "(compiling first)…",
    )
    progress = {"best": -np.inf}

    def on_iteration(i, values, feasible):
        v = np.where(np.asarray(feasible) & np.isfinite(np.asarray(values)), np.asarray(values), -np.inf)
        progress["best"] = max(progress["best"], float(v.max()))
        _say(
            "worst-case",
            f"iteration {i + 1}/{settings.iterations}: best feasible {progress['best']:.4g}, "
            f"{int(np.sum(np.asarray(feasible)))}/{settings.n_starts} candidates feasible",
        )

    res = worst_case.search(
        setup.plant, setup.scene, base, lcfg, settings, seed=cfg.trial.seed, on_iteration=on_iteration
    )
    nonfinite = int(np.sum(np.asarray(res.nonfinite_grad)))
    if nonfinite:
        _say(
            "worst-case", f"warning: {nonfinite} non-finite gradient entries (zeroed for their update; see search.npz)"
        )
    value = np.asarray(res.value)
    order = np.argsort(-np.where(np.isfinite(value), value, -np.inf))
    starts = [
        dict(
            value=float(res.value[i]),
            margin=float(res.margin[i]),
            outcome=outcomes.NAMES[int(res.outcome[i])],
            # a trial that lost its features froze there: its value is not a convergence error
            failed=int(res.outcome[i]) != outcomes.Outcome.TIMEOUT,
            **{name: float(res.z[i, j]) for j, name in enumerate(worst_case.PARAMS)},
        )
        for i in order
    ]
    w = starts[0]
    z_worst = np.asarray(res.z[order[0]])
    gamma_bound = float(worst_case.gamma_bound_of(z_worst, setup.scene, base.gains))
    # the worst calibration replayed as a `jvs run` folder (the replay is that run: its config
    # runs again as printed), over replay_factor × the horizon with the config's stop rule
    run_dir = os.path.join(out, "worst_run")
    os.makedirs(run_dir, exist_ok=True)
    trial_section = {k: getattr(cfg.trial, k) for k in ("start_rotvec_deg", "start_trans_m", "noise_px", "seed")}
    trial_cfg = cfgmod.TrialConfig(
        **{
            k: tuple(tuple(r) for r in v) if k == "a_est" else (tuple(v) if isinstance(v, list) else v)
            for k, v in worst_case.run_config_of(z_worst, setup.scene.camera.a, trial_section).items()
        }
    )
    run_cfg = _run_config(
        dc.replace(
            cfg,
            trial=trial_cfg,
            loop=cfg.loop.with_horizon(lcfg.max_steps * wc.replay_factor),
            output=dc.replace(cfg.output, dir=run_dir),
        )
    )
    replay = _run_one(run_cfg, run_dir, command="worst-case")
    replay_info = dict(
        horizon_steps=lcfg.max_steps * wc.replay_factor,
        outcome=replay["outcome"],
        steps=replay["steps"],
        time_s=replay["steps"] * lcfg.dt,
        rot_err_deg=replay["rot_err_deg"],
        trans_err_mm=replay["trans_err_mm"],
        lyap_rate_max=replay["lyap_rate_max"],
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
        feasible_fraction=float(np.mean(np.asarray(res.feasible))),
        nonfinite_grad_entries=nonfinite,
        wall_s=float(res.wall_s[-1]),
        worst=dict(w, gamma_bound=gamma_bound, gamma=setup.loop.gamma, replay=replay_info),
        starts=starts,
    )
    np.savez(
        os.path.join(out, "search.npz"),
        **{k: np.asarray(getattr(res, k)) for k in (f.name for f in dc.fields(res))},
        params=np.asarray(worst_case.PARAMS),
    )
    figures = []
    if cfg.output.figures:
        figures = plotting.worst_case_figures(np.asarray(res.history), out, settings.objective)
        figures += [os.path.join(run_dir, f) for f in ("features.png", "errors.png")]
    where = {"project": "inside Theorem 1's set", "penalty": "with a penalty outside Theorem 1's set"}
    conv = (
        f"converges after {replay_info['time_s']:.2f} s ({replay_info['steps']} steps)"
        if replay_info["outcome"] == "converged"
        else f"ends {replay_info['outcome']} after {replay_info['time_s']:.2f} s"
    )
    report = (
        f"# jvs worst-case\n\nObjective `{settings.objective}`: {summary['units']}; searched "
        f"{where.get(settings.constraint, 'anywhere in the box')} ({summary['dtype']}, stop rule off, "
        f"{summary['horizon_s']:.2f} s horizon). The worst point found: **{w['value']:.4g}**, outcome "
        f"{w['outcome']}{' (a failure: the value is where the trial stopped)' if w['failed'] else ''}, Theorem 1 "
        f"margin {w['margin']:.4f}, γ bound {gamma_bound:.3g} (loop γ = {setup.loop.gamma:g}). Replayed as a jvs run "
        f"(float32) over {wc.replay_factor}× the horizon with the stop rule it {conv}, final tool error "
        f"{replay_info['rot_err_deg']:.3g}° / {replay_info['trans_err_mm']:.3g} mm "
        f"(`{run_dir}`: `jvs run {os.path.join(run_dir, 'config.yaml')}` runs it again). "
        f"{summary['feasible_fraction']:.0%} of "
        f"the candidates were feasible; {nonfinite} non-finite gradient entries.\n\n"
        "| parameter | value |\n|---|---|\n"
        + "".join(f"| {k} | {w[k]:.4g} |\n" for k in worst_case.PARAMS)
        + "\n"
        + "".join(f"![]({os.path.relpath(f, out)})\n" for f in figures)
    )
    _write_common(out, cfg, "worst-case", summary, report)
    _print_json(summary["worst"])
    print(f"wrote {out}")
    return 0


def _box_half_widths(wc, dtype) -> np.ndarray:
    """(10,) float64 half-widths of the worst_case box, computed in the search dtype (a float64
    request with x64 off would warn and truncate)."""
    return np.asarray(wc.bounds.half_widths(dtype), np.float64)


def _cmd_sensitivity(args) -> int:
    import jax
    import jax.numpy as jnp

    from jvs import plotting, sensitivity, worst_case

    cfg = _load(args, "sensitivity")
    out = _prepare_out(cfg, "sensitivity", args.force)
    wc = cfg.worst_case
    settings = wc
    n = len(worst_case.PARAMS)
    at = np.zeros(n) if args.at is None else np.asarray(args.at, np.float64)
    if at.shape != (n,) or not np.all(np.isfinite(at)):
        raise cfgmod.ConfigError(f"--at: expected {n} finite numbers ({', '.join(worst_case.PARAMS)}), got {args.at}")
    grid = [] if args.grid is None else args.grid.split(",")
    if len(grid) not in (0, 2) or any(g not in worst_case.PARAMS for g in grid) or len(set(grid)) != len(grid):
        raise cfgmod.ConfigError(
            f"--grid: expected two different names of {list(worst_case.PARAMS)}, got {args.grid!r}"
        )
    dtype, setup, base, lcfg = _worst_case_setup(cfg)
    key = worst_case.trace_key(settings)
    half = _box_half_widths(wc, dtype)
    _say("sensitivity", f"gradient and curvature of {settings.objective} at the point (compiling first)…")
    sens = sensitivity.sensitivity(jnp.asarray(at, dtype), setup.plant, setup.scene, base, cfg=lcfg, settings=key)
    per_param = {
        name: dict(grad=float(sens.grad[i]), curvature=float(sens.curvature[i]), box_half_width=float(half[i]))
        for i, name in enumerate(worst_case.PARAMS)
    }
    at_named = {name: float(at[i]) for i, name in enumerate(worst_case.PARAMS)}
    summary = dict(
        objective=settings.objective,
        units=worst_case.OBJECTIVES[settings.objective],
        dtype=jnp.dtype(dtype).name,
        horizon_s=lcfg.max_steps * lcfg.dt,
        at=at_named,
        value=float(sens.value),
        params=per_param,
    )
    if args.box > 0:
        _say("sensitivity", f"local worst case over ±{args.box:g} of the worst_case box around the point…")
        lw = sensitivity.local_worst(at, args.box * half, setup.plant, setup.scene, base, lcfg, settings)
        local = summary["local_worst"] = dict(
            box_fraction=args.box,
            value=float(lw.value),
            corner_value=float(lw.corner_value),
            rollouts=int(lw.rollouts),
            **{name: float(lw.z[i]) for i, name in enumerate(worst_case.PARAMS)},
        )
    else:
        local = None
    figures = []
    if grid:
        i, j = (worst_case.PARAMS.index(g) for g in grid)
        xs = np.linspace(-half[i], half[i], args.points) * args.grid_scale
        ys = np.linspace(-half[j], half[j], args.points) * args.grid_scale
        pts = np.tile(at, (args.points * args.points, 1))
        pts[:, i] = np.repeat(xs, args.points)
        pts[:, j] = np.tile(ys, args.points)
        _say("sensitivity", f"{len(pts)} grid points over {grid[0]} × {grid[1]}…")
        g = jax.vmap(lambda z: sensitivity.sensitivity(z, setup.plant, setup.scene, base, cfg=lcfg, settings=key))(
            jnp.asarray(pts, dtype)
        )
        shape = (args.points, args.points)
        maps = dict(
            value=np.asarray(g.value).reshape(shape),
            grad=np.asarray(g.grad).reshape(shape + (n,)),
            curvature=np.asarray(g.curvature).reshape(shape + (n,)),
        )
        np.savez(
            os.path.join(out, "grid.npz"),
            x=xs,
            y=ys,
            x_param=grid[0],
            y_param=grid[1],
            params=worst_case.PARAMS,
            **maps,
        )
        summary["grid"] = dict(
            x_param=grid[0], y_param=grid[1], points=args.points, value_max=float(np.nanmax(maps["value"]))
        )
        if cfg.output.figures:
            figures.append(
                plotting.sensitivity_grid_figure(
                    xs, ys, maps, grid, i, j, settings.objective, os.path.join(out, "grid.png")
                )
            )
    if cfg.output.figures:
        figures.insert(
            0, plotting.sensitivity_figure(per_param, settings.objective, os.path.join(out, "sensitivity.png"))
        )
    report = (
        f"# jvs sensitivity\n\nObjective `{settings.objective}` ({worst_case.OBJECTIVES[settings.objective]}), "
        f"{jnp.dtype(dtype).name}, stop rule "
        f"off, {lcfg.max_steps * lcfg.dt:.2f} s horizon; value {float(sens.value):.4g} at the point.\n\n"
        "| parameter | at | ∂f/∂z | ∂²f/∂z² | box half-width |\n|---|---|---|---|---|\n"
        + "".join(
            f"| {k} | {at_named[k]:.4g} | {v['grad']:.4g} | {v['curvature']:.4g} | {v['box_half_width']:.4g} |\n"
            for k, v in per_param.items()
        )
        + (
            f"\nLocal worst case over ±{args.box:g} of the box: {local['value']:.4g} "
            f"(the gradient's corner: {local['corner_value']:.4g}; {local['rollouts']} rollouts).\n"
            if local is not None
            else ""
        )
        + "\n"
        + "".join(f"![]({os.path.relpath(f, out)})\n" for f in figures)
    )
    _write_common(out, cfg, "sensitivity", summary, report)
    _print_json(dict(value=summary["value"], params=per_param))
    print(f"wrote {out}")
    return 0


def _floats(text: str) -> list[float]:
    try:
        return [float(x) for x in text.split(",")]
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected comma-separated numbers, got {text!r}") from None


def _sensitivity_args(p):
    _config_args(p)
    p.add_argument(
        "--at",
        type=_floats,
        help="the calibration error z (10 comma-separated numbers, jvs.worst_case.PARAMS order); default 0, exact",
    )
    p.add_argument(
        "--box",
        type=float,
        default=0.0,
        help="also the local worst case over ±this fraction of the worst_case box around the point (0: skip)",
    )
    p.add_argument("--grid", help="two parameters, e.g. r_tilde_x,log_fx_scale: value, gradient and curvature maps")
    p.add_argument("--points", type=_positive(int), default=7, help="grid points per axis")
    p.add_argument(
        "--grid-scale", type=float, default=1.0, dest="grid_scale", help="the grid spans ±this fraction of the box"
    )


def _cmd_design(args) -> int:
    import dataclasses as dc

    import jax
    import jax.numpy as jnp

    from jvs import design, loop, plotting, worst_case

    if args.objective is not None:
        args.overrides = [*args.overrides, f"worst_case.objective={args.objective}"]
    cfg = _load(args, "design")
    out = _prepare_out(cfg, "design", args.force)
    wc = cfg.worst_case
    search = wc
    try:
        settings = design.DesignSettings(
            cvar_alpha=args.alpha, iterations=args.iterations, learning_rate=args.learning_rate
        )
    except ValueError as e:
        field = str(e).split(" ")[0]
        flag = {"cvar_alpha": "alpha", "learning_rate": "learning-rate"}.get(field, field)
        raise cfgmod.ConfigError(f"--{flag}: {e}") from None
    dtype, setup, base, lcfg = _worst_case_setup(cfg)
    k_train, k_test = jax.random.split(jax.random.PRNGKey(cfg.trial.seed))
    train = design.draw_calibrations(k_train, args.train, setup.scene, search, args.scale)
    test = design.draw_calibrations(k_test, args.test, setup.scene, search, args.scale)
    _say(
        "design",
        f"CVaR_{settings.cvar_alpha:g} of {search.objective} over {args.train} calibrations, "
        f"{settings.iterations} Adam steps on log(k_ω, k_v) (compiling first)…",
    )

    def on_iteration(i, value, gains):
        _say("design", f"iteration {i}: CVaR {value:.4g} at k_ω {float(gains.k_omega):.4g}, k_v {float(gains.k_v):.4g}")

    res = design.design(setup.plant, setup.scene, base, lcfg, train, search, settings, on_iteration=on_iteration)
    _say("design", f"held-out: {args.test} calibrations, initial and designed gains…")
    # the outcome columns over replay_factor × the horizon, with the loop's stop rule
    held_cfg = setup.loop.with_horizon(setup.loop.max_steps * wc.replay_factor, rollout=loop.EarlyExit())
    held = dict(
        initial=design.evaluate_gains(
            base.gains, test, setup.plant, setup.scene, base, held_cfg, search, settings.cvar_alpha, lcfg.max_steps
        ),
        designed=design.evaluate_gains(
            res.gains, test, setup.plant, setup.scene, base, held_cfg, search, settings.cvar_alpha, lcfg.max_steps
        ),
    )
    summary = dict(
        objective=search.objective,
        units=worst_case.OBJECTIVES[search.objective],
        cvar_alpha=settings.cvar_alpha,
        dtype=jnp.dtype(dtype).name,
        horizon_s=lcfg.max_steps * lcfg.dt,
        train=dict(n=args.train, initial_cvar=res.initial_value, designed_cvar=res.value),
        held_out=dict(n=args.test, **held),
        gains=dict(k_omega=float(res.gains.k_omega), k_v=float(res.gains.k_v)),
    )
    np.savez(os.path.join(out, "design.npz"), history=res.history, log_gains=res.log_gains, train=train, test=test)
    # the designed gains as a config: `jvs sweep`/`jvs run` with them
    gains_cfg = dc.replace(cfg, control=dict(cfg.control, k_omega=float(res.gains.k_omega), k_v=float(res.gains.k_v)))
    with open(os.path.join(out, "designed_control.yaml"), "w") as f:
        yaml.safe_dump(dict(control=_resolved(gains_cfg, "run")["control"]), f, sort_keys=False)
    figures = []
    if cfg.output.figures:
        figures.append(
            plotting.design_figure(res.history, res.log_gains, search.objective, os.path.join(out, "design.png"))
        )
    rows = (
        "converged",
        "median_steps",
        "objective_cvar",
        "rot_err_deg_median",
        "trans_err_mm_median",
        "trans_err_mm_q95",
    )
    report = (
        f"# jvs design\n\nCVaR_{settings.cvar_alpha:g} of `{search.objective}` "
        f"({worst_case.OBJECTIVES[search.objective]}) over {args.train} training calibrations inside Theorem 1's set "
        f"({args.scale:g} × the worst_case box), {jnp.dtype(dtype).name}: {res.initial_value:.4g} → {res.value:.4g}. "
        f"Gains k_ω {float(base.gains.k_omega):.4g} → {float(res.gains.k_omega):.4g}, k_v "
        f"{float(base.gains.k_v):.4g} → {float(res.gains.k_v):.4g} (`designed_control.yaml`).\n\n"
        f"Held out ({args.test} other calibrations; the outcome columns with the loop's stop rule over "
        f"{held_cfg.max_steps} steps, {wc.replay_factor}× the horizon):\n\n"
        "| metric | initial | designed |\n|---|---|---|\n"
        + "".join(f"| {r} | {held['initial'][r]} | {held['designed'][r]} |\n" for r in rows)
        + "\n"
        + "".join(f"![]({os.path.relpath(f, out)})\n" for f in figures)
    )
    _write_common(out, cfg, "design", summary, report)
    _print_json(summary)
    print(f"wrote {out}")
    return 0


def _design_args(p):
    _config_args(p)
    p.add_argument("--train", type=_positive(int), default=64, help="training calibrations")
    p.add_argument("--test", type=_positive(int), default=256, help="held-out calibrations")
    p.add_argument("--iterations", type=_positive(int), default=30, help="Adam steps")
    p.add_argument("--alpha", type=float, default=0.25, help="CVaR share of the worst calibrations (1: the mean)")
    p.add_argument("--learning-rate", type=float, default=0.1, dest="learning_rate", help="Adam step in log k")
    p.add_argument("--scale", type=float, default=0.5, help="calibrations drawn in this fraction of the box")
    p.add_argument("--objective", help="objective to minimise (worst_case.objective; pose_integral: time to converge)")


def _worst_case_args(p):
    _config_args(p)
    p.add_argument("--starts", type=_positive(int), help="parallel starts (worst_case.n_starts)")
    p.add_argument("--iterations", type=_positive(int), help="iterations (worst_case.iterations)")
    p.add_argument(
        "--learning-rate", type=_positive(float), dest="learning_rate", help="step length (worst_case.learning_rate)"
    )
    p.add_argument("--objective", help="objective (worst_case.objective): final_error, pose_integral, ...")
    p.add_argument(
        "--anywhere", action="store_true", help="search the whole box, not Theorem 1's set (worst_case.constraint=none)"
    )


# --------------------------------------------------------------------------- config


def _cmd_config(args) -> int:
    """Print the resolved config of a command: every key it reads, defaults spelled out."""
    overrides = list(args.overrides)
    if args.config and "=" in args.config and not os.path.exists(args.config):  # no file: an override
        args.config, overrides = None, [args.config, *overrides]
    data = cfgmod.read_yaml(args.config) if args.config else {}
    cfg = cfgmod.from_dict(data, overrides, args.for_command)
    print(yaml.safe_dump(_resolved(cfg, args.for_command), sort_keys=False), end="")
    return 0


def _config_cmd_args(p):
    p.add_argument("config", nargs="?", help="YAML config file (none: the defaults)")
    p.add_argument("overrides", nargs="*", help="dotted overrides, e.g. loop.horizon.max_steps=200")
    p.add_argument(
        "--for",
        dest="for_command",
        default="run",
        choices=sorted(cfgmod.USES),
        help="the command whose sections to show",
    )


# --------------------------------------------------------------------------- plot


def _cmd_plot(args) -> int:
    from jvs import plotting

    path = os.path.join(args.run_dir, "trajectory.npz")
    if not os.path.exists(path):
        raise cfgmod.ConfigError(f"run_dir: no trajectory.npz in {args.run_dir!r} (make one with `jvs run`)")
    data = dict(np.load(path))
    dt = float(data.pop("dt"))
    stop = float(data.pop("stop_d_px")) if "stop_d_px" in data else None
    size = tuple(int(x) for x in data.pop("image_size")) if "image_size" in data else (640, 480)
    for f in plotting.run_figures(data, dt, args.run_dir, log_scale=not args.linear, stop_d_px=stop, image_size=size):
        print(f"wrote {f}")
    return 0


def _plot_args(p):
    p.add_argument("run_dir", help="a folder written by `jvs run`")
    p.add_argument("--linear", action="store_true", help="linear instead of log scale for errors")


# --------------------------------------------------------------------------- compare

#: the estimator each law is compared with when ``--estimators`` names none: the paper's law
#: with the paper's vanishing-point estimator (docs/baselines.md); every other law that needs a
#: pose estimate takes ``loop.estimator``; a law that needs none runs none
PAPER_ESTIMATORS = {"taylor_ostrowski": "vanishing"}


def _compare_estimators(laws: list[str], text: str | None, config_estimator: str) -> dict[str, str | None]:
    """law -> the estimator it runs with in ``jvs compare`` (None: the law needs no estimate)."""
    from jvs import control, epipolar

    given = {}
    for item in [x for x in (text or "").split(",") if x]:
        law, _, est = item.partition("=")
        if law not in laws or est not in epipolar.ESTIMATORS:
            raise cfgmod.ConfigError(
                f"--estimators: expected LAW=ESTIMATOR pairs of the compared laws ({', '.join(laws)}) and "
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


def _cmd_compare(args) -> int:
    """``jvs sweep`` of one config for several laws on the same trials, each with its estimator."""
    from jvs import control, plotting, sweep

    cfg = _load(args, "compare")
    laws = [x for x in args.laws.split(",") if x]
    unknown = [x for x in laws if x not in control.LAWS]
    if not laws or unknown:
        raise cfgmod.ConfigError(f"--laws: unknown law(s) {unknown or args.laws!r} (known: {', '.join(control.LAWS)})")
    estimators = _compare_estimators(laws, args.estimators, cfg.loop.estimator)
    sw = cfg.sweep
    rows, headline, per_law = [], {}, {}
    setups = {}
    for law in laws:
        # each law with its default gains (``control`` holds one law's gains, so compare reads none)
        # and the estimator it is compared with (a law without an estimate keeps the config's, unused)
        law_loop = dataclasses.replace(cfg.loop, law=law, estimator=estimators[law] or cfg.loop.estimator)
        law_cfg = dataclasses.replace(cfg, loop=law_loop, control={})
        setups[law] = setup = cfgmod.build(law_cfg)
        if law == laws[0]:
            _check_size(cfg, setup, "compare")
    out = _prepare_out(cfg, "compare", args.force)
    _write_identity(out, cfg, "compare")
    for law in laws:
        setup = setups[law]
        trials, params = _sweep_trials(cfg, setup)
        n = sweep.batch_size(trials)
        est = estimators[law] or "none (the law needs no pose estimate)"
        _say(
            "compare",
            f"{law} with estimator {est}: {n} trials of ≤ {setup.loop.max_steps} steps (the same draws for every law)…",
        )
        os.makedirs(os.path.join(out, law), exist_ok=True)
        m = _run_sweep(setup, trials, sw, os.path.join(out, law, "chunks"), _Progress("compare", n, f"{law}: "))
        _write_trials(os.path.join(out, law), m, params, trials)
        per_law[law] = m
        codes = m["outcome"]
        conv = codes == outcomes.CONVERGED
        med = lambda k, m=m, conv=conv: float(np.median(m[k][conv])) if conv.any() else None  # noqa: E731
        failed = ~conv & (codes != outcomes.TIMEOUT)  # a time-out is slow, not lost
        headline[law] = dict(
            estimator=estimators[law],
            n_trials=int(codes.size),
            convergence_rate=float(conv.mean()),
            outcomes={outcomes.NAMES[c]: int((codes == c).sum()) for c in np.unique(codes)},
            failed_at_step_0=int((failed & (m["steps"] == 0)).sum()),
            failed_in_transit=int((failed & (m["steps"] > 0)).sum()),
            median_steps=med("steps"),
            median_rot_err_deg=med("rot_err_deg"),
            median_trans_err_mm=med("trans_err_mm"),
        )
        h = headline[law]
        fmt = lambda v, f: "–" if v is None else format(v, f)  # noqa: E731
        rows.append(
            f"| {law} | {estimators[law] or 'none'} | {h['convergence_rate']:.3f} | "
            f"{np.mean(codes == outcomes.FEATURE_LOST):.3f} | {h['failed_at_step_0']} / {h['failed_in_transit']} | "
            f"{fmt(h['median_steps'], '.0f')} | {fmt(h['median_rot_err_deg'], '.3f')} / "
            f"{fmt(h['median_trans_err_mm'], '.2f')} |"
        )
    figures = []
    if cfg.output.figures:
        figures.append(plotting.compare_figure(per_law, estimators, os.path.join(out, "compare.png")))
    report = (
        f"# jvs compare\n\nThe same {headline[laws[0]]['n_trials']} trials for every law, each with its "
        "default gains, its own stop rule and the estimator it is compared with (the paper's law with "
        "the paper's vanishing-point estimator, the other pose-based laws with `loop.estimator`, unless "
        "`--estimators` says otherwise; medians over the converged trials).\n\n"
        "| law | estimator | converged | feature lost | failed at step 0 / in transit | median steps "
        "| median final error (° / mm) |\n|---|---|---|---|---|---|---|\n"
        + "\n".join(rows)
        + "\n\nPer trial: `LAW/trials.csv` and `LAW/trials.npz`.\n\n"
        + "".join(f"![]({os.path.basename(f)})\n" for f in figures)
    )
    _write_common(out, cfg, "compare", dict(laws=headline), report)
    _print_json(headline)
    print(f"wrote {out}")
    return 0


def _compare_args(p):
    _config_args(p)
    p.add_argument(
        "--laws", required=True, help="comma-separated names of jvs.control.LAWS, e.g. taylor_ostrowski,ibvs,pbvs"
    )
    p.add_argument(
        "--estimators",
        help="LAW=ESTIMATOR pairs, e.g. taylor_ostrowski=vanishing_f (default: the paper's law with vanishing, "
        "the other pose-based laws with loop.estimator)",
    )


COMMANDS = {
    c.name: c
    for c in (
        Command("run", "one closed-loop trial with trajectory and figures", _run_args, _cmd_run),
        Command("sweep", "Monte Carlo sweep over calibration errors", _config_args, _cmd_sweep),
        Command("compare", "the same sweep for several control laws (--laws a,b,c)", _compare_args, _cmd_compare),
        Command("reproduce", "the paper's section 3 experiments on the simulated arm", _reproduce_args, _cmd_reproduce),
        Command("worst-case", "gradient search for the worst calibration error", _worst_case_args, _cmd_worst_case),
        Command(
            "sensitivity",
            "gradient and curvature of a worst-case objective per calibration parameter, at a point or a grid",
            _sensitivity_args,
            _cmd_sensitivity,
        ),
        Command(
            "design", "gains that minimise the worst share of an objective over calibrations", _design_args, _cmd_design
        ),
        Command("plot", "redraw the figures of a `jvs run` folder", _plot_args, _cmd_plot),
        Command(
            "config",
            "print the resolved config (every key a command reads, defaults included)",
            _config_cmd_args,
            _cmd_config,
        ),
    )
}


def main(argv=None) -> int:
    import matplotlib

    matplotlib.use("Agg")  # the command draws to files; a library importer keeps its own backend
    from jvs import cli_certify  # `jvs certify` (its parser and run live in jvs/cli_certify.py)

    COMMANDS.setdefault("certify", Command("certify", cli_certify.HELP, cli_certify.add_arguments, cli_certify.run))
    parser = argparse.ArgumentParser(prog="jvs", description="Robust vision-based pose control, batched in JAX.")
    parser.add_argument("--version", action="version", version=f"jvs {_version()}")
    sub = parser.add_subparsers(dest="command", required=True)
    for c in COMMANDS.values():
        c.add_arguments(
            sub.add_parser(
                c.name, help=c.help, description=c.help, formatter_class=argparse.ArgumentDefaultsHelpFormatter
            )
        )
    args, extra = parser.parse_known_args(argv)
    # Dotted overrides may also follow the options (`jvs sweep c.yaml --out X stop.max_steps=5`).
    if extra and hasattr(args, "overrides") and all("=" in e and not e.startswith("-") for e in extra):
        args.overrides = list(args.overrides) + extra
    elif extra:
        parser.error(f"unrecognized arguments: {' '.join(extra)}")
    try:
        return COMMANDS[args.command].run(args)
    except cfgmod.ConfigError as e:
        print(f"jvs {args.command}: error: {e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        hint = "; rerun the same command to resume" if args.command == "sweep" else ""
        print(f"jvs {args.command}: interrupted{hint}", file=sys.stderr)
        return 130


def _version() -> str:
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version("jvs")
    except PackageNotFoundError:
        return "unknown"


if __name__ == "__main__":
    sys.exit(main())
