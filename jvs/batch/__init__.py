"""Batches of trials: calibration errors drawn or gridded (:mod:`~jvs.batch.sampling`), the one sweep
runner (:mod:`~jvs.batch.sweep`) with its chunk loop (:mod:`~jvs.batch.chunks`) and executions (in
process, a process per core, hosts: :mod:`~jvs.batch.execution`), the resumable store
(:mod:`~jvs.batch.store`), progress (:mod:`~jvs.batch.progress`), per-trial metrics and per-cell
statistics (:mod:`~jvs.batch.metrics`, :mod:`~jvs.batch.summary`, :mod:`~jvs.batch.stats`)."""
