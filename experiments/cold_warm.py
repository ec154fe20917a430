"""Process wall time of jvs commands with JAX's persistent compilation cache cold and warm.

Each command runs twice as a fresh process into a fresh run folder: first with an empty cache
folder (cold: every program compiles), then with the cache the first run filled (warm: the
programs load; tracing, imports and the run itself remain). Prints a markdown table.

With ``--breakdown`` the warm run is instrumented and its wall time split, second by second of
the main thread, into what it was doing: Python imports (every import, the lazy ones inside a
phase included), tracing, lowering and compiling (JAX's own compile events, cache hits
included), and the rest of each phase of the command (config, setup, sampling, the sweep's
run: its execution, the report). Spans nest; a second belongs to the innermost of them, in the
order imports, compile, lowering, tracing, phase; the time outside the command (the
interpreter's start and exit, which the instrumented process ends as ``jvs`` does) is a row of
its own. ``--exported`` runs the sweep's runner through
:mod:`jvs.batch.exported` (its traced program in the cache folder too) to see what that saves.

python experiments/cold_warm.py [--only run map worst_case_mjx] [--breakdown] [--exported] [--overrides K=V ...]
python experiments/cold_warm.py --runner [--execute] [--overrides K=V ...]   # the map's runner program alone
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
import tempfile
import time

ROOT = os.path.join(os.path.dirname(os.path.abspath(__file__)), "..")

#: name -> the command line (a run folder is appended with --out)
COMMANDS = {
    "run": ["run", "configs/run_default.yaml"],
    "map": ["sweep", "configs/sweep_noisy_focal_rtilde.yaml"],
    # the 10,008-trial map of experiments/map_cost.py (278 a cell), as one chunk of 2048-slot queues
    "map10k": [
        "sweep",
        "configs/sweep_noisy_focal_rtilde.yaml",
        "sweep.grid.per_cell=278",
        "sweep.block_size=2048",
        "sweep.chunk_size=10008",
    ],
    "worst_case_mjx": [
        "worst-case",
        "configs/worst_case.yaml",
        "plant.kind=mjx_arm",
        "worst_case.n_starts=4",
        "worst_case.iterations=3",
    ],
}

#: the command's phases (label, module, function), timed by wrapping the module's attribute
PHASES = (
    ("config", "jvs.cli.common", "load"),
    ("setup (factory.build)", "jvs.app.factory", "build"),
    ("sampling", "jvs.app.studies.sweep", "sweep_trials"),
    ("reachability", "jvs.app.factory", "check_reachable"),
    ("hidden starts", "jvs.app.factory", "hidden_starts"),
    ("sweep run", "jvs.batch.sweep", "sweep"),
    ("report writing", "jvs.cli.common", "finish"),
    ("study (rest)", "jvs.app.studies.sweep", "sweep_study"),
    ("command (rest)", "jvs.cli", "main"),
)
#: JAX's compile events -> the column they fill
EVENTS = {
    "/jax/core/compile/jaxpr_trace_duration": "trace",
    "/jax/core/compile/jaxpr_to_mlir_module_duration": "lower",
    "/jax/core/compile/backend_compile_duration": "compile",
}
COLUMNS = ("import", "trace", "lower", "compile", "rest")


def wall(argv: list[str], out: str, cache: str, child: str | None = None, exported: bool = False) -> float:
    """Seconds of one ``jvs`` process writing ``out`` with the compilation cache ``cache``; with
    ``child``, the instrumented process (:func:`_child`) writing its spans to that file."""
    path = os.pathsep.join(p for p in (os.path.abspath(ROOT), os.environ.get("PYTHONPATH")) if p)
    env = dict(os.environ, JVS_CACHE_DIR=cache, PYTHONPATH=path)  # the checkout's jvs for the child too
    head = [sys.executable, "-m", "jvs.cli"]
    if child is not None:
        head = [sys.executable, os.path.abspath(__file__), "--child", child, *(["--exported"] if exported else [])]
        head.append("--")
    t0 = time.perf_counter()
    res = subprocess.run([*head, *argv, "--out", out], cwd=ROOT, env=env, capture_output=True, text=True)
    if res.returncode != 0:
        raise SystemExit(f"jvs {' '.join(argv)} failed ({res.returncode}):\n{res.stderr[-2000:]}")
    return time.perf_counter() - t0


def _child(spans_file: str, argv: list[str], exported: bool) -> int:
    """Run ``jvs ARGV`` in this process, recording (label, kind, start, end) spans of the main
    thread: imports, JAX's compile events and :data:`PHASES`; written to ``spans_file`` as JSON."""
    import importlib
    import importlib._bootstrap as bootstrap  # what every import statement calls
    import threading

    t_start = time.time()
    main_thread = threading.get_ident()
    spans: list[tuple[str, str, float, float]] = []
    depth = [0]
    find_and_load = bootstrap._find_and_load

    def timed_import(name, import_):
        if threading.get_ident() != main_thread or depth[0]:
            return find_and_load(name, import_)
        depth[0] += 1
        t0 = time.time()
        try:
            return find_and_load(name, import_)
        finally:
            depth[0] -= 1
            spans.append((name, "import", t0, time.time()))

    bootstrap._find_and_load = timed_import  # type: ignore[attr-defined]
    import jax
    from jax import monitoring

    def on_span(event, start, end, **kw):
        if event in EVENTS and threading.get_ident() == main_thread:
            spans.append((str(kw.get("fun_name", "")), EVENTS[event], start, end))

    monitoring.register_event_time_span_listener(on_span)
    import jvs.cli

    def wrap(label, fn):
        def timed(*a, **k):
            t0 = time.time()
            try:
                return fn(*a, **k)
            finally:
                spans.append((label, "phase", t0, time.time()))

        return timed

    for label, module, name in PHASES:
        mod = importlib.import_module(module)
        setattr(mod, name, wrap(label, getattr(mod, name)))
    if exported:
        _use_exported()
    status = jvs.cli.main(argv)
    del jax
    with open(spans_file, "w") as fh:
        json.dump(dict(start=t_start, end=time.time(), spans=spans, status=status), fh)
    return status


