"""``python -m jvs.cli ...``: the ``jvs`` command."""

import sys

from jvs.cli import main

sys.exit(main())
