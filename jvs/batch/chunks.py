"""The one chunk loop of every sweep: fixed-shape blocks, sharded over this process's devices, resumable.

:func:`run_chunks` runs a :class:`Job` (the trials of a sweep and how to cut them) in this
process; the executions of :mod:`jvs.batch.execution` (in process, a process per core,
``jax.distributed`` hosts) all end here, each with its share of the trials. Two sizes, two jobs:

* ``block_size``: the one shape that is ever compiled. Every call runs exactly ``block_size``
  trials per device (the last block padded with copies of the last trial), so a trial's result
  is bitwise independent of ``chunk_size``, of the number of trials and of where it sits in the
  batch (XLA picks kernels by shape, and a closed loop amplifies last-bit differences into other
  step counts, so only a fixed shape makes results reproducible).
* ``chunk_size``: how many trials go into one file ``chunk_XXXXX.npz`` (the unit of resuming and
  of progress).

With a queued rollout (:class:`jvs.loop.Refill`) a chunk runs as one queue per device
(:func:`jvs.loop.run_queue`): ``block_size`` slots step together and a slot whose trial has ended
takes the chunk's next trial, so a chunk costs the sum of its trials' steps instead of blocks ×
the slowest trial's steps. A trial's result is again bitwise independent of ``chunk_size`` and
of its place (the compiled shapes are the slots and the refill count).

Blocks are split over the devices with ``shard_map`` on a 1-D mesh (axis ``"batch"``). The
store (:mod:`jvs.batch.store`) makes a rerun with the same inputs resume where the last one
stopped and end bitwise identical to an uninterrupted run; a rerun with other inputs is refused.
The one compiled block is checked against the memory free on its device before it runs
(:class:`TooLarge` names ``block_size``).
"""

from __future__ import annotations

import dataclasses
import os
from collections.abc import Callable

import jax
import numpy as np
from jax.sharding import Mesh, NamedSharding
from jax.sharding import PartitionSpec as P

from jvs.batch import exported, store
from jvs.batch.metrics import METRICS, queue_metrics, trial_metrics
from jvs.batch.progress import Progress
from jvs.loop import Loop, Scene, Trial
from jvs.plants.base import Plant

#: the default number of trials per device in one compiled call
BLOCK_SIZE = 256


class TooLarge(ValueError):
    """A sweep that would not fit in memory; the message starts with the setting to lower."""


def free_bytes(device=None) -> int | None:
    """Memory free for arrays on ``device`` (default: the first device), in bytes; None if unknown.

    A GPU reports its allocator's limit less what is in use; the CPU device is the host's memory
    available to new allocations (``MemAvailable`` of ``/proc/meminfo``).
    """
    device = jax.devices()[0] if device is None else device
    try:
        stats = device.memory_stats()
    except Exception:  # a backend without statistics
        stats = None
    if stats and "bytes_limit" in stats:
        return int(stats["bytes_limit"]) - int(stats.get("bytes_in_use", 0))
    return host_free_bytes()


def host_free_bytes() -> int | None:
    """The host memory available to new allocations (bytes), or None where it cannot be read."""
    try:
        with open("/proc/meminfo") as fh:
            for line in fh:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except OSError:
        pass
    try:
        return os.sysconf("SC_AVPHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")
    except (ValueError, OSError, AttributeError):
        return None


def gigabytes(n: float) -> str:
    """``n`` bytes as ``"1.23 GB"``."""
    return f"{n / 1e9:.3g} GB"


def batch_size(trials) -> int:
    """Leading-axis length of a batched pytree (a Trial, a Scene); ValueError if the leaves disagree."""
    leaves = jax.tree.leaves(trials)
    sizes = {int(np.shape(leaf)[0]) if np.ndim(leaf) else -1 for leaf in leaves}
    if len(sizes) != 1 or -1 in sizes:
        raise ValueError(f"trials must have one leading batch axis on every leaf, got leading sizes {sorted(sizes)}")
    return sizes.pop()


_RUNNERS: dict = {}