def _runner_module():
    """The module of the sweep's runner (``_runner``, ``_compiled``): jvs.batch.chunks, or
    jvs.batch.sweep before the runner moved there."""
    import importlib

    for name in ("jvs.batch.chunks", "jvs.batch.sweep"):
        try:
            mod = importlib.import_module(name)
        except ImportError:
            continue
        if hasattr(mod, "_runner"):
            return mod
    raise SystemExit("no jvs.batch module holds the sweep's _runner")


def runner_key(run) -> tuple:
    """The key of the runner ``run`` for :func:`jvs.batch.exported.cached`: what ``_runner`` closes
    over (the Loop's repr, the slots, per-trial scenes; the devices are in the arguments' shardings)."""
    mod = _runner_module()
    key = next(k for k, v in mod._RUNNERS.items() if v[0] is run)
    return (f"{mod.__name__}._runner", repr(key[0]), *key[2:])


def _use_exported() -> None:
    """Route the sweep's runner through :func:`jvs.batch.exported.cached` (this process only): the
    runner's jit(shard_map(...)) program is read from the cache folder instead of traced."""
    from jvs.batch import exported

    mod = _runner_module()
    plain = mod._compiled

    def compiled(run, plant_d, scene_d, block, counts, block_size, devices):
        program = exported.cached(run, runner_key(run), plant_d, scene_d, block, counts)
        return plain(program, plant_d, scene_d, block, counts, block_size, devices)

    mod._compiled = compiled


