"""Worst-case search against margin-filtered random search at equal wall time, compilation included.

Both methods maximise the same objective (``final_error``: ° + mm of tool error after the
horizon, stop rule off) over the same box, inside Theorem 1's set, on the kinematic plant with
the oracle estimator (configs/worst_case.yaml: 50 steps of 0.04 s); ``--set plant.kind=mjx_arm``
(repeatable config overrides) puts the MJX arm in the loop. Per seed, each method starts
from cold caches (``jax.clear_caches()``: it pays its own compilation) and runs for ``--budget``
seconds; the order of the two alternates with the seed, since the CPU is shared.

* gradient: :func:`jvs.search.worst_case.search` (projected ascent with restarts, ``--starts`` starts;
  each iteration is S value-and-gradient rollouts); with ``--screen N`` its starts come from a
  forward screen of random search's own draws (at least N, in batches of ``--screen-batch``),
  which goes on beside the ascent (:class:`jvs.search.worst_case.Screen`: ``--ascent-share``,
  ``--scales``; ``--overlap`` compiles the step while the screen runs), and ``--proxy auto``
  steers the MJX arm's search by the pure-JAX arm's gradient (values stay the MJX arm's:
  :func:`jvs.app.studies.worst_case.proxy_plant`);
* random: :func:`jvs.search.worst_case.random_search`, uniform draws in the box kept when their margin
  lies in (0, 0.02) (free to compute), evaluated forward in batches of ``--batch``.

``--compile-once`` compiles each method only at seed 0 and adds that compilation time (seed 0's
first result less one warm iteration) to the clock of every later seed, which then runs warm for
the budget less that charge: the same accounting at a fraction of the device time.

``--ablation`` instead compares the constraint handlings and optimisers at a fixed iteration count
(compilation excluded): project/penalty/none × ascent/adam.

    python experiments/worst_case_bench.py --seeds 5 --budget 40
    python experiments/worst_case_bench.py --ablation --seeds 3 --iterations 100
    python experiments/worst_case_bench.py --seeds 3 --budget 90 --steps 50 --batch 4096 --methods gradient \
        --starts 256 --screen 4096 --screen-batch 4096 --proxy auto --ascent-share 0.3 --scales 8 \
        --set plant.kind=mjx_arm --json runs/g90.json          # one method per run (--methods),
    python experiments/worst_case_bench.py --merge runs/g90.json runs/r90.json --json runs/wc90.json  # joined

Writes ``docs/figures/worst_case_bench.png``, the JSON, the budget curves (best value against wall
time and rollouts, per seed and method: ``--csv``, default the JSON's name with ``.csv``) and
prints the markdown table of docs/worst_case.md.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import time
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from jvs import runtime as xla
from jvs.app import config as cfgmod
from jvs.app import factory
from jvs.search import worst_case

xla.use_xla_cpu_kernels()  # before the first JAX computation (jvs/runtime.py)

ROOT = os.path.join(os.path.dirname(__file__), "..")


def _setup(steps: int, dtype, overrides: tuple[str, ...] = ()):
    sets = [f"loop.horizon.max_steps={steps}", *overrides]
    cfg = cfgmod.load(os.path.join(ROOT, "configs", "worst_case.yaml"), sets, "worst-case")
    setup = factory.build(cfg, dtype)
    base = factory.build_trial(cfg, setup)
    return setup, base, worst_case.search_loop_config(setup.loop)


def _gradient_trace(res: worst_case.SearchResult, starts: int):
    """(wall, rollouts, best, phase) of a search in time order: its screen's rows (the screen goes
    on beside the ascent) and its ascent iterations merged by wall time; rollouts on the searched
    plant (screened draws so far, plus S per iteration: value and gradient, or forward beside a
    proxy's gradient), the best feasible value so far."""
    h = np.where(np.asarray(res.feasible), np.asarray(res.history), -np.inf)
    sw, sb, sn = (np.asarray(a, np.float64) for a in (res.screen_wall_s, res.screen_best, res.screen_draws))
    aw = np.asarray(res.wall_s, np.float64)
    wall = np.concatenate([sw, aw])
    ascent = np.concatenate([np.zeros(len(sw), bool), np.ones(len(aw), bool)])
    value = np.concatenate([sb, h.max(axis=1) if len(aw) else np.zeros(0)])
    drawn = np.concatenate([sn, np.zeros(len(aw))])
    order = np.argsort(wall, kind="stable")
    wall, ascent, value, drawn = wall[order], ascent[order], value[order], drawn[order]
    best = np.maximum.accumulate(value)
    rollouts = (np.maximum.accumulate(drawn) + starts * np.cumsum(ascent)).astype(np.int64)
    phase = ["ascent" if a else "screen" for a in ascent]
    return wall, rollouts, best, phase


def _proxy(steps: int, dtype, overrides: tuple[str, ...]):
    """The plant whose gradient steers the search (jvs.app.studies.worst_case.proxy_plant), or None."""
    from jvs.app.studies.worst_case import proxy_plant

    sets = [f"loop.horizon.max_steps={steps}", *overrides]
    cfg = cfgmod.load(os.path.join(ROOT, "configs", "worst_case.yaml"), sets, "worst-case")
    return proxy_plant(cfg, factory.build(cfg, dtype))


def _overlap(flag: str) -> bool:
    """Whether the screen runs while the step compiles: on a GPU, where the screen's rollouts
    leave the host's cores to XLA's compiler (auto); on a small CPU both compete for the cores."""
    return flag == "on" or (flag == "auto" and jax.default_backend() != "cpu")


def bench(args) -> dict:
    setup, base, lcfg = _setup(args.steps, jnp.float32, tuple(args.set))
    settings = worst_case.SearchSettings(
        n_starts=args.starts, iterations=100000, learning_rate=args.learning_rate, margin_floor=args.floor
    )
    proxy = _proxy(args.steps, jnp.float32, tuple(args.set)) if args.proxy == "auto" else None
    overlap = _overlap(args.overlap)
    screen_after = 0.0  # --compile-once: when seed 0's ascent began (its step compiled), charge deducted
    runs = []
    charge = dict(gradient=0.0, random=0.0)  # --compile-once: seed 0's compilation, charged to later seeds
    for seed in range(args.first_seed, args.first_seed + args.seeds):
        seed_budget = _seed_budget(args, seed)
        row: dict[str, Any] = dict(seed=seed, budget=seed_budget, load_before=os.getloadavg()[0])
        order = ("gradient", "random") if seed % 2 == 0 else ("random", "gradient")
        order = tuple(m for m in order if m in args.methods)
        for method in order:
            warm = args.compile_once and seed > args.first_seed
            if not args.compile_once or (seed == args.first_seed and method == order[0]):
                jax.clear_caches()  # (with --compile-once only here: the two methods share no executable)
            budget = seed_budget - charge[method]
            traces0 = worst_case.compile_count()
            steps0 = worst_case.step_compiles()
            phase = None
            if method == "gradient":
                screen = None
                if args.screen > 0:  # warm seeds screen until seed 0's step was ready, on their clock
                    min_s = max(screen_after - charge["gradient"], 0.0) if warm else 0.0
                    screen = worst_case.Screen(
                        draws=args.screen,
                        batch=args.screen_batch,
                        while_compiling=overlap,
                        min_s=min_s,
                        ascent_share=args.ascent_share,
                        scales=args.scales,
                    )
                res = worst_case.search(
                    setup.plant,
                    setup.scene,
                    base,
                    lcfg,
                    settings,
                    seed=seed,
                    budget_s=budget,
                    screen=screen,
                    proxy=proxy,
                )
                wall, rollouts, best, phase = _gradient_trace(res, args.starts)
                margin = float(np.asarray(res.margin)[np.argmax(np.asarray(res.value))])
                if args.compile_once and seed == args.first_seed and len(res.screen_wall_s):
                    screen_after = _ascent_began(res)
            else:
                tr = worst_case.random_search(
                    setup.plant, setup.scene, base, lcfg, settings, budget_s=budget, batch=args.batch, seed=seed
                )
                wall, rollouts, best, margin = tr.wall_s, tr.rollouts, tr.best, tr.best_margin
            if (
                args.compile_once and seed == args.first_seed
            ):  # the cold call's first result less a warm iteration's cost
                step = float(np.median(np.diff(wall))) if len(wall) > 1 else 0.0
                charge[method] = max(float(wall[0]) - step, 0.0)
            wall = np.asarray(wall) + (charge[method] if warm else 0.0)
            first = float(wall[0])
            traces = {k: worst_case.compile_count()[k] - traces0[k] for k in traces0}
            within = wall <= seed_budget
            row[method] = dict(
                wall=wall.tolist(),
                rollouts=rollouts.tolist(),
                best=best.tolist(),
                final=float(best[within][-1]) if within.any() else float("nan"),
                rollouts_in_budget=int(rollouts[within][-1]) if within.any() else 0,
                first_s=first,
                margin=margin,
                traces=traces,
                step_compiles=worst_case.step_compiles() - steps0,
                phase=phase,
            )
            print(
                f"seed {seed} {method:8s}: best {row[method]['final']:.2f} in {seed_budget:g} s, "
                f"{row[method]['rollouts_in_budget']} rollouts, first result after {first:.1f} s, "
                f"margin {margin:.4f}, traces {traces}, load {os.getloadavg()[0]:.1f}",
                flush=True,
            )
        runs.append(row)
        if args.json:  # after every seed: a run stopped at a time limit keeps the seeds it finished
            _write_json(dict(args=vars(args), runs=runs), args.json)
    return dict(args=vars(args), runs=runs)


def _write_json(data: dict, path: str) -> None:
    os.makedirs(os.path.dirname(os.path.abspath(path)), exist_ok=True)
    with open(path, "w") as f:
        json.dump(data, f)


def _ascent_began(res: worst_case.SearchResult) -> float:
    """Seconds into a screened search when its ascent began: the last screen batch up to its first
    ascent iteration (the screen goes on beside the ascent, so its last batch is near the end)."""
    sw = np.asarray(res.screen_wall_s)
    first = float(np.asarray(res.wall_s)[0]) if len(res.wall_s) else np.inf
    before = sw[sw <= first]
    return float(before[-1]) if len(before) else 0.0


def _in_time_order(data: dict) -> dict:
    """A saved run with every gradient trace in time order. Traces saved before the screen's rows
    and the ascent's were merged by time list the screen's rows, then the ascent's, each ascent
    row holding the best of its iteration and the screen's *final* best; such a row's own value is
    known only where it exceeds that final best, and elsewhere it is left out (the screen's rows
    stand there). Traces already in time order are returned as they are."""
    for row in data["runs"]:
        r = row.get("gradient")
        if r is None or np.all(np.diff(r["wall"]) >= 0):
            continue
        wall, best = np.asarray(r["wall"]), np.asarray(r["best"])
        phase, drawn = np.asarray(r["phase"]), np.asarray(r["rollouts"])
        screen = phase == "screen"
        final = best[screen][-1]
        value = np.where(screen | (best > final), best, -np.inf)
        order = np.argsort(wall, kind="stable")
        ascent = ~screen[order]
        starts = data["args"]["starts"]
        rollouts = np.maximum.accumulate(np.where(ascent, 0, drawn[order])) + starts * np.cumsum(ascent)
        r.update(
            wall=wall[order].tolist(),
            best=np.maximum.accumulate(value[order]).tolist(),
            phase=phase[order].tolist(),
            rollouts=rollouts.astype(int).tolist(),
        )
    return data


def _seed_budget(args, seed: int) -> float:
    """Seconds per method for ``seed``: its entry of ``--seed-budgets`` (in seed order), else ``--budget``."""
    given = getattr(args, "seed_budgets", None)
    return float(given[seed - args.first_seed]) if given else float(args.budget)


def at_time(data: dict, t: float) -> dict:
    """The runs cut at ``t`` seconds: per seed whose budget reached ``t``, each method's best so far
    at ``t`` (its budget curve, compilation included) and its rollouts by then. A method's
    schedule does not depend on its budget, so a longer run's curve holds the shorter run."""
    runs = []
    for row in data["runs"]:
        if row.get("budget", data["args"]["budget"]) < t:
            continue
        cut = dict(seed=row["seed"], budget=t)
        for method in ("gradient", "random"):
            if method in row:
                r = dict(row[method])
                wall = np.asarray(r["wall"])
                within = wall <= t
                r["final"] = float(np.asarray(r["best"])[within][-1]) if within.any() else float("nan")
                r["rollouts_in_budget"] = int(np.asarray(r["rollouts"])[within][-1]) if within.any() else 0
                cut[method] = r
        runs.append(cut)
    return dict(args=dict(data["args"], budget=t), runs=runs)


def _label(args: dict) -> str:
    """The gradient arm's name in the figure: what it ran."""
    parts = ["gradient (projected ascent"]
    if args.get("screen", 0) > 0:
        parts.append(f", starts from a forward screen of ≥ {args['screen']} draws")
    if args.get("proxy", "none") == "auto" and any(o.startswith("plant.kind=mjx") for o in args.get("set", [])):
        parts.append(", steered by the pure-JAX arm's gradient")
    return "".join(parts) + ")"


def plot(data: dict, path: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    budget = data["args"]["budget"]
    horizon = data["args"]["steps"] * 0.04  # configs/worst_case.yaml's dt
    fig, axes = plt.subplots(1, 2, figsize=(11, 4.2), layout="constrained")
    colors = dict(gradient="tab:red", random="tab:blue")
    labels = dict(gradient=_label(data["args"]), random="random, margin in (0, 0.02)")
    for method in ("gradient", "random"):
        rows = [row for row in data["runs"] if method in row]
        for i, row in enumerate(rows):
            r = row[method]
            lab = labels[method] if i == 0 else None
            axes[0].step(r["wall"], r["best"], where="post", color=colors[method], lw=1.2, alpha=0.8, label=lab)
            axes[1].step(r["rollouts"], r["best"], where="post", color=colors[method], lw=1.2, alpha=0.8, label=lab)
    axes[0].axvline(budget, color="0.4", ls="--", lw=1)
    axes[0].set_xlabel("wall time since the call (s), compilation included")
    axes[1].set_xlabel("rollouts on the searched plant (gradient: screen, then S per iteration)")
    axes[1].set_xscale("log")
    for ax in axes:
        ax.set_ylabel(f"best objective: tool error after {horizon:g} s (° + mm)")
        ax.grid(alpha=0.3)
    # one legend under both panels: the gradient arm's label is long
    fig.legend(*axes[0].get_legend_handles_labels(), loc="outside lower center", fontsize=8)
    n = len(data["runs"])
    plant = next((o.split("=", 1)[1] for o in data["args"].get("set", []) if o.startswith("plant.kind=")), "kinematic")
    fig.suptitle(f"Worst calibration inside Theorem 1's set, {plant} plant, oracle estimator: {n} seeds")
    fig.savefig(path, dpi=120)
    plt.close(fig)


def write_csv(data: dict, path: str) -> None:
    """The budget curves, one row per result: seed, method, phase (gradient: screen or ascent),
    wall time (s, compilation included), rollouts on the searched plant, best value so far."""
    with open(path, "w") as f:
        f.write("seed,method,phase,wall_s,rollouts,best\n")
        for row in data["runs"]:
            for method in ("gradient", "random"):
                if method not in row:
                    continue
                r = row[method]
                phase = r.get("phase") or [method] * len(r["wall"])
                for ph, w, n, b in zip(phase, r["wall"], r["rollouts"], r["best"]):
                    f.write(f"{row['seed']},{method},{ph},{w:.4f},{n},{b:.6g}\n")


def merge(paths: list[str]) -> dict:
    """Runs of one method each (``--methods``) joined by seed; the first file's arguments."""
    datas = []
    for p in paths:
        with open(p) as f:
            datas.append(json.load(f))
    rows: dict[int, dict] = {}
    for d in datas:
        for row in d["runs"]:
            rows.setdefault(row["seed"], dict(seed=row["seed"])).update(
                {k: v for k, v in row.items() if k in ("gradient", "random")}
            )
    args = dict(datas[0]["args"])
    for d in datas[1:]:  # the gradient arm's settings from the file that ran it
        if "gradient" in d["args"].get("methods", ["gradient"]):
            args.update({k: v for k, v in d["args"].items() if k not in ("methods", "budget")})
    args["budgets"] = sorted({row.get("budget", d["args"]["budget"]) for d in datas for row in d["runs"]})
    return dict(args=args, runs=[rows[k] for k in sorted(rows)])


def _best(x: float) -> str:
    """A best value, or that the method had none inside the budget (its compile took longer)."""
    return "none in budget" if np.isnan(x) else f"{x:.1f}"


def _median_of_results(values: list[float]) -> float:
    """The median over the seeds where the method had a result (nan where it had none)."""
    kept = [v for v in values if not np.isnan(v)]
    return float(np.median(kept)) if kept else float("nan")


def table(data: dict) -> str:
    budget = data["args"]["budget"]
    lines = [
        "| seed | gradient: best | rollouts | first result (s) | random: best | rollouts | first result (s) |",
        "|---|---|---|---|---|---|---|",
    ]
    none = dict(final=float("nan"), rollouts_in_budget=0, first_s=float("nan"))
    for row in data["runs"]:
        g, r = row.get("gradient", none), row.get("random", none)
        lines.append(
            f"| {row['seed']} | {_best(g['final'])} | {g['rollouts_in_budget']} | {g['first_s']:.1f} | "
            f"{_best(r['final'])} | {r['rollouts_in_budget']} | {r['first_s']:.1f} |"
        )
    gm, rm = (_median_of_results([row[m]["final"] for row in data["runs"] if m in row]) for m in ("gradient", "random"))
    best = lambda x: -np.inf if np.isnan(x) else x  # a method with a result beats one without
    both = [row for row in data["runs"] if "gradient" in row and "random" in row]
    wins = sum(best(row["gradient"]["final"]) > best(row["random"]["final"]) for row in both)
    lines.append(f"| median | **{_best(gm)}** | | | **{_best(rm)}** | | |")
    lines.append(f"\nAt {budget:g} s each: the gradient search wins {wins} of {len(both)} seeds.")
    return "\n".join(lines)


def ablation(args) -> None:
    """Constraint handling × optimiser at a fixed iteration count (compilation excluded)."""
    setup, base, lcfg = _setup(args.steps, jnp.float32, tuple(args.set))
    print("| constraint | optimizer | median best | feasible candidates | best per seed |")
    print("|---|---|---|---|---|")
    for constraint in ("project", "penalty", "none"):
        for optimizer in ("ascent", "adam"):
            settings = worst_case.SearchSettings(
                n_starts=args.starts,
                iterations=args.iterations,
                learning_rate=args.learning_rate if optimizer == "ascent" else 0.1,
                constraint=constraint,
                optimizer=optimizer,
                margin_floor=args.floor,
            )
            bests, feas = [], []
            for seed in range(args.seeds):
                res = worst_case.search(setup.plant, setup.scene, base, lcfg, settings, seed=seed)
                # the best *feasible* (margin > 0) candidate, whatever the search's own constraint
                ok = np.asarray(res.margin_history) > 0
                h = np.where(ok, np.asarray(res.history), -np.inf)
                bests.append(float(h.max()))
                feas.append(float(ok.mean()))
            print(
                f"| {constraint} | {optimizer} | {np.median(bests):.1f} | {np.mean(feas):.0%} | "
                f"{', '.join(f'{b:.1f}' for b in bests)} |",
                flush=True,
            )


def main() -> None:
    p = argparse.ArgumentParser(description=(__doc__ or "").split("\n\n")[0])
    p.add_argument("--seeds", type=int, default=5)
    p.add_argument("--first-seed", type=int, default=0, dest="first_seed", help="seeds first-seed, first-seed + 1, ...")
    p.add_argument("--budget", type=float, default=40.0, help="seconds per method and seed")
    p.add_argument(
        "--seed-budgets",
        type=float,
        nargs="+",
        default=None,
        dest="seed_budgets",
        help="seconds per method for each seed in order (in place of --budget), e.g. 300 90 90",
    )
    p.add_argument("--at", type=float, nargs="+", default=None, help="print the table cut at each of these times (s)")
    p.add_argument("--steps", type=int, default=50, help="horizon (control steps)")
    p.add_argument("--starts", type=int, default=16)
    p.add_argument("--learning-rate", type=float, default=0.3, dest="learning_rate")
    p.add_argument("--floor", type=float, default=1e-3, help="margin floor of the gradient search")
    p.add_argument("--batch", type=int, default=512, help="random search batch")
    p.add_argument("--set", action="append", default=[], help="a config override, e.g. plant.kind=mjx_arm (repeatable)")
    p.add_argument(
        "--methods",
        default="gradient,random",
        type=lambda v: v.split(","),
        help="the arms to run (gradient, random, or both, comma-separated): one per run to fit a device's limit",
    )
    p.add_argument(
        "--screen",
        type=int,
        default=0,
        help="gradient: starts from the best of at least this many forward-screened draws (0: uniform starts)",
    )
    p.add_argument(
        "--screen-batch",
        type=int,
        default=None,
        dest="screen_batch",
        help="draws per screened batch (default --starts)",
    )
    p.add_argument(
        "--ascent-share",
        type=float,
        default=1.0,
        dest="ascent_share",
        help="gradient: the largest share of the time the ascent's steps take beside the screen (Screen.ascent_share)",
    )
    p.add_argument(
        "--scales",
        type=int,
        default=1,
        help="gradient: starts per screened point, learning rates learning_rate·4^-r (Screen.scales)",
    )
    p.add_argument(
        "--proxy",
        choices=("auto", "none"),
        default="none",
        help="gradient: auto steers by the pure-JAX arm's gradient where the plant is the MJX arm "
        "(values stay the MJX arm's)",
    )
    p.add_argument(
        "--overlap",
        choices=("auto", "on", "off"),
        default="auto",
        help="gradient: screen while the step compiles (auto: on a GPU)",
    )
    p.add_argument(
        "--compile-once",
        action="store_true",
        dest="compile_once",
        help="compile each method once (seed 0, cold) and charge that time to every later seed's clock",
    )
    p.add_argument("--replot", action="store_true", help="redraw the figure and table of --json")
    p.add_argument("--merge", nargs="+", default=None, help="join these JSON files (one method each) into --json")
    p.add_argument("--ablation", action="store_true")
    p.add_argument("--iterations", type=int, default=100, help="iterations of the ablation")
    p.add_argument("--out", default=os.path.join(ROOT, "docs", "figures", "worst_case_bench.png"))
    p.add_argument("--json", default=os.path.join(ROOT, "runs", "worst_case_bench.json"))
    p.add_argument("--csv", default=None, help="the budget curves (default: --json with .csv)")
    args = p.parse_args()
    unknown = set(args.methods) - {"gradient", "random"}
    if unknown:
        p.error(f"--methods: unknown {sorted(unknown)} (gradient, random)")
    if args.seed_budgets:
        if len(args.seed_budgets) != args.seeds:
            p.error(f"--seed-budgets: {len(args.seed_budgets)} budgets for --seeds {args.seeds}")
        args.budget = max(args.seed_budgets)  # the figure's line and the default table
    print(f"{platform.node()}: {os.cpu_count()} CPUs, JAX {jax.__version__} {jax.devices()[0].platform}", flush=True)
    if args.ablation:
        ablation(args)
        return
    t0 = time.perf_counter()
    if args.merge:
        data = merge(args.merge)
    elif args.replot:  # redraw a saved run
        with open(args.json) as f:
            data = _in_time_order(json.load(f))
    else:
        data = bench(args)
    if not args.replot:
        _write_json(data, args.json)
    csv = args.csv or os.path.splitext(args.json)[0] + ".csv"
    write_csv(data, csv)
    plot(data, args.out)
    for t in args.at or [data["args"]["budget"]]:
        print(table(at_time(data, t)))
    print(f"wrote {args.out}, {args.json}, {csv} ({time.perf_counter() - t0:.0f} s)")


if __name__ == "__main__":
    main()
