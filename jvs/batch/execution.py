"""How a sweep's chunks are run: in this process, a process per CPU core, or one process per host.

Every execution takes a :class:`jvs.batch.chunks.Job` and ends in :func:`jvs.batch.chunks.run_chunks`,
with its share of the trials; a trial's result is bitwise the same under each (it does not
depend on its place in the batch, nor on the batch's size once the batch fills a block):

* :class:`InProcess`: the chunk loop here, over this process's devices (a GPU, or the CPU).
* :class:`Workers`: a process per CPU core, each pinned to its core. On the CPU, XLA runs a
  closed-loop step, a chain of about 1600 small operations, on one thread pool, mostly one
  operation after another: on two cores the pool's threads are busy about half of the wall time
  (``experiments/profile_loop.py``). Independent processes held to one core each keep every core
  busy (BENCHMARKS.md, "A map over the cores"). Worker w of P runs trials w, w + P, w + 2P, …, so
  that every share samples the whole batch (a grid's trials come in cell order, and its cells
  differ tenfold in cost). The workers are started once (by ``spawn``: no JAX state is forked)
  under the parent's JAX settings (:data:`SETTINGS`, ``XLA_FLAGS``, jvs's unrolled Threefry) and
  serve every later sweep of the process, so a study of many sweeps (a certificate) traces and
  compiles each program once per worker. With a folder, worker w of P keeps its share in
  ``worker_<w>_of_<P>``, a sweep folder that resumes on its own (a rerun with another count starts
  new shares; the results are the same). Linux and the CPU backend only.
* :class:`Hosts`: process p of P (``jax.distributed``) takes the contiguous block
  ``[p·N/P, (p+1)·N/P)`` onto its local devices and writes it into ``process_<p>`` of a folder
  the processes share; it waits for the other blocks and joins them (:func:`merge`), so every
  process returns the metrics of all the trials. ``JVS_COORDINATOR`` (host:port of process 0),
  ``JVS_NUM_PROCESSES`` and ``JVS_PROCESS_ID``, set on every process, ask for it
  (:meth:`Hosts.from_env`; under SLURM, ``SLURM_PROCID`` is ``JVS_PROCESS_ID``).

A new execution is a class with ``run(job, out_dir, progress, on_chunk) -> metrics`` that calls
:func:`~jvs.batch.chunks.run_chunks` for its shares (``docs/architecture.md``).
"""

from __future__ import annotations

import atexit
import dataclasses
import json
import os
import signal
import sys
import time
import traceback
from collections.abc import Callable
from typing import Protocol

import jax
import numpy as np

from jvs import runtime
from jvs.batch import chunks, store
from jvs.batch.progress import Progress

#: the JAX settings a worker takes from its parent: those that change what is computed, and the
#: persistent compilation cache with its size bound (a worker without the bound writes entries
#: without their access-time files, on which the bounded cache of every other process then fails)
SETTINGS = (
    "jax_enable_x64",
    "jax_default_matmul_precision",
    "jax_numpy_dtype_promotion",
    "jax_default_prng_impl",
    "jax_threefry_partitionable",
    "jax_enable_compilation_cache",
    "jax_compilation_cache_dir",
    "jax_compilation_cache_max_size",
    "jax_persistent_cache_min_compile_time_secs",
    "jax_persistent_cache_min_entry_size_bytes",
)
#: ``prctl`` option: the signal a process gets when its parent ends (linux/prctl.h)
PR_SET_PDEATHSIG = 1
#: seconds a worker has to end after an interrupt before it is terminated
STOP_WAIT_S = 5.0
#: ``"auto"`` starts workers only for a sweep whose every share holds this many blocks: a smaller
#: sweep is mostly compiling, which each worker does anew on its one core (the 864-trial noisy
#: map of configs/sweep_noisy_focal_rtilde.yaml: 19 s in one process, 22 s in two workers, on
#: the 2-core CPU on 2026-12-24)
AUTO_MIN_BLOCKS = 4


class Execution(Protocol):
    """What runs a sweep's job: its shares through :func:`jvs.batch.chunks.run_chunks`."""

    def run(
        self,
        job: chunks.Job,
        out_dir: str | None,
        progress: Progress | None,
        on_chunk: Callable[[int, dict], None] | None,
    ) -> dict[str, np.ndarray]:
        """name → (N,) metrics of every trial of ``job``, in trial order."""
        ...