def _runner_child(mode: str, cache: str, out_json: str, overrides: list[str], execute: bool) -> int:
    """Build the map's runner as the sweep does (its config, trials and block shapes) and time, in
    this fresh process, getting its lowered program: ``plain`` traces and lowers it, ``exported``
    goes through :func:`jvs.batch.exported.cached`; then compiles it (the compilation cache
    ``cache``) and, with ``execute``, runs the first block and records its outputs' bytes."""
    import hashlib
    import inspect

    t0 = time.perf_counter()
    import jax
    import numpy as np

    from jvs import runtime
    from jvs.app import config as cfgmod
    from jvs.app.studies import sweep as study
    from jvs.batch import exported

    runtime.init(compile_cache=cache)
    t_import = time.perf_counter() - t0
    cfg = cfgmod.from_dict(cfgmod.read_yaml(os.path.join(ROOT, COMMANDS["map"][1])), overrides, "sweep")
    setup = study.sweep_setup(cfg)
    trials, _ = study.sweep_trials(cfg, setup)
    mod = _runner_module()
    devices = tuple(jax.devices())
    n = mod.batch_size(trials)
    slots = min(cfg.sweep.block_size, -(-n // len(devices)))
    extra = {"per_trial_scene": False} if "per_trial_scene" in inspect.signature(mod._runner).parameters else {}
    run, batch_sharding, replicated = mod._runner(setup.loop, devices, slots, **extra)
    if setup.loop.rollout.queued:  # the sweep's first chunk: one queue per device
        q = -(-min(cfg.sweep.chunk_size, n) // len(devices))
        idx = np.minimum(np.arange(q * len(devices)), n - 1)
        counts = np.clip(min(cfg.sweep.chunk_size, n) - q * np.arange(len(devices)), 0, q)
    else:
        idx = np.minimum(np.arange(slots * len(devices)), n - 1)
        counts = np.full(len(devices), slots)
    host = jax.tree.map(np.asarray, trials)
    args = (
        jax.device_put(setup.plant, replicated),
        jax.device_put(setup.scene, replicated),
        jax.device_put(mod._take(host, idx), batch_sharding),
        jax.device_put(counts.astype(np.int32), batch_sharding),
    )
    t1 = time.perf_counter()
    if mode == "plain":
        program, status = run, "plain"
        traced = run.trace(*args)
        t2 = time.perf_counter()
        lowered = traced.lower()
    else:
        program = exported.cached(run, runner_key(run), *args)
        status = getattr(program, "status", "plain (fallback)")
        t2 = time.perf_counter()
        lowered = program.lower(*args)
    t3 = time.perf_counter()
    compiled = lowered.compile()
    t4 = time.perf_counter()
    result = dict(mode=mode, status=status, import_s=t_import, setup_s=t1 - t0 - t_import, get_s=t2 - t1)
    result |= dict(lower_s=t3 - t2, compile_s=t4 - t3, trials=int(len(idx)), slots=slots)
    if execute:
        out = compiled(*args)
        result["outputs"] = {k: hashlib.sha256(np.asarray(v).tobytes()).hexdigest()[:16] for k, v in out.items()}
        result["run_s"] = time.perf_counter() - t4
    with open(out_json, "w") as fh:
        json.dump(result, fh)
    return 0


def runner_table(overrides: list[str], execute: bool) -> str:
    """Fresh processes, one compilation and export cache: the plain runner twice (compile cold,
    then warm), then through the export cache three times (miss, hit, hit). A markdown table."""
    work = tempfile.mkdtemp(prefix="jvs-runner-")
    path = os.pathsep.join(p for p in (os.path.abspath(ROOT), os.environ.get("PYTHONPATH")) if p)
    rows = []
    try:
        for mode in ("plain", "plain", "exported", "exported", "exported"):
            out = os.path.join(work, "r.json")
            cmd = [sys.executable, os.path.abspath(__file__), "--runner-child", mode, os.path.join(work, "cache"), out]
            res = subprocess.run(
                [*cmd, *(["--execute"] if execute else []), "--", *overrides],
                env=dict(os.environ, PYTHONPATH=path),
                capture_output=True,
                text=True,
            )
            if res.returncode != 0:
                raise SystemExit(f"runner {mode} failed:\n{res.stderr[-3000:]}")
            with open(out) as fh:
                rows.append(json.load(fh))
    finally:
        shutil.rmtree(work, ignore_errors=True)
    head = "| process | program | trace + lower, or read (s) | lower (s) | both (s) | compile (s) |"
    lines = [head, "|---|---|---|---|---|---|"]
    for i, r in enumerate(rows):
        both = r["get_s"] + r["lower_s"]
        lines.append(
            f"| {i + 1}: {r['mode']} | {r['status']} | {r['get_s']:.2f} | {r['lower_s']:.2f} | {both:.2f} | "
            f"{r['compile_s']:.2f} |"
        )
    if execute:
        same = all(r["outputs"] == rows[0]["outputs"] for r in rows)
        lines.append(f"\noutputs of the first block bitwise the same in all five processes: {same}")
    lines.append(f"\n{rows[0]['trials']} trials in {rows[0]['slots']} slots per device")
    return "\n".join(lines)


def breakdown(spans_file: str, process_s: float) -> list[tuple[str, dict[str, float]]]:
    """Rows (phase, {column: seconds}) of an instrumented run: every second of the main thread
    given to the innermost span covering it (imports, then compile, lower, trace, then the
    innermost phase); ``interpreter start and exit`` is the process wall time outside the
    child's clock (the interpreter's start, and its exit once the command has returned)."""
    with open(spans_file) as fh:
        data = json.load(fh)
    rank = {"import": 0, "compile": 1, "lower": 2, "trace": 3}
    spans = data["spans"]
    cuts = sorted({data["start"], data["end"], *(s[2] for s in spans), *(s[3] for s in spans)})
    rows: dict[str, dict[str, float]] = {}
    for a, b in zip(cuts, cuts[1:], strict=False):
        if b <= a or a < data["start"] or b > data["end"]:
            continue
        inside = [s for s in spans if s[2] <= a and s[3] >= b]
        work = [s for s in inside if s[1] != "phase"]
        phases = [s for s in inside if s[1] == "phase"]
        phase = min(phases, key=lambda s: s[3] - s[2])[0] if phases else "imports before main"
        column = min((s[1] for s in work), key=rank.__getitem__) if work else "rest"
        rows.setdefault(phase, dict.fromkeys(COLUMNS, 0.0))[column] += b - a
    out = [
        (
            "interpreter start and exit",
            dict.fromkeys(COLUMNS, 0.0) | {"rest": process_s - (data["end"] - data["start"])},
        )
    ]
    order = ["imports before main"] + [p[0] for p in PHASES]
    return out + [(p, rows[p]) for p in order if p in rows]


def breakdown_table(rows: list[tuple[str, dict[str, float]]]) -> str:
    """A markdown table of :func:`breakdown`'s rows: seconds per column, the row's total and share."""
    total = sum(sum(r.values()) for _, r in rows)
    lines = ["| phase | " + " | ".join(COLUMNS) + " | total (s) | share |", "|---|" + "---|" * (len(COLUMNS) + 2)]
    for name, r in rows + [("all", {c: sum(row[c] for _, row in rows) for c in COLUMNS})]:
        cells = " | ".join(f"{r[c]:.2f}" for c in COLUMNS)
        lines.append(f"| {name} | {cells} | {sum(r.values()):.2f} | {sum(r.values()) / total:.0%} |")
    return "\n".join(lines)


def main(argv=None) -> None:
    from common import machine  # noqa: PLC0415 (not in the instrumented child: it imports JAX)

    p = argparse.ArgumentParser(description=(__doc__ or "").splitlines()[0])
    p.add_argument("--only", nargs="+", choices=list(COMMANDS), default=list(COMMANDS))
    p.add_argument("--breakdown", action="store_true", help="split the warm run's wall time (see the docstring)")
    p.add_argument("--exported", action="store_true", help="the sweep's runner through jvs.batch.exported")
    p.add_argument("--overrides", nargs="*", default=[], help="dotted config overrides for every command")
    p.add_argument("--runner", action="store_true", help="only the map's runner: its tracing with and without export")
    p.add_argument("--execute", action="store_true", help="with --runner: run the first block, compare the outputs")
    args = p.parse_args(argv)
    if args.runner:
        print(f"{machine()}\n\n{runner_table(args.overrides, args.execute)}")
        return
    print(f"{machine()}\n\n| command | cold (s) | warm (s) | warm / cold |\n|---|---|---|---|")
    tables = []
    for name in args.only:
        work = tempfile.mkdtemp(prefix=f"jvs-{name}-")
        cache = os.path.join(work, "cache")
        command = [*COMMANDS[name], *args.overrides]
        spans = os.path.join(work, "spans.json") if args.breakdown else None
        try:
            if args.exported:  # the cold run fills the export cache as well
                cold = wall(command, os.path.join(work, "cold"), cache, os.path.join(work, "cold.json"), True)
            else:
                cold = wall(command, os.path.join(work, "cold"), cache)
            warm = wall(command, os.path.join(work, "warm"), cache, spans, args.exported)
            if spans is not None:
                tables.append((name, breakdown_table(breakdown(spans, warm))))
        finally:
            shutil.rmtree(work, ignore_errors=True)
        print(f"| `jvs {' '.join(command)}` | {cold:.1f} | {warm:.1f} | {warm / cold:.2f} |", flush=True)
    for name, table in tables:
        print(f"\nwarm `{name}`, seconds of the main thread:\n\n{table}")


if __name__ == "__main__":
    if len(sys.argv) > 1 and sys.argv[1] == "--runner-child":
        mode, cache_dir, result, *more = sys.argv[2:]
        cut = more.index("--")
        sys.exit(_runner_child(mode, cache_dir, result, more[cut + 1 :], "--execute" in more[:cut]))
    if len(sys.argv) > 1 and sys.argv[1] == "--child":
        rest = sys.argv[2:]
        use_exported = "--exported" in rest[: rest.index("--")]
        child_status = _child(rest[0], rest[rest.index("--") + 1 :], use_exported)
        import jvs.cli

        getattr(jvs.cli, "_end", sys.exit)(child_status)  # the process ends as `jvs` ends it
    main()
