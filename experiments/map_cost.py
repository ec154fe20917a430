"""What a noisy robustness map costs: fixed blocks that wait for their slowest trial against a
queue that pays for the steps its trials take.

    python experiments/map_cost.py                       # the 10,000-calibration map (6 × 6 cells × 278)
    python experiments/map_cost.py --per-cell 8 --max-steps 100     # smoke
    python experiments/map_cost.py --rollouts refill --workers 1 2   # one process against two, one per core

The map is ``configs/sweep_noisy_focal_rtilde.yaml`` (focal scale × R̃ angle at σ = 0.5 px, the
hand-over recipe of :mod:`jvs.loop.recipes`, kinematic plant) with ``--per-cell`` trials per cell. It
runs through :func:`jvs.batch.sweep.sweep` twice in one process, on the same trials and the same block
size: once with ``rollout=EarlyExit()`` (a block of ``--block`` trials ends once its slowest
trial has) and once with ``rollout=Refill()`` (``--block`` slots over each chunk's queue), each
in every worker count of ``--workers`` (:class:`jvs.batch.execution.Workers`: processes pinned one per core, each
sweeping a strided share; their results are bitwise those of one process). Each wall time
includes compiling (a fresh jit for each rollout, and each worker process compiles its own). Printed: wall, the steps the trials
took (sum of ``steps``), the effective trial-steps/s (steps taken ÷ wall), and how each run
agrees with the first: bitwise for another worker count of the same rollout, in outcomes and
step counts for the other rollout (not bitwise: other compiled shapes).
"""

from __future__ import annotations

import dataclasses
import os
import sys
import time

import numpy as np
from common import machine, markdown_table, parser

from jvs import loop
from jvs.app import config as cfgmod
from jvs.app import factory
from jvs.batch import execution, sampling, sweep

CONFIG = os.path.join(os.path.dirname(__file__), "..", "configs", "sweep_noisy_focal_rtilde.yaml")


def main(argv=None) -> None:
    p = parser(__doc__)
    p.add_argument("--per-cell", type=int, default=278, help="trials per cell of the 6 × 6 grid")
    p.add_argument("--max-steps", type=int, default=None, help="the recipe's horizon (default its own)")
    p.add_argument("--block", type=int, default=256, help="trials per block / slots of the queue")
    p.add_argument("--chunk", type=int, default=2048, help="trials per chunk (one queue per chunk)")
    p.add_argument("--rollouts", nargs="+", default=["early_exit", "refill"], choices=["early_exit", "refill"])
    p.add_argument("--workers", nargs="+", type=int, default=[1], help="worker processes (one per core), each run")
    args = p.parse_args(argv)

    overrides = [f"sweep.grid.per_cell={args.per_cell}"]
    if args.max_steps is not None:
        overrides.append(f"loop.horizon.max_steps={args.max_steps}")
    cfg = cfgmod.from_dict(cfgmod.read_yaml(CONFIG), overrides, "sweep")
    setup = factory.build(cfg)
    sw = cfg.sweep
    trials, _ = sampling.grid(
        sw.distribution, setup.scene, sw.grid.x, sw.grid.y, sw.grid.per_cell, seed=sw.seed, gains=setup.gains
    )
    n = sweep.batch_size(trials)
    print(f"{n} trials, ≤ {setup.loop.max_steps} steps, block {args.block}, chunk {args.chunk}; {machine()}")
    rows, results = [], {}
    for kind in args.rollouts:
        rollout = loop.EarlyExit() if kind == "early_exit" else loop.Refill()
        lp = dataclasses.replace(setup.loop, rollout=rollout)
        for workers in args.workers:
            t0 = time.perf_counter()
            m = sweep.sweep(
                setup.plant,
                setup.scene,
                trials,
                lp,
                chunk_size=args.chunk,
                block_size=args.block,
                execution=execution.Workers(workers),
            )
            wall = time.perf_counter() - t0
            taken = int(np.sum(m["steps"]))
            results[kind, workers] = m
            ok = (m["rot_err_deg"] <= 0.3) & (m["trans_err_mm"] <= 3.0) & (m["outcome"] == 0)
            within = float(np.mean(ok))
            rows.append(
                [
                    kind,
                    str(workers),
                    f"{wall:.0f}",
                    f"{taken:,}",
                    f"{taken / wall:,.0f}",
                    f"{np.median(m['steps']):.0f}",
                    f"{within:.3f}",
                ]
            )
            print(f"  {kind}, {workers} worker(s): {wall:.1f} s", file=sys.stderr)
    print()
    print(
        markdown_table(
            [
                "rollout",
                "workers",
                "wall (s, compile included)",
                "steps taken",
                "trial-steps/s",
                "median steps",
                "within 0.3° & 3 mm",
            ],
            rows,
        )
    )
    first = next(iter(results.values()))
    for (kind, workers), m in list(results.items())[1:]:
        if kind == next(iter(results))[0]:
            same = all(np.array_equal(first[k], m[k], equal_nan=True) for k in first)
            print(f"\n{kind}, {workers} worker(s): bitwise the metrics of the first run: {same}")
        else:
            same = float(np.mean((first["outcome"] == m["outcome"]) & (first["steps"] == m["steps"])))
            print(f"\n{kind}, {workers} worker(s): same outcome and step count in {same:.3f} of the trials")


if __name__ == "__main__":
    main()
