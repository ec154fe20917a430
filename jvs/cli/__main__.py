"""``python -m jvs.cli ...``: the ``jvs`` command."""

from jvs.cli import entry

if __name__ == "__main__":  # not when a sweep worker process imports it (jvs.batch.execution: spawn)
    entry()
