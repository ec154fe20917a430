"""The small linear-algebra loops unrolled or rolled (``jvs.linalg.UNROLL``; loops by default on a
CPU): compile time and trial-steps per second of the same closed loop, timed in one process,
alternating.

    python experiments/unroll_cost.py [--batch 1024] [--steps 50] [--rounds 7]

The paper's recipe (kinematic plant, float32, the stop rule off: every trial runs every step).
Both programs are compiled first; then each round times one call of each, in turn, so that a
machine whose speed drifts (a shared CPU) slows both alike; the medians over the rounds and the
median of the per-round ratios are printed. The results agree bitwise (checked here too).
"""

from __future__ import annotations

import dataclasses
import statistics
import time

import jax
import numpy as np
from common import machine, parser

from jvs import control, linalg, loop, recipes, stopping
from jvs.plants.kinematic import KinematicPlant


def compiled(unroll: bool, trials, lp):
    linalg.UNROLL = unroll  # read when the loop is traced
    scene = loop.default_scene()
    run = jax.jit(lambda tr: loop.run_batch(KinematicPlant(), scene, tr, lp).trans_err_mm)
    t0 = time.perf_counter()
    exe = run.lower(trials).compile()
    return exe, time.perf_counter() - t0


def main(argv=None) -> None:
    p = parser(__doc__)
    p.add_argument("--batch", type=int, default=1024)
    p.add_argument("--steps", type=int, default=50)
    p.add_argument("--rounds", type=int, default=7)
    args = p.parse_args(argv)
    print(machine())
    scene = loop.default_scene()
    lp = dataclasses.replace(
        loop.replace_nested(recipes.recipe("paper"), {"horizon": {"max_steps": args.steps}}), stop=stopping.NeverStop()
    )
    a = np.asarray(scene.camera.a) * np.array([[1.2], [1.2], [1.0]])
    one = loop.make_trial(a, (0.1, -0.15, 0.2), (0.04, -0.02, 0.05), noise_px=0.5, gains=control.Gains.default())
    trials = jax.tree.map(lambda x: np.broadcast_to(x, (args.batch, *np.shape(x))), one)
    trials = dataclasses.replace(trials, key=jax.random.split(jax.random.PRNGKey(0), args.batch))
    exes, compile_s = {}, {}
    for unroll in (True, False):
        exes[unroll], compile_s[unroll] = compiled(unroll, trials, lp)
    outs = {u: np.asarray(jax.block_until_ready(exes[u](trials))) for u in exes}  # warm
    assert np.array_equal(outs[True], outs[False]), "unrolled and rolled loops differ"
    times = {True: [], False: []}
    for _ in range(args.rounds):
        for u in (True, False):
            t0 = time.perf_counter()
            jax.block_until_ready(exes[u](trials))
            times[u].append(time.perf_counter() - t0)
    n = args.batch * args.steps
    ratios = [r / u for u, r in zip(times[True], times[False], strict=True)]
    for u, name in ((True, "unrolled"), (False, "rolled")):
        print(
            f"{name}: compile {compile_s[u]:.1f} s, {n / statistics.median(times[u]):.3g} trial-steps/s (median of {args.rounds})"
        )
    print(
        f"rolled / unrolled time per call: median {statistics.median(ratios):.2f} (rounds {min(ratios):.2f}–{max(ratios):.2f}); results bitwise equal"
    )


if __name__ == "__main__":
    main()
