"""The XLA CPU setting that jvs's programs (the ``jvs`` command, ``experiments/``, the tests) run with.

XLA's CPU backend hands batched dots and reductions to the YNNPACK library by default. The
closed loop is thousands of them on tiny matrices (a 3 × 3 projection of 216 points per trial,
the 24 × 9 QR's reflectors, the 9 × 9 squarings), and there YNNPACK is slower than XLA's own
generated code: the kinematic loop at batch 1024 runs 1.8–2.2× faster without it (2-core CPU,
BENCHMARKS.md, "XLA's CPU kernels"). :func:`use_xla_cpu_kernels` turns the YNNPACK fusions off
through ``XLA_FLAGS``, which XLA reads once, when JAX starts its CPU backend; it must run before
the first JAX computation of the process. Importing jvs does not call it: a library changes no
process-wide setting; the command-line entry point, ``experiments/common.py`` and the timing
scripts of ``experiments/``, and ``tests/conftest.py`` do. Results can differ from those with YNNPACK in the last bits (other
summation orders), which a closed loop amplifies; the float64 pinned outcomes of
``tests/test_pinned.py`` are the same either way.

To keep YNNPACK, name the flag in ``XLA_FLAGS`` yourself (any value) or set
``JVS_XLA_CPU_KERNELS=0``.
"""

from __future__ import annotations

import os
from collections.abc import MutableMapping

#: the XLA flag, and its value that enables no YNNPACK fusion type
FLAG = "--xla_cpu_experimental_ynn_fusion_type="
#: jaxlib (major, minor) versions whose XLA knows the flag (XLA aborts on an unknown flag)
KNOWN = ((0, 10), (0, 11))


def use_xla_cpu_kernels(environ: MutableMapping[str, str] = os.environ) -> bool:
    """Add :data:`FLAG` to ``XLA_FLAGS`` unless the caller decided otherwise.

    Nothing is changed when ``XLA_FLAGS`` already names the flag, when
    ``JVS_XLA_CPU_KERNELS=0``, or when the installed jaxlib is not one of :data:`KNOWN`.

    Args:
      environ: the environment to change (the process's by default).

    Returns:
      Whether the flag was added.
    """
    flags = environ.get("XLA_FLAGS", "")
    if environ.get("JVS_XLA_CPU_KERNELS", "1") == "0" or FLAG.rstrip("=") in flags:
        return False
    try:
        from jaxlib import version  # reads no device, starts no backend
    except ImportError:
        return False
    if tuple(int(p) for p in version.__version__.split(".")[:2]) not in KNOWN:
        return False
    environ["XLA_FLAGS"] = f"{flags} {FLAG}".strip()
    return True
