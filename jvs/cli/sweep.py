"""``jvs sweep CONFIG``: a Monte Carlo sweep over calibration errors; an interrupted one resumes."""

from __future__ import annotations

import sys

from jvs import report
from jvs.cli import common
from jvs.studies import sweep as study

HELP = "Monte Carlo sweep over calibration errors"
add_arguments = common.config_args


def run(args) -> int:
    cfg = common.load(args, "sweep")
    setup = study.sweep_setup(cfg)  # before the folder is made: a refused sweep leaves nothing
    out = report.prepare(cfg, "sweep", args.force)
    rep = study.sweep_study(cfg, out, common.progress("sweep"), setup=setup, bar=sys.stderr.isatty())
    return common.finish(rep, out, report.to_json(rep.summary))