def _runner(cfg: Loop, devices: tuple, slots: int, per_trial_scene: bool):
    """jit(shard_map(...)) over a 1-D mesh of ``devices``, one per (cfg, devices, slots, per_trial_scene):
    of vmap(trial_metrics) over a block, or, for a queued rollout, of one queue per device
    (:func:`jvs.batch.metrics.queue_metrics` over ``slots`` slots; its (1,) argument is the count
    of the device's trials that run). With ``per_trial_scene`` the scene has the trials' leading
    axis (each trial its own true camera, say) and is split like them."""
    key = (cfg, devices, slots, per_trial_scene)
    if key not in _RUNNERS:
        mesh = Mesh(np.array(devices, dtype=object), ("batch",))

        def local(plant, scene, trials, n):
            if cfg.rollout.queued:
                return queue_metrics(plant, scene, trials, cfg, slots, n[0], scene_per_trial=per_trial_scene)
            axes = (None, 0 if per_trial_scene else None, 0, None)
            return jax.vmap(trial_metrics, in_axes=axes)(plant, scene, trials, cfg)

        # check_vma=False: the loop's scan starts from constants (replicated) and carries per-trial
        # values (varying); every trial is independent, so nothing crosses devices anyway.
        specs = (P(), P("batch") if per_trial_scene else P(), P("batch"), P("batch"))
        f = jax.shard_map(local, mesh=mesh, in_specs=specs, out_specs=P("batch"), check_vma=False)
        _RUNNERS[key] = (jax.jit(f), NamedSharding(mesh, P("batch")), NamedSharding(mesh, P()))
    return _RUNNERS[key]


def _take(trials: Trial, idx: np.ndarray) -> Trial:
    return jax.tree.map(lambda leaf: np.asarray(leaf)[idx], trials)


_COMPILED: dict = {}


def _compiled(run, program_key: tuple, plant_d, scene_d, block: Trial, counts, block_size: int, devices: tuple):
    """The runner compiled for one block's shape, refused (:class:`TooLarge`) when its buffers
    exceed the memory free on a device; cached beside the runner. The traced program is kept on
    disk under ``program_key`` (:func:`jvs.batch.exported.cached`): a later process skips tracing."""
    shapes = jax.tree.map(lambda x: (np.shape(x), str(x.dtype)), (scene_d, block))
    key = (id(run), str(shapes))
    if key not in _COMPILED:
        program = exported.cached(run, program_key, plant_d, scene_d, block, counts)
        compiled = program.lower(plant_d, scene_d, block, counts).compile()
        try:
            ma = compiled.memory_analysis()
            need = (ma.temp_size_in_bytes + ma.argument_size_in_bytes + ma.output_size_in_bytes) / len(devices)
        except Exception:  # a backend without the analysis: run unchecked
            need = None
        free = free_bytes(devices[0])
        if need is not None and free is not None and need > free:
            raise TooLarge(
                f"block_size: one compiled block of {block_size} trials per device needs {gigabytes(need)} per "
                f"device, more than the {gigabytes(free)} free; lower the block size"
            )
        _COMPILED[key] = compiled
    return _COMPILED[key]


@dataclasses.dataclass(frozen=True)
class Job:
    """The trials of one sweep and how they are cut: what every execution runs.

    Attributes:
      plant: a :class:`jvs.plants.base.Plant` (shared by all trials).
      scene: the shared scene, or with ``per_trial_scene`` one scene per trial (leading axis N).
      trials: a :class:`Trial` with a leading batch axis N on every leaf (host arrays).
      cfg: loop settings (``save.trajectory`` False).
      chunk_size: trials per chunk file (capped at N).
      block_size: trials per device in each compiled call (queue slots for a queued rollout).
      per_trial_scene: ``scene`` has the trials' leading axis.
    """

    plant: Plant
    scene: Scene
    trials: Trial
    cfg: Loop
    chunk_size: int
    block_size: int
    per_trial_scene: bool = False

    @property
    def n(self) -> int:
        """The trial count N."""
        return batch_size(self.trials)

    def share(self, idx: np.ndarray) -> Job:
        """The job of trials ``idx`` (in that order), the sizes kept."""
        scene = _take(self.scene, idx) if self.per_trial_scene else self.scene
        return dataclasses.replace(self, trials=_take(self.trials, idx), scene=scene)

    def on_host(self) -> Job:
        """The job with host (numpy) arrays: pickles without starting a backend, indexes cheaply."""
        host = lambda tree: jax.tree.map(lambda x: np.asarray(x) if isinstance(x, jax.Array) else x, tree)  # noqa: E731
        return dataclasses.replace(self, plant=host(self.plant), scene=host(self.scene), trials=host(self.trials))