@dataclasses.dataclass(frozen=True)
class InProcess:
    """The chunk loop in this process, over ``devices`` (None: ``jax.devices()``)."""

    devices: tuple | None = None

    def run(self, job, out_dir, progress, on_chunk):
        return chunks.run_chunks(job, out_dir, self.devices, progress, on_chunk)


# --------------------------------------------------------------------------- a process per core


def cores() -> list[int]:
    """The CPU cores this process may run on (its affinity), in order."""
    return sorted(os.sched_getaffinity(0))


def resolve(workers, n: int | None = None, block_size: int | None = None) -> int:
    """The worker count ``workers`` comes to.

    Args:
      workers: a positive int, or ``"auto"``: one per core on the CPU backend if every share
        would hold :data:`AUTO_MIN_BLOCKS` blocks of ``block_size`` trials, else 1 (1 on any
        other backend).
      n, block_size: the sweep's size and block; given, the count is capped so that every
        share holds at least ``block_size`` trials.

    Raises:
      ValueError: ``workers`` is neither, more workers than cores, or several on a non-CPU backend
        (the message starts with ``workers``).
    """
    if workers == "auto":
        count = len(cores()) if jax.default_backend() == "cpu" and hasattr(os, "sched_setaffinity") else 1
        if n is not None and block_size is not None:
            count = max(1, min(count, n // (AUTO_MIN_BLOCKS * block_size)))
    elif isinstance(workers, (int, np.integer)) and not isinstance(workers, bool) and workers >= 1:
        count = int(workers)
        if count > 1:
            if not hasattr(os, "sched_setaffinity"):
                raise ValueError(f"workers: {count} workers pin one process per core, which needs Linux; use 1")
            if jax.default_backend() != "cpu":
                raise ValueError(
                    f"workers: {count} worker processes share the CPU's cores; JAX's backend here is "
                    f"{jax.default_backend()!r}, which one process drives: use 1"
                )
            if count > len(cores()):
                raise ValueError(f"workers: {count} workers, but this process may run on {len(cores())} cores")
    else:
        raise ValueError(f"workers must be a positive integer or 'auto', got {workers!r}")
    if n is not None and block_size is not None:
        count = max(1, min(count, n // block_size))
    return count


def share(n: int, worker: int, workers: int) -> np.ndarray:
    """The trial indices of worker ``worker`` of ``workers``: ``worker, worker + workers, …``."""
    return np.arange(worker, n, workers)


def share_dir(out_dir: str, worker: int, workers: int) -> str:
    return os.path.join(out_dir, f"worker_{worker}_of_{workers}")


def _settings() -> tuple:
    out = []
    for name in SETTINGS:
        try:
            out.append((name, getattr(jax.config, name)))
        except AttributeError:  # a JAX release without the setting
            pass
    return tuple(out)


class _Relay:
    """A worker's progress: every event sent up its pipe to the parent."""

    def __init__(self, conn):
        self.conn = conn

    def resumed(self, chunks_done: int, n_chunks: int, trials: int) -> None:
        self.conn.send(("resume", chunks_done, n_chunks, trials))

    def chunk(self, i: int, data: dict) -> None:
        self.conn.send(("chunk", i, data))


def _end_with_parent(parent: int) -> None:
    """Have the kernel end this worker when its parent ends (Linux ``PR_SET_PDEATHSIG``), so a
    parent killed outright (SIGTERM, SIGKILL: no exit handler runs) leaves no worker computing on;
    a dead pool is replaced on next use (:func:`_pool`). Elsewhere, or where ``prctl`` is not
    found, workers end at their next message instead."""
    if not sys.platform.startswith("linux"):
        return
    try:
        import ctypes

        ctypes.CDLL(None, use_errno=True).prctl(PR_SET_PDEATHSIG, signal.SIGTERM)
    except (OSError, AttributeError):
        return
    if os.getppid() != parent:  # the parent ended before the signal was asked for
        os._exit(1)


def _serve(conn, settings: tuple, threefry: bool, parent: int | None = None) -> None:
    """A worker process: apply the parent's settings, then run the jobs that come down ``conn``
    (``(job, out_dir)``; None ends it), sending each job's events and metrics back. ``parent``:
    the parent's pid, whose end ends this worker (:func:`_end_with_parent`)."""
    if parent is not None:
        _end_with_parent(parent)
    for name, value in settings:
        jax.config.update(name, value)
    if threefry:
        runtime.unroll_threefry()
    while True:
        try:
            msg = conn.recv()
        except (EOFError, KeyboardInterrupt):
            return
        if msg is None:
            return
        job, out_dir = msg
        try:
            conn.send(("done", chunks.run_chunks(job, out_dir, progress=_Relay(conn))))
        except BaseException as e:  # noqa: BLE001 - every failure goes to the parent, which raises it
            try:
                conn.send(("error", e, traceback.format_exc()))
            except Exception:  # an exception that does not pickle, or a parent gone
                try:
                    conn.send(("error", RuntimeError(str(e)), traceback.format_exc()))
                except Exception:
                    return
            if isinstance(e, KeyboardInterrupt):
                return


class _Pool:
    """``count`` worker processes, each pinned to one core, serving jobs until closed."""

    def __init__(self, count: int, settings: tuple, threefry: bool):
        import multiprocessing

        context = multiprocessing.get_context("spawn")
        cpus, mask = cores(), os.sched_getaffinity(0)
        self.procs, self.conns = [], []
        try:
            for w in range(count):
                here, there = context.Pipe(duplex=True)
                proc = context.Process(target=_serve, args=(there, settings, threefry, os.getpid()), daemon=True)
                os.sched_setaffinity(0, {cpus[w % len(cpus)]})  # inherited by the process started now
                try:
                    proc.start()
                finally:
                    os.sched_setaffinity(0, mask)
                there.close()  # the worker holds it now: the pipe ends when the worker does
                self.procs.append(proc)
                self.conns.append(here)
        except BaseException:
            self.stop()
            raise

    def alive(self) -> bool:
        return all(p.is_alive() for p in self.procs)

    def stop(self, interrupt: bool = True) -> None:
        """End every worker: asked (None down its pipe), else interrupted, else terminated."""
        for proc, conn in zip(self.procs, self.conns):
            try:
                conn.send(None)
            except (OSError, ValueError):
                pass
            if interrupt and proc.is_alive() and proc.pid is not None:
                os.kill(proc.pid, signal.SIGINT)  # a worker inside a job stops at its next chunk
        for proc in self.procs:
            proc.join(timeout=STOP_WAIT_S)
            if proc.is_alive():  # inside a compiled call, which signals do not interrupt
                proc.terminate()
                proc.join()
        for conn in self.conns:
            conn.close()


_POOLS: dict[tuple, _Pool] = {}


def _pool(count: int) -> _Pool:
    """The running pool of ``count`` workers under this process's settings (started on first use)."""
    key = (count, _settings(), runtime.threefry_unrolled())
    pool = _POOLS.get(key)
    if pool is None or not pool.alive():
        for old in [k for k in _POOLS if k[0] == count]:  # other settings: that pool is stale
            _POOLS.pop(old).stop(interrupt=False)
        pool = _POOLS[key] = _Pool(*key)
    return pool


@atexit.register
def close_pools() -> None:
    """End every worker pool of this process (called at exit)."""
    while _POOLS:
        _POOLS.popitem()[1].stop(interrupt=False)


@dataclasses.dataclass(frozen=True)
class Workers:
    """A process per CPU core (``count``: a positive int, or ``"auto"``, :func:`resolve`)."""

    count: int | str = "auto"

    def check(self) -> None:
        """Refuse a count this host cannot run (ValueError naming ``workers``)."""
        resolve(self.count)

    def run(self, job, out_dir, progress, on_chunk):
        import multiprocessing.connection

        n = job.n
        count = resolve(self.count, n, job.block_size)
        if count == 1:
            return chunks.run_chunks(job, out_dir, None, progress, on_chunk)
        pool = _pool(count)
        host = job.on_host()  # host arrays: unpickling a jax.Array would start the worker's backend
        waiting = {}
        for w, conn in enumerate(pool.conns):
            sub = None if out_dir is None else share_dir(out_dir, w, count)
            conn.send((host.share(share(n, w, count)), sub))
            waiting[conn] = w
        results: dict[int, dict] = {}
        seen = 0
        try:
            while waiting:
                for conn in multiprocessing.connection.wait(list(waiting)):
                    w = waiting[conn]
                    try:
                        kind, *rest = conn.recv()
                    except EOFError:  # the worker ended without a result
                        pool.procs[w].join()
                        raise RuntimeError(
                            f"sweep worker {w} of {count} ended with exit code {pool.procs[w].exitcode}"
                        ) from None
                    if kind == "chunk":
                        if on_chunk is not None:
                            on_chunk(seen, rest[1])
                        if progress is not None:
                            progress.chunk(seen, rest[1])
                        seen += 1
                    elif kind == "resume":
                        if progress is not None:
                            progress.resumed(*rest)
                    elif kind == "done":
                        results[w] = rest[0]
                        del waiting[conn]
                    else:
                        error, trace = rest
                        raise error from RuntimeError(f"in sweep worker {w} of {count}:\n{trace}")
        except BaseException:  # an error or an interrupt: the pool's other jobs stop with it
            for key in [k for k, p in _POOLS.items() if p is pool]:
                del _POOLS[key]
            pool.stop()
            raise
        out = {}
        for name in results[0]:
            merged = np.empty((n, *results[0][name].shape[1:]), results[0][name].dtype)
            for w in range(count):
                merged[share(n, w, count)] = results[w][name]
            out[name] = merged
        return out


# --------------------------------------------------------------------------- one process per host


def requested_processes() -> int:
    """The process count ``JVS_NUM_PROCESSES`` asks for (1 when unset), read before
    :meth:`Hosts.from_env` connects to anything."""
    try:
        return int(os.environ.get("JVS_NUM_PROCESSES", "1")) if os.environ.get("JVS_COORDINATOR") else 1
    except ValueError:
        return 1  # from_env names the bad value


def initialize_from_env() -> tuple[int, int]:
    """Initialise ``jax.distributed`` if the ``JVS_*`` variables say so.

    Returns:
      ``(process_index, process_count)``; ``(0, 1)`` when not distributed.

    Raises:
      ValueError: a variable is set but malformed.
    """
    coord = os.environ.get("JVS_COORDINATOR")
    if coord is None:
        return jax.process_index(), jax.process_count()
    try:
        n = int(os.environ["JVS_NUM_PROCESSES"])
        pid = int(os.environ["JVS_PROCESS_ID"])
    except (KeyError, ValueError):
        raise ValueError(
            "JVS_COORDINATOR is set, so JVS_NUM_PROCESSES and JVS_PROCESS_ID must be integers; got "
            f"{os.environ.get('JVS_NUM_PROCESSES')!r}, {os.environ.get('JVS_PROCESS_ID')!r}"
        ) from None
    if not (n >= 1 and 0 <= pid < n):
        raise ValueError(f"JVS_PROCESS_ID must be in [0, JVS_NUM_PROCESSES), got {pid} of {n}")
    jax.distributed.initialize(coordinator_address=coord, num_processes=n, process_id=pid)
    return jax.process_index(), jax.process_count()


def block(n: int, process_index: int, process_count: int) -> tuple[int, int]:
    """``[start, stop)`` of the trials of one process: contiguous blocks, sizes differing by ≤ 1."""
    if not (process_count >= 1 and 0 <= process_index < process_count):
        raise ValueError(f"process_index must be in [0, {process_count}), got {process_index}")
    return n * process_index // process_count, n * (process_index + 1) // process_count


def block_dir(out_dir: str, process_index: int) -> str:
    return os.path.join(out_dir, f"process_{process_index:04d}")


@dataclasses.dataclass(frozen=True)
class Hosts:
    """Process ``index`` of ``count`` (``jax.distributed``): its block, then every block joined.

    Attributes:
      index, count: this process and the process count.
      timeout_s: how long to wait for the other blocks.
      poll_s: how often to look for them.
    """

    index: int
    count: int
    timeout_s: float = 7 * 24 * 3600.0
    poll_s: float = 1.0

    @classmethod
    def from_env(cls) -> Hosts:
        """This process of the ``JVS_*`` variables (:func:`initialize_from_env`)."""
        return cls(*initialize_from_env())

    def run_block(self, job, out_dir, progress=None, on_chunk=None) -> dict:
        """This process's block only, written under ``out_dir/process_<p>`` (its metrics)."""
        start, stop = block(job.n, self.index, self.count)
        sub = block_dir(out_dir, self.index)
        os.makedirs(sub, exist_ok=True)
        metrics = chunks.run_chunks(
            job.share(np.arange(start, stop)), sub, tuple(jax.local_devices()), progress, on_chunk
        )
        # written last: marks the block complete
        info = dict(n=job.n, start=start, stop=stop, process_count=self.count)
        store.save_json(os.path.join(sub, "share.json"), info)
        return metrics

    def run(self, job, out_dir, progress, on_chunk):
        if out_dir is None:
            raise ValueError("out_dir: a sweep over several processes needs a folder they all share")
        self.run_block(job, out_dir, progress, on_chunk)
        if progress is not None and progress.say is not None:
            progress.say(f"process {self.index} of {self.count}: block done; waiting for the other blocks")
        wait_for_blocks(out_dir, self.count, self.timeout_s, self.poll_s)
        return merge(out_dir, self.count)


def wait_for_blocks(out_dir: str, process_count: int, timeout_s: float = 7 * 24 * 3600.0, poll_s: float = 1.0) -> None:
    """Wait until the blocks of all ``process_count`` processes under ``out_dir`` are complete.

    Raises:
      TimeoutError: after ``timeout_s`` seconds, naming the blocks still missing.
    """
    deadline = time.monotonic() + timeout_s
    while True:
        missing = [
            p for p in range(process_count) if not os.path.exists(os.path.join(block_dir(out_dir, p), "share.json"))
        ]
        if not missing:
            return
        if time.monotonic() > deadline:
            raise TimeoutError(f"blocks of processes {missing} not complete in {out_dir!r} after {timeout_s:g} s")
        time.sleep(poll_s)


def merge(out_dir: str, process_count: int | None = None) -> dict:
    """Join the blocks of every process, in trial order.

    Args:
      out_dir: the folder of the ``process_<p>`` blocks.
      process_count: the blocks to join, ``process_0000`` … ``process_<P−1>``; None: every
        ``process_*`` folder there.

    Raises:
      ValueError: a block is missing or incomplete, or the blocks do not tile the batch.
    """
    if process_count is None:
        subs = sorted(d for d in os.listdir(out_dir) if d.startswith("process_"))
    else:
        subs = [os.path.basename(block_dir(out_dir, p)) for p in range(process_count)]
    if not subs:
        raise ValueError(f"no process_* folders in {out_dir!r}")
    shares, parts = [], []
    for d in subs:
        path = os.path.join(out_dir, d, "share.json")
        if not os.path.exists(path):  # (a missing folder too)
            raise ValueError(f"{d}: block not complete (no share.json); rerun that process to resume it")
        with open(path) as f:
            shares.append(json.load(f))
        parts.append(dict(np.load(os.path.join(out_dir, d, "metrics.npz"))))
    if len({s["n"] for s in shares}) != 1:
        raise ValueError(f"blocks come from sweeps of different sizes: {sorted({s['n'] for s in shares})}")
    count = {s["process_count"] for s in shares}
    if len(count) != 1 or len(shares) != count.pop():
        raise ValueError(
            f"expected one block per process, got {len(shares)} blocks of {sorted(s['process_count'] for s in shares)}"
        )
    order = np.argsort([s["start"] for s in shares])
    ends = [(shares[i]["start"], shares[i]["stop"]) for i in order]
    if ends[0][0] != 0 or ends[-1][1] != shares[0]["n"] or any(a[1] != b[0] for a, b in zip(ends, ends[1:])):
        raise ValueError(f"blocks {ends} do not tile [0, {shares[0]['n']})")
    return {k: np.concatenate([parts[i][k] for i in order]) for k in parts[0]}


def from_settings(workers="auto", process: tuple[int, int] = (0, 1)) -> Execution:
    """The execution a config's ``sweep.workers`` and the process layout ask for: :class:`Hosts`
    when ``process`` names several processes (then ``workers`` must be 1 or ``"auto"``), else
    :class:`Workers` (one process when the count comes to 1).

    Raises:
      ValueError: the message starts with ``workers``.
    """
    index, count = process
    if count > 1:
        if workers not in (1, "auto"):
            raise ValueError(
                f"workers: {workers} workers per process, but this sweep runs over {count} processes "
                "(JVS_NUM_PROCESSES): one process per core is set by the scheduler then; use 1"
            )
        return Hosts(index, count)
    resolve(workers)
    return Workers(workers)
