"""The ``jvs`` command: ``jvs run``, ``jvs sweep``, ``jvs compare``, ``jvs reproduce``,
``jvs worst-case``, ``jvs sensitivity``, ``jvs design``, ``jvs plot``, ``jvs config``, ``jvs certify``.

Each subcommand is a module of this package (``HELP``, ``add_arguments``, ``run``) and a
:class:`Command` in :data:`COMMANDS`: it loads the config, calls its study (:mod:`jvs.app.studies`,
:func:`jvs.app.studies.certify.certify`), writes the report (:func:`jvs.app.report.write`) and prints the
headline. Every command writes a run folder (default ``runs/<command>``,
:func:`jvs.app.config.default_dir`)::

    RUN_DIR/config.yaml    the resolved config (every default spelled out), written first
    RUN_DIR/summary.json   headline numbers
    RUN_DIR/*.npz          per-trial (and, for ``run``, per-step) arrays
    RUN_DIR/*.csv          per-trial results, one row a trial (sweep, compare, reproduce)
    RUN_DIR/*.png          figures
    RUN_DIR/report.md      a short human-readable report; every command it names runs as printed

User errors (bad config, bad override, missing file, a sweep too large for memory) print one
line naming the key and value and exit with status 2, without a traceback. An interrupted
``jvs sweep`` or ``jvs compare`` resumes when the same command runs again.
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
from collections.abc import Callable
from typing import Any

from jvs import runtime
from jvs.app import config as cfgmod
from jvs.cli import certify, common, compare, design, plot, reproduce, rerun, run, sensitivity, sweep, worst_case
from jvs.cli import config as config_cmd


@dataclasses.dataclass(frozen=True)
class Command:
    """A subcommand: its module's ``HELP``, ``add_arguments(parser)``, ``run(args) -> status`` and,
    for a command that writes a run folder, ``execute(config, force) -> status`` (what
    ``jvs rerun`` calls with the folder's recorded config)."""

    name: str
    help: str
    add_arguments: Callable[[argparse.ArgumentParser], None]
    run: Callable[[argparse.Namespace], int]
    module: Any = None


class _HelpFormatter(argparse.ArgumentDefaultsHelpFormatter):
    """argparse's defaults in the help, except where they mislead: an option that is a shorthand
    for a config key (default None: the config's value, which its help states) and on/off
    switches (``--no-paper-settings (default: True)`` reads inverted)."""

    def _get_help_string(self, action):
        if action.default is None or isinstance(action.default, bool) or action.nargs == 0:
            return action.help
        return super()._get_help_string(action)


_MODULES = {
    "run": run,
    "sweep": sweep,
    "compare": compare,
    "reproduce": reproduce,
    "worst-case": worst_case,
    "sensitivity": sensitivity,
    "design": design,
    "plot": plot,
    "config": config_cmd,
    "certify": certify,
    "rerun": rerun,
}
#: name -> the subcommand; a new one (a benchmark) plugs in by adding an entry
COMMANDS = {name: Command(name, m.HELP, m.add_arguments, m.run, m) for name, m in _MODULES.items()}


def main(argv=None) -> int:
    """Parse ``argv`` (None: ``sys.argv``), run the subcommand; returns the exit status.

    The process's first JAX computation comes after :func:`jvs.runtime.init` (XLA's own CPU code
    for the loop's small dots and reductions, JAX's persistent compilation cache; the command's
    config may move the cache and turn float64 on before its first compile).

    Exit status: 0 done, 1 failed (a rerun whose files differ), 2 bad input (one line naming the
    key), 130 interrupted (Ctrl-C at any moment, compiling included). A run folder that an error
    or an interrupt leaves holding nothing but ``config.yaml`` is removed."""
    runtime.init()
    import matplotlib

    matplotlib.use("Agg")  # the command draws to files; a library importer keeps its own backend
    parser = argparse.ArgumentParser(prog="jvs", description="Robust vision-based pose control, batched in JAX.")
    parser.add_argument("--version", action="version", version=f"jvs {_version()}")
    sub = parser.add_subparsers(dest="command", required=True)
    for c in COMMANDS.values():
        c.add_arguments(sub.add_parser(c.name, help=c.help, description=c.help, formatter_class=_HelpFormatter))
    args, extra = parser.parse_known_args(argv)
    # Dotted overrides may also follow the options (`jvs sweep c.yaml --out X stop.max_steps=5`).
    if extra and hasattr(args, "overrides") and all("=" in e and not e.startswith("-") for e in extra):
        args.overrides = list(args.overrides) + extra
    elif extra:
        parser.error(f"unrecognized arguments: {' '.join(extra)}")
    try:
        return COMMANDS[args.command].run(args)
    except cfgmod.ConfigError as e:
        common.remove_unfinished_folder()
        print(f"jvs {args.command}: error: {e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        common.remove_unfinished_folder()
        hint = "; rerun the same command to resume" if args.command in ("sweep", "compare") else ""
        print(f"jvs {args.command}: interrupted{hint}", file=sys.stderr)
        return 130


def entry() -> None:
    """The ``jvs`` executable (and ``python -m jvs.cli``): :func:`main`, then the process ends with
    its status.

    After an interrupt it ends at once: the interrupt may land while XLA compiles on its own
    threads, and tearing the interpreter down under them can crash it (SIGSEGV). Otherwise it ends
    as the interpreter would, less its teardown: the other threads are waited for, the exit
    handlers run (JAX's among them, pools and temporary files closed), the output is flushed, and
    the process exits without freeing every module, traced program and array one by one (about a
    second after a sweep). Under a profiler or a tracer (``python -m cProfile``, coverage) it
    exits as usual, so that they report."""
    import os

    status = main()
    if status == 130:
        sys.stdout.flush()
        sys.stderr.flush()
        os._exit(status)
    if sys.getprofile() is not None or sys.gettrace() is not None:
        sys.exit(status)
    _end(status)


def _end(status: int) -> None:
    """End the process with ``status`` after what the interpreter does first when it exits (join
    the threads that are not daemons, run the :mod:`atexit` handlers, flush stdout and stderr),
    without its teardown."""
    import atexit
    import os
    import threading

    for thread in threading.enumerate():
        if thread is not threading.current_thread() and not thread.daemon:
            thread.join()
    atexit._run_exitfuncs()
    for stream in (sys.stdout, sys.stderr):
        try:
            stream.flush()
        except (OSError, ValueError):  # a closed pipe or stream: nothing more to say there
            pass
    os._exit(status)


def _version() -> str:
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version("jvs")
    except PackageNotFoundError:
        return "unknown"


__all__ = ["COMMANDS", "Command", "common", "entry", "main"]
