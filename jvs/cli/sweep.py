"""``jvs sweep CONFIG``: a Monte Carlo sweep over calibration errors; an interrupted one resumes.

With ``JVS_COORDINATOR``, ``JVS_NUM_PROCESSES`` and ``JVS_PROCESS_ID`` set, the same command on
each of several processes (hosts) shares the sweep (:class:`jvs.batch.execution.Hosts`); process 0 writes
the report."""

from __future__ import annotations

import os
import sys
import time

from jvs.app import config as cfgmod
from jvs.app import report
from jvs.app.studies import sweep as study
from jvs.batch import execution
from jvs.cli import common

HELP = "Monte Carlo sweep over calibration errors"
add_arguments = common.config_args


def run(args) -> int:
    if args.force and execution.requested_processes() > 1:
        raise cfgmod.ConfigError("--force: several processes share one run folder; empty it first instead")
    process = execution.initialize_from_env()  # before any JAX work; (0, 1) on one process
    return execute(common.load(args, "sweep"), args.force, process)


def execute(cfg, force: bool = False, process: tuple[int, int] | None = None) -> int:
    """Run the sweep of ``cfg`` into its folder (resuming its chunks), print the summary; the exit
    status. ``process``: ``(index, count)`` of ``jax.distributed`` (None: initialised from the
    environment here)."""
    from jvs import runtime

    if process is None:
        process = execution.initialize_from_env()
    setup = study.sweep_setup(cfg)  # before the folder is made: a refused sweep leaves nothing
    if process[0] == 0:
        out = common.start(cfg, "sweep", force)
    else:
        runtime.init(compile_cache=cfg.output.compile_cache, cpu_kernels=False)
        out = _folder_of_process_0(cfg)
    rep = study.sweep_study(cfg, out, common.progress("sweep"), setup=setup, bar=sys.stderr.isatty(), process=process)
    if process[0] != 0:
        return 0  # process 0 writes the report
    return common.finish(rep, out, report.to_json(rep.summary))


def _folder_of_process_0(cfg, timeout_s: float = 600.0) -> str:
    """The run folder, once process 0 has checked it and written this sweep's identity there
    (a process p > 0 writes nothing before; a folder of another run stays untouched)."""
    mine = report.resolved(cfg, "sweep")
    deadline = time.monotonic() + timeout_s
    while (old := report.identity_of(cfg.output.dir)) is None or not report.same_run(old, mine):
        if time.monotonic() > deadline:
            raise cfgmod.ConfigError(
                f"output.dir: process 0 wrote no identity of this sweep to {os.path.join(cfg.output.dir, 'config.yaml')!r} "
                f"in {timeout_s:g} s"
            )
        time.sleep(1.0)
    return cfg.output.dir
