"""Where the compiled closed loop's time goes, by the source line that made each XLA operation.

    python experiments/profile_loop.py [--recipe handover] [--batch 256] [--steps 100] [--top 20]

Runs a recipe of :mod:`jvs.loop.recipes` (``default``: the default loop) at σ = 0.5 px with the stop
rule off, the paper's set 1, kinematic plant, float32, ``--batch`` trials for ``--steps`` steps
(a fixed-horizon scan), once to compile and once under ``jax.profiler``. Each operation XLA's CPU
runtime ran (a fusion, a dot, a loop) is charged its exclusive time (its duration less that of
the operations it ran inside it) on the thread that ran it, and named by the innermost jvs
function of the stack it was traced from (the compiled program's stack frames). Printed: the
wall time per trial-step, the busy thread-time per trial-step (the CPU's threads together) and
how much of the threads' time of the profiled run it is, then the thread-time
per trial-step of the loop's stages (the ``jax.named_scope`` of :func:`jvs.loop.stages`:
observe, undistort, endgame, estimate, smooth, control, stop, plant, metrics (eq 12's rate),
outcome (the outcome codes and the carry's bookkeeping); ``prepare`` is :func:`jvs.loop.prepare`,
the per-trial work before the first step, spread over the steps; ``other`` the rest, such as the
step's keys and the rollout's loop, ``unattributed`` what XLA added, such as copies), and of the
``--top`` source lines.

The trace's own cost makes the profiled run somewhat slower than the unprofiled one; compare
shares, and compare runs of one process or of one machine state.
"""

from __future__ import annotations

import collections
import glob
import re
import tempfile
import time

import jax
import jax.numpy as jnp
from common import machine, parser

from jvs import loop
from jvs.app import config as cfgmod
from jvs.app import factory, paper

#: the stages' scopes; an operation inside several is charged to the first listed
STAGES = (
    "prepare",
    "observe",
    "undistort",
    "endgame",
    "estimate",
    "smooth",
    "control",
    "stop",
    "plant",
    "metrics",
    "outcome",
)


def inputs(recipe: str, batch: int, steps: int, noise_px: float = 0.5, rollout: str = "scan"):
    """(plant, scene, trials, loop): a recipe at ``noise_px`` (σ, px), stop rule off, fixed horizon."""
    section = dict(stop=dict(kind="never"), horizon=dict(max_steps=steps), rollout=dict(kind=rollout))
    if recipe != "default":
        section["preset"] = recipe
    setup = factory.build(cfgmod.from_dict(dict(loop=section)), jnp.float32)
    trials = paper.trials_for(paper.SETS[0], batch, 0, setup.gains, noise_px, dtype=jnp.float32)
    return setup.plant, setup.scene, trials, setup.loop


def _stat(event, name: str):
    """The value of an event's stat ``name`` in a profiler trace, or None."""
    for stat in getattr(event, "stats", ()):
        key, value = (stat[0], stat[1]) if isinstance(stat, tuple) else (getattr(stat, "name", None), stat)
        if key == name:
            return value
    return None


def gpu_kernel_times(planes) -> tuple[collections.Counter, int]:
    """Nanoseconds per XLA operation over the GPU planes' kernels (each kernel charged to the
    HLO instruction it was launched for, the trace's ``hlo_op`` stat, else its own name), and the
    number of streams that ran kernels."""
    total, streams = collections.Counter(), 0
    for plane in planes:
        if not plane.name.startswith("/device:GPU"):
            continue
        for line in plane.lines:
            if not line.name.lower().startswith("stream"):
                continue
            seen = False
            for e in line.events:
                op = _stat(e, "hlo_op") or e.name
                total[str(op)] += e.duration_ns
                seen = True
            streams += seen
    return total, streams


def exclusive_times(trace_dir: str) -> tuple[collections.Counter, int]:
    """Exclusive nanoseconds per XLA operation name over the runtime's worker threads, and the
    number of worker threads seen; on a GPU, the kernels' time per operation
    (:func:`gpu_kernel_times`) and the number of streams."""
    from jax.profiler import ProfileData  # noqa: PLC0415 (only this script needs it)

    path = sorted(glob.glob(f"{trace_dir}/**/*.xplane.pb", recursive=True))[-1]
    planes = list(ProfileData.from_file(path).planes)
    if jax.default_backend() == "gpu":
        return gpu_kernel_times(planes)
    total, threads = collections.Counter(), 0
    for plane in planes:
        for line in plane.lines:
            if not line.name.startswith("tf_XLAEigen"):  # the runtime's worker threads
                continue
            events = sorted(((e.start_ns, e.duration_ns, e.name) for e in line.events), key=lambda e: (e[0], -e[1]))
            stack: list = []  # (end, name) of the enclosing operations
            seen = False
            for start, duration, name in events:
                while stack and stack[-1][0] <= start:
                    stack.pop()
                if stack:
                    total[stack[-1][1]] -= duration
                total[name] += duration
                stack.append((start + duration, name))
                seen = seen or not name.startswith(("ThunkExecutor", "SlinkyThreadPool"))
            threads += seen
    for name in [n for n in total if n.startswith(("ThunkExecutor", "SlinkyThreadPool"))]:
        del total[name]  # waiting, not work
    return total, threads


