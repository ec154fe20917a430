"""Monte Carlo sweeps: thousands of closed-loop trials in one call, chunked, sharded, resumable.

:func:`sweep` runs a batched :class:`jvs.loop.Trial` (from :mod:`jvs.sampling` or anywhere) through
:func:`jvs.metrics.trial_metrics`. Two sizes, two jobs:

* ``block_size``: the one shape that is ever compiled. Every call runs exactly ``block_size``
  trials per device (the last block padded with copies of the last trial), so a trial's result
  is bitwise independent of ``chunk_size``, of the number of trials and of where it sits in the
  batch (XLA picks kernels by shape, and a closed loop amplifies last-bit differences into other
  step counts, so only a fixed shape makes results reproducible).
* ``chunk_size``: how many trials go into one file ``chunk_XXXXX.npz`` under ``out_dir`` (the
  unit of resuming and of the progress bar).

Blocks are split over all local devices with ``shard_map`` on a 1-D mesh (axis ``"batch"``).
The store (:mod:`jvs.store`) makes a rerun with the same inputs resume where the last one stopped
and end bitwise identical to an uninterrupted run; a rerun with other inputs is refused.
"""

from __future__ import annotations

import os
from collections.abc import Callable

import jax
import numpy as np
from jax.sharding import Mesh, NamedSharding
from jax.sharding import PartitionSpec as P

from jvs import store
from jvs.loop import LoopConfig, Scene, Trial
from jvs.metrics import METRICS, trial_metrics
from jvs.plants.base import Plant

#: the default number of trials per device in one compiled call
BLOCK_SIZE = 256


def batch_size(trials: Trial) -> int:
    """Leading-axis length of a batched Trial; ValueError if the leaves disagree."""
    leaves = jax.tree.leaves(trials)
    sizes = {int(np.shape(leaf)[0]) if np.ndim(leaf) else -1 for leaf in leaves}
    if len(sizes) != 1 or -1 in sizes:
        raise ValueError(f"trials must have one leading batch axis on every leaf, got leading sizes {sorted(sizes)}")
    return sizes.pop()


_RUNNERS: dict = {}


def _runner(cfg: LoopConfig, devices: tuple):
    """jit(shard_map(vmap(trial_metrics))) over a 1-D mesh of ``devices``; one per (cfg, devices)."""
    key = (cfg, devices)
    if key not in _RUNNERS:
        mesh = Mesh(np.array(devices, dtype=object), ("batch",))

        def local(plant, scene, trials):
            return jax.vmap(trial_metrics, in_axes=(None, None, 0, None))(plant, scene, trials, cfg)

        # check_vma=False: the loop's scan starts from constants (replicated) and carries per-trial
        # values (varying); every trial is independent, so nothing crosses devices anyway.
        f = jax.shard_map(local, mesh=mesh, in_specs=(P(), P(), P("batch")), out_specs=P("batch"), check_vma=False)
        _RUNNERS[key] = (jax.jit(f), NamedSharding(mesh, P("batch")), NamedSharding(mesh, P()))
    return _RUNNERS[key]


def _take(trials: Trial, idx: np.ndarray) -> Trial:
    return jax.tree.map(lambda leaf: np.asarray(leaf)[idx], trials)


def _positive_int(value, name: str) -> int:
    if not isinstance(value, (int, np.integer)) or isinstance(value, bool) or value < 1:
        raise ValueError(f"{name} must be a positive integer, got {value!r}")
    return int(value)


