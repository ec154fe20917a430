"""Monte Carlo sweeps: thousands of closed-loop trials in one call, chunked, sharded, resumable.

:func:`sweep` is the one runner: it runs a batched :class:`jvs.loop.Trial` (from
:mod:`jvs.batch.sampling` or anywhere) through :func:`jvs.batch.metrics.trial_metrics`, cut
into fixed-shape blocks and resumable chunks (:mod:`jvs.batch.chunks`), under an execution
(:mod:`jvs.batch.execution`: in this process, a process per CPU core, one process per host). A
trial's result is bitwise independent of ``chunk_size``, of the execution and of its place in
the batch; a rerun into the same folder resumes where the last one stopped and ends bitwise
identical to an uninterrupted run.

Sizes: a block never holds more trials than there are (``block_size`` is capped at
``ceil(N / devices)``, so a batch smaller than the block compiles its own, smaller shape), and
the one compiled block is checked against the memory free on its device before it runs
(:class:`TooLarge` names ``block_size``); :func:`free_bytes` is what is free.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from jvs.batch import execution as execution_mod
from jvs.batch.chunks import BLOCK_SIZE, Job, TooLarge, batch_size, free_bytes, gigabytes, host_free_bytes
from jvs.batch.metrics import METRICS
from jvs.batch.progress import Progress
from jvs.loop import Loop, Scene, Trial
from jvs.plants.base import Plant

__all__ = ["BLOCK_SIZE", "METRICS", "TooLarge", "batch_size", "free_bytes", "gigabytes", "host_free_bytes", "sweep"]


def _positive_int(value, name: str) -> int:
    if not isinstance(value, (int, np.integer)) or isinstance(value, bool) or value < 1:
        raise ValueError(f"{name} must be a positive integer, got {value!r}")
    return int(value)


def sweep(
    plant: Plant,
    scene: Scene,
    trials: Trial,
    cfg: Loop,
    *,
    execution: execution_mod.Execution | None = None,
    chunk_size: int = 1024,
    block_size: int = BLOCK_SIZE,
    out_dir: str | None = None,
    progress: bool | Progress = False,
    on_chunk: Callable[[int, dict], None] | None = None,
    per_trial_scene: bool = False,
) -> dict[str, np.ndarray]:
    """Run every trial of a batch; in fixed-size blocks, resumable, under an execution.

    Args:
      plant: a :class:`jvs.plants.base.Plant` (shared by all trials).
      scene: the shared scene; with ``per_trial_scene``, one scene per trial (leading axis N:
        each trial's own true camera, say).
      trials: a :class:`Trial` with a leading batch axis N on every leaf.
      cfg: loop settings (``save.trajectory`` must be False).
      execution: how the chunks run (:mod:`jvs.batch.execution`): ``InProcess(devices)`` (the
        default), ``Workers(count)`` (a process per core; ``"auto"``: one per core on the CPU
        backend for a sweep of at least four blocks per core), ``Hosts(p, P)``.
      chunk_size: trials per chunk file (and progress line); results do not depend on it.
      block_size: trials per device in each compiled call (the one compiled shape; memory
        bound), at most ``ceil(N / devices)``; with a :class:`jvs.loop.Refill` rollout, the
        slots of each device's queue. Results are bitwise independent of ``chunk_size``, of the
        execution and of the device count, and of N for N ≥ ``block_size`` × devices.
      out_dir: folder for ``manifest.json``, ``chunk_XXXXX.npz`` and ``metrics.npz`` (one per
        share under workers or hosts); a rerun resumes from the chunks present. None keeps
        everything in memory.
      progress: a :class:`jvs.batch.progress.Progress` told of every chunk, or True for a tqdm
        bar of its own.
      on_chunk: called as ``on_chunk(i, metrics_of_chunk_i)`` after a chunk is computed and
        written (not for chunks loaded on resume), ``i`` counting chunks in the order they end.
      per_trial_scene: ``scene`` has the trials' leading axis.

    Raises:
      ValueError: bad arguments, or ``out_dir`` holds another sweep; :class:`TooLarge` (a
        ValueError) when one block would not fit in the memory free. Under workers, a worker's
        exception is raised here, and RuntimeError when a worker ends without a result.

    Returns:
      name -> (N,) numpy array for every name of :data:`jvs.batch.metrics.METRICS`, in trial order.

    Example:
      >>> trials, params = sampling.sample(sampling.TrialDistribution(r_tilde_deg=(0, 120)),
      ...                                  scene, 10_000, seed=0)
      >>> m = sweep(KinematicPlant(), scene, trials, Loop(estimator="oracle"))
    """
    if not isinstance(cfg, Loop):
        raise ValueError(f"cfg must be a jvs.loop.Loop, got {type(cfg).__name__}")
    if cfg.save.trajectory:
        raise ValueError("cfg.save.trajectory must be False for a sweep (per-step arrays of N trials)")
    if not isinstance(trials, Trial):
        raise ValueError(f"trials must be a batched jvs.loop.Trial, got {type(trials).__name__}")
    chunk_size = _positive_int(chunk_size, "chunk_size")
    block_size = _positive_int(block_size, "block_size")
    n = batch_size(trials)
    if per_trial_scene:
        try:
            lead = batch_size(scene)
        except ValueError:  # leaves without one common leading axis
            lead = None
        if lead != n:
            raise ValueError(f"per_trial_scene: the scene's leading axis must be the {n} trials', got {lead}")
    job = Job(plant, scene, trials, cfg, chunk_size, block_size, per_trial_scene)
    own = Progress(n, label=f"sweep[{cfg.estimator}]", bar=True) if progress is True else None
    tracker = own or (progress if isinstance(progress, Progress) else None)
    try:
        return (execution or execution_mod.InProcess()).run(job, out_dir, tracker, on_chunk)
    finally:
        if own is not None:
            own.close()