def _section(lines: list[str], title: str) -> dict[int, str]:
    start = lines.index(title)
    out = {}
    for line in lines[start + 1 :]:
        m = re.match(r"(\d+) (.*)", line)
        if not m:
            break
        out[int(m.group(1))] = m.group(2)
    return out


def origins(hlo: str) -> dict[str, tuple[str, str]]:
    """Operation name → (stage, innermost ``function:line``) from the compiled program's text."""
    lines = hlo.splitlines()
    functions = {k: v.strip('"') for k, v in _section(lines, "FunctionNames").items()}
    locations = {k: dict(re.findall(r"(\w+)=(\w+)", v)) for k, v in _section(lines, "FileLocations").items()}
    frames = {k: dict(re.findall(r"(\w+)=(\w+)", v)) for k, v in _section(lines, "StackFrames").items()}

    def innermost(frame_id: int) -> str:  # the frame's own location (the text gives no parents)
        if frame_id not in frames:
            return "?"
        loc = locations[int(frames[frame_id]["file_location_id"])]
        return f"{functions[int(loc['function_name_id'])]}:{loc['line']}"

    out = {}
    for line in lines:
        m = re.match(r"\s*%?([\w.\-]+) = .*?op_name=\"([^\"]*)\".*?stack_frame_id=(\d+)", line)
        if m:
            scopes = {re.sub(r"^(?:vmap|jvp|transpose)\((.*)\)$", r"\1", part) for part in m.group(2).split("/")}
            out[m.group(1)] = (next((s for s in STAGES if s in scopes), "other"), innermost(int(m.group(3))))
    return out


def main(argv=None) -> None:
    p = parser(__doc__)
    p.add_argument("--recipe", default="handover", help="a recipe of jvs.loop.recipes, or default")
    p.add_argument("--batch", type=int, default=256)
    p.add_argument("--steps", type=int, default=100)
    p.add_argument("--top", type=int, default=20)
    p.add_argument("--noise", type=float, default=0.5, help="pixel noise σ (px); experiments/bench.py: 0.1")
    p.add_argument("--rollout", default="scan", choices=["scan", "early_exit"], help="experiments/bench.py: early_exit")
    args = p.parse_args(argv)
    plant, scene, trials, lp = inputs(args.recipe, args.batch, args.steps, args.noise, args.rollout)
    run = jax.jit(lambda tr: loop.run_batch(plant, scene, tr, lp))
    compiled = run.lower(trials).compile()
    jax.block_until_ready(compiled(trials))
    t0 = time.perf_counter()
    jax.block_until_ready(compiled(trials))
    wall = time.perf_counter() - t0
    with tempfile.TemporaryDirectory() as trace_dir:
        jax.profiler.start_trace(trace_dir)
        t0 = time.perf_counter()
        jax.block_until_ready(compiled(trials))
        traced = time.perf_counter() - t0
        jax.profiler.stop_trace()
        times, threads = exclusive_times(trace_dir)
        if not times:  # say what the trace held instead
            from jax.profiler import ProfileData  # noqa: PLC0415

            path = sorted(glob.glob(f"{trace_dir}/**/*.xplane.pb", recursive=True))[-1]
            for plane in ProfileData.from_file(path).planes:
                print("trace plane", plane.name, [line.name for line in plane.lines][:12])
    where = origins(compiled.as_text())
    n = args.batch * args.steps
    busy = sum(times.values())
    print(f"{machine()} | {args.recipe}, σ {args.noise} px, {args.rollout}, batch {args.batch}, {args.steps} steps")
    unit = "kernel time" if jax.default_backend() == "gpu" else "thread-time"
    where_ = "streams" if jax.default_backend() == "gpu" else "threads"
    print(
        f"wall {1e6 * wall / n:.4g} µs per trial-step ({n / wall:.3g} trial-steps/s); busy {busy / n / 1e3:.4g} µs of "
        f"{unit} per trial-step on {threads} {where_}, busy {busy / (max(threads, 1) * traced * 1e9):.0%} of the "
        f"profiled run's wall; {len(times)} operations\n"
    )
    for title, key in (("stage", 0), ("source line (innermost jvs function)", 1)):
        by = collections.Counter()
        for name, ns in times.items():
            by[where.get(name, ("unattributed", "unattributed"))[key]] += ns
        print(f"| {title} | µs per trial-step | share |\n|---|---|---|")
        for k, ns in by.most_common(None if key == 0 else args.top):
            print(f"| {k} | {ns / n / 1e3:.4f} | {ns / busy:.1%} |")
        print()
    print("| operation | stage | µs per trial-step | share |\n|---|---|---|---|")
    for k, ns in times.most_common(args.top):
        print(f"| {k} | {where.get(k, ('unattributed',))[0]} | {ns / n / 1e3:.4f} | {ns / busy:.1%} |")


if __name__ == "__main__":
    main()