def run_chunks(
    job: Job,
    out_dir: str | None = None,
    devices: tuple | None = None,
    progress: Progress | None = None,
    on_chunk: Callable[[int, dict], None] | None = None,
) -> dict[str, np.ndarray]:
    """Run every trial of ``job`` in this process, chunk by chunk, over ``devices``.

    Args:
      job: the trials and their sizes.
      out_dir: folder of ``manifest.json``, ``chunk_XXXXX.npz`` and ``metrics.npz``; a rerun resumes
        from the chunks present (another job there is refused). None: in memory.
      devices: the devices of the 1-D mesh (default ``jax.devices()``).
      progress: told of the chunks found (:meth:`Progress.resumed`) and run (:meth:`Progress.chunk`).
      on_chunk: called as ``on_chunk(i, metrics_of_chunk_i)`` after chunk i is computed and written.

    Returns:
      name -> (N,) numpy array for every name of :data:`jvs.batch.metrics.METRICS`, in trial order.
    """
    cfg, n = job.cfg, job.n
    chunk_size = min(job.chunk_size, n)
    devices = tuple(jax.devices() if devices is None else devices)
    if not devices:
        raise ValueError("devices must name at least one device")
    n_chunks = -(-n // chunk_size)
    block_size = min(job.block_size, -(-n // len(devices)))  # never a block larger than the batch
    call = block_size * len(devices)  # trials per compiled call

    if out_dir is not None:
        scene_key = (job.scene, job.per_trial_scene) if job.per_trial_scene else job.scene
        manifest = dict(
            version=store.MANIFEST_VERSION,
            n=n,
            chunk_size=chunk_size,
            block_size=block_size,
            n_chunks=n_chunks,
            inputs_hash=store.inputs_hash(job.plant, scene_key, job.trials, cfg),
            cfg=repr(cfg),
            plant=f"{type(job.plant).__module__}.{type(job.plant).__qualname__}",
        )
        store.prepare_dir(out_dir, manifest)
        final = os.path.join(out_dir, "metrics.npz")
        if os.path.exists(final):
            with np.load(final) as z:
                metrics = {k: z[k] for k in METRICS}
            if progress is not None:
                progress.resumed(n_chunks, n_chunks, n)
            return metrics

    def bounds(i: int) -> tuple[int, int]:
        return i * chunk_size, min((i + 1) * chunk_size, n)

    # the chunks already written (a resumed run), found before anything is compiled
    parts: dict[int, dict] = {}
    if out_dir is not None:
        for i in range(n_chunks):
            lo, hi = bounds(i)
            data = store.load_chunk(store.chunk_path(out_dir, i), METRICS, hi - lo)
            if data is not None:
                parts[i] = data
        if parts and progress is not None:
            progress.resumed(len(parts), n_chunks, sum(bounds(i)[1] - bounds(i)[0] for i in parts))

    if len(parts) < n_chunks:
        run, batch_sharding, replicated = _runner(cfg, devices, block_size, job.per_trial_scene)
        program_key = ("jvs.batch.chunks._runner", repr(cfg), block_size, job.per_trial_scene)
        plant_d = jax.device_put(job.plant, replicated)
        host = job.on_host()
        scene_d = None if job.per_trial_scene else jax.device_put(job.scene, replicated)

    def run_call(idx: np.ndarray, counts: np.ndarray) -> dict:
        block = jax.device_put(_take(host.trials, idx), batch_sharding)
        scene = jax.device_put(_take(host.scene, idx), batch_sharding) if job.per_trial_scene else scene_d
        counts = jax.device_put(counts.astype(np.int32), batch_sharding)
        compiled = _compiled(run, program_key, plant_d, scene, block, counts, block_size, devices)
        out = compiled(plant_d, scene, block, counts)
        return {k: np.asarray(out[k]) for k in METRICS}

    def run_range(lo: int, hi: int) -> dict:
        if cfg.rollout.queued:  # one queue per device: the chunk, padded to its fixed length
            q = -(-chunk_size // len(devices))
            idx = np.minimum(np.arange(lo, lo + q * len(devices)), hi - 1)
            counts = np.clip(hi - lo - q * np.arange(len(devices)), 0, q)
            return {k: v[: hi - lo] for k, v in run_call(idx, counts).items()}
        outs = []
        for start in range(lo, hi, call):
            idx = np.minimum(np.arange(start, start + call), hi - 1)  # pad with the range's last trial
            out = run_call(idx, np.full(len(devices), block_size))
            outs.append({k: v[: min(call, hi - start)] for k, v in out.items()})
        return {k: np.concatenate([o[k] for o in outs]) for k in METRICS}

    for i in range(n_chunks):
        if i in parts:
            continue
        lo, hi = bounds(i)
        data = run_range(lo, hi)
        if out_dir is not None:
            store.save_npz(store.chunk_path(out_dir, i), data)
        if on_chunk is not None:
            on_chunk(i, data)
        if progress is not None:
            progress.chunk(i, data)
        parts[i] = data

    metrics = {k: np.concatenate([parts[i][k] for i in range(n_chunks)]) for k in METRICS}
    if out_dir is not None:
        store.save_npz(os.path.join(out_dir, "metrics.npz"), metrics)
    return metrics