def sweep(
    plant: Plant,
    scene: Scene,
    trials: Trial,
    cfg: LoopConfig,
    chunk_size: int = 1024,
    out_dir: str | None = None,
    progress: bool = True,
    devices=None,
    on_chunk: Callable[[int, dict], None] | None = None,
    block_size: int = BLOCK_SIZE,
) -> dict[str, np.ndarray]:
    """Run every trial of a batch; in fixed-size blocks, sharded over devices, resumable.

    Args:
      plant: a :class:`jvs.plants.base.Plant` (shared by all trials).
      scene: the shared scene.
      trials: a :class:`Trial` with a leading batch axis N on every leaf.
      cfg: loop settings (``keep_trajectory`` must be False).
      chunk_size: trials per chunk file (and progress update); results do not depend on it.
      out_dir: folder for ``manifest.json``, ``chunk_XXXXX.npz`` and ``metrics.npz``; a rerun
        resumes from the chunks present. None keeps everything in memory.
      progress: show a tqdm bar (trials).
      devices: devices of the 1-D mesh (default ``jax.devices()``).
      on_chunk: called as ``on_chunk(i, metrics_of_chunk_i)`` after chunk i is computed and
        written (not for chunks loaded on resume).
      block_size: trials per device in each compiled call (the one compiled shape; memory
        bound). Results are bitwise independent of ``chunk_size`` and of the device count.

    Returns:
      name -> (N,) numpy array for every name of :data:`jvs.metrics.METRICS`, in trial order.

    Example:
      >>> trials, params = sampling.sample(sampling.TrialDistribution(r_tilde_deg=(0, 120)),
      ...                                  scene, 10_000, seed=0)
      >>> m = sweep(KinematicPlant(), scene, trials, LoopConfig(estimator="oracle"))
    """
    if not isinstance(cfg, LoopConfig):
        raise ValueError(f"cfg must be a LoopConfig, got {type(cfg).__name__}")
    if cfg.keep_trajectory:
        raise ValueError("cfg.keep_trajectory must be False for a sweep (per-step arrays of N trials)")
    if not isinstance(trials, Trial):
        raise ValueError(f"trials must be a batched jvs.loop.Trial, got {type(trials).__name__}")
    chunk_size = _positive_int(chunk_size, "chunk_size")
    block_size = _positive_int(block_size, "block_size")
    n = batch_size(trials)
    chunk_size = min(chunk_size, n)
    devices = tuple(jax.devices() if devices is None else devices)
    if not devices:
        raise ValueError("devices must name at least one device")
    n_chunks = -(-n // chunk_size)
    call = block_size * len(devices)  # trials per compiled call

    if out_dir is not None:
        manifest = dict(
            version=store.MANIFEST_VERSION,
            n=n,
            chunk_size=chunk_size,
            block_size=block_size,
            n_chunks=n_chunks,
            inputs_hash=store.inputs_hash(plant, scene, trials, cfg),
            cfg=repr(cfg),
            plant=f"{type(plant).__module__}.{type(plant).__qualname__}",
        )
        store.prepare_dir(out_dir, manifest)
        final = os.path.join(out_dir, "metrics.npz")
        if os.path.exists(final):
            with np.load(final) as z:
                return {k: z[k] for k in METRICS}

    run, batch_sharding, replicated = _runner(cfg, devices)
    plant_d = jax.device_put(plant, replicated)
    scene_d = jax.device_put(scene, replicated)
    host_trials = jax.tree.map(np.asarray, trials)

    def run_range(lo: int, hi: int) -> dict:
        outs = []
        for start in range(lo, hi, call):
            idx = np.minimum(np.arange(start, start + call), hi - 1)  # pad with the range's last trial
            out = run(plant_d, scene_d, jax.device_put(_take(host_trials, idx), batch_sharding))
            outs.append({k: np.asarray(out[k])[: min(call, hi - start)] for k in METRICS})
        return {k: np.concatenate([o[k] for o in outs]) for k in METRICS}

    from tqdm.auto import tqdm

    parts: list[dict] = []
    with tqdm(total=n, unit="trial", disable=not progress, desc=f"sweep[{cfg.estimator}]") as bar:
        for i in range(n_chunks):
            lo, hi = i * chunk_size, min((i + 1) * chunk_size, n)
            path = store.chunk_path(out_dir, i) if out_dir is not None else None
            data = store.load_chunk(path, METRICS, hi - lo) if path is not None else None
            if data is None:
                data = run_range(lo, hi)
                if path is not None:
                    store.save_npz(path, data)
                if on_chunk is not None:
                    on_chunk(i, data)
            parts.append(data)
            bar.update(hi - lo)

    metrics = {k: np.concatenate([p[k] for p in parts]) for k in METRICS}
    if out_dir is not None:
        store.save_npz(os.path.join(out_dir, "metrics.npz"), metrics)
    return metrics
