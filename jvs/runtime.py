"""The process's JAX set-up, chosen once by the caller: :func:`init`.

jvs's modules change no process-wide setting on import or inside a study. What a process runs
with — XLA's CPU kernels, float64 (``jax_enable_x64``), JAX's persistent compilation cache — is
set here, by the ``jvs`` command once per process (``jvs.cli.main``) and by a library user who
wants the same (``jvs.runtime.init()`` before the first JAX computation). :func:`provenance`
says what a process ran with; every run folder's ``config.yaml`` records it under ``ran_with``.

**The compilation cache.** Compiling dominates short runs (a closed loop compiles in seconds to
a minute), so :func:`init` turns JAX's persistent cache on by default: a folder under the
user's cache directory (``$XDG_CACHE_HOME/jvs/jax``, else ``~/.cache/jvs/jax``), bounded in size
(:data:`CACHE_MAX_BYTES`; JAX evicts the least recently used entries beyond it). A second run
of a command into a fresh folder then loads its programs instead of compiling them (tracing is
not cached). ``JVS_CACHE_DIR=PATH`` moves it, ``JVS_CACHE_DIR=off`` turns it off, and the
config key ``output.compile_cache`` (``default``, ``off`` or a folder) does the same for one
run. Results do not depend on the cache: a cached program is the compiled program.

**XLA's CPU kernels.** XLA's CPU backend hands batched dots and reductions to the YNNPACK library by default. The
closed loop is thousands of them on tiny matrices (a 3 × 3 projection of 216 points per trial,
the 24 × 9 QR's reflectors, the 9 × 9 squarings), and there YNNPACK is slower than XLA's own
generated code: the kinematic loop at batch 1024 runs 1.8–2.2× faster without it (2-core CPU,
BENCHMARKS.md, "XLA's CPU kernels"). :func:`use_xla_cpu_kernels` turns the YNNPACK fusions off
through ``XLA_FLAGS``, which XLA reads once, when JAX starts its CPU backend; it must run before
the first JAX computation of the process (:func:`init` calls it). Results can differ from those with YNNPACK in the last bits (other
summation orders), which a closed loop amplifies; the float64 pinned outcomes of
``tests/test_pinned.py`` are the same either way.

The same call compiles JAX's Threefry random-bit generator unrolled on the CPU
(:func:`unroll_threefry`). JAX lowers it there as a loop of five iterations of four rounds, to
compile faster, and every iteration copies the counters of the whole batch. Measured while
the hand-over recipe's goal image was drawn as 64 noisy frames (1584 normal draws each),
unrolled, a queue's per-trial preparation of 16 trials was 1.4× faster and its goal image
1.6–1.9×, and the closed loop's step ran as fast as before (BENCHMARKS.md, "Threefry unrolled,
and the projection as multiply-adds"). The bits are the same: the rounds are exact integer
arithmetic, only their schedule changes.

To keep YNNPACK, name the flag in ``XLA_FLAGS`` yourself (any value); ``JVS_XLA_CPU_KERNELS=0``
keeps both JAX's and XLA's defaults.
"""

from __future__ import annotations

import importlib
import os
from collections.abc import MutableMapping

#: the XLA flag, and its value that enables no YNNPACK fusion type
FLAG = "--xla_cpu_experimental_ynn_fusion_type="
#: jaxlib (major, minor) versions whose XLA knows the flag (XLA aborts on an unknown flag)
KNOWN = ((0, 10), (0, 11))
#: what this process has set (read by :func:`threefry_unrolled`)
_STATE: dict = {"threefry_unrolled": False, "compile_cache": None}

#: the persistent compilation cache's bound (JAX evicts the least recently used entries beyond it)
CACHE_MAX_BYTES = 4 * 2**30
#: programs compiled faster than this (s) are not cached: 0, every one (a command's set-up and
#: sampling are about 150 small programs that compile in under 0.2 s each; cached, a warm
#: ``jvs sweep`` of the noisy map spent 3.0 s on them instead of 5.8 s, 2-core CPU)
CACHE_MIN_COMPILE_S = 0.0


def default_cache_dir(environ: MutableMapping[str, str] = os.environ) -> str | None:
    """The compilation cache's folder: ``JVS_CACHE_DIR`` (``off``: None), else ``jvs/jax`` under
    ``XDG_CACHE_HOME`` or ``~/.cache``."""
    given = environ.get("JVS_CACHE_DIR")
    if given is not None:
        return None if given.strip().lower() in ("off", "") else os.path.abspath(os.path.expanduser(given))
    base = environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return os.path.join(base, "jvs", "jax")


def repair_cache(folder: str) -> int:
    """Remove the compiled entries of ``folder`` that lack their access-time file; returns how many.

    JAX keeps an entry as two files, ``KEY-cache`` and ``KEY-atime``, written one after the
    other; a process that ends between the two (an interrupt, a terminated worker) leaves the
    first alone. With a size bound set, JAX 0.10's eviction reads every entry's access time
    before each write and fails on such an orphan, so from then on no new program is stored (a
    warning per program). Removing the orphan costs one recompile of that program.
    """
    removed = 0
    try:
        names = set(os.listdir(folder))
    except OSError:
        return 0
    for name in names:
        if name.endswith("-cache") and name[: -len("-cache")] + "-atime" not in names:
            try:
                os.remove(os.path.join(folder, name))
                removed += 1
            except OSError:  # another process removed or completed it meanwhile
                pass
    return removed


def init(
    *,
    x64: bool | None = None,
    compile_cache: str | None = "default",
    cpu_kernels: bool = True,
    environ: MutableMapping[str, str] = os.environ,
) -> dict:
    """Set up JAX for jvs in this process; safe to call again (later calls change only what they name).

    Args:
      x64: turn ``jax_enable_x64`` on (True) or off (False); None leaves it as it is. A study that
        needs float64 says so in its error; the ``jvs`` command sets it from the config.
      compile_cache: ``"default"`` (:func:`default_cache_dir`), ``"off"``/None, or a folder. JAX
        reads it at its first compile: a change after that applies to no program of this process.
      cpu_kernels: :func:`use_xla_cpu_kernels` (effective before JAX starts its CPU backend only).
      environ: the environment read and, for ``XLA_FLAGS``, written (the process's by default).

    Returns:
      :func:`provenance`'s settings part: ``x64`` and ``compile_cache`` (the folder or None).
    """
    import jax

    if cpu_kernels:
        use_xla_cpu_kernels(environ)
    if x64 is not None:
        jax.config.update("jax_enable_x64", bool(x64))
    if compile_cache is not None and compile_cache != "default" and not isinstance(compile_cache, str):
        raise TypeError(f"compile_cache: expected 'default', 'off', None or a folder, got {compile_cache!r}")
    folder = default_cache_dir(environ) if compile_cache == "default" else compile_cache
    if folder in (None, "off"):
        folder = None
    if folder != _STATE["compile_cache"]:
        if folder is not None:
            folder = os.path.abspath(os.path.expanduser(folder))
            os.makedirs(folder, exist_ok=True)
            repair_cache(folder)
            jax.config.update("jax_compilation_cache_dir", folder)
            jax.config.update("jax_compilation_cache_max_size", CACHE_MAX_BYTES)
            jax.config.update("jax_persistent_cache_min_compile_time_secs", CACHE_MIN_COMPILE_S)
        jax.config.update("jax_enable_compilation_cache", folder is not None)
        _STATE["compile_cache"] = folder
    return {"x64": bool(jax.config.jax_enable_x64), "compile_cache": folder}


def provenance() -> dict:
    """What this process runs with: the versions of jvs, Python, JAX, jaxlib, NumPy and MuJoCo, the
    default device, ``x64`` and whether XLA's CPU kernels are in use (a run folder's ``ran_with``)."""
    import platform
    from importlib import metadata

    import jax

    def version(dist: str) -> str | None:
        try:
            return metadata.version(dist)
        except metadata.PackageNotFoundError:
            return None

    device = jax.devices()[0]
    return {
        "versions": {name: version(name) for name in ("jvs", "jax", "jaxlib", "numpy", "mujoco", "mujoco-mjx", "optax")}
        | {"python": platform.python_version()},
        "device": f"{device.platform}: {getattr(device, 'device_kind', '') or device.platform}",
        "x64": bool(jax.config.jax_enable_x64),
        "xla_cpu_kernels": FLAG.rstrip("=") in os.environ.get("XLA_FLAGS", ""),
    }


def use_xla_cpu_kernels(environ: MutableMapping[str, str] = os.environ) -> bool:
    """Add :data:`FLAG` to ``XLA_FLAGS`` unless the caller decided otherwise.

    Nothing is changed when ``XLA_FLAGS`` already names the flag, when
    ``JVS_XLA_CPU_KERNELS=0``, or when the installed jaxlib is not one of :data:`KNOWN`.
    Unless ``JVS_XLA_CPU_KERNELS=0``, it also calls :func:`unroll_threefry`.

    Args:
      environ: the environment to change (the process's by default).

    Returns:
      Whether the flag was added.
    """
    if environ.get("JVS_XLA_CPU_KERNELS", "1") == "0":
        return False
    unroll_threefry()
    flags = environ.get("XLA_FLAGS", "")
    if FLAG.rstrip("=") in flags:
        return False
    try:
        from jaxlib import version  # reads no device, starts no backend
    except ImportError:
        return False
    if tuple(int(p) for p in version.__version__.split(".")[:2]) not in KNOWN:
        return False
    environ["XLA_FLAGS"] = f"{flags} {FLAG}".strip()
    return True


def unroll_threefry() -> bool:
    """Lower JAX's ``threefry2x32`` primitive on the CPU unrolled, as JAX lowers it on a GPU.

    It applies to programs lowered afterwards (it starts no backend and may run at any time),
    and the generated bits are unchanged. It uses JAX internals: the primitive's module
    (``jax._src.random.threefry2x32``, or ``jax._src.prng`` in older releases) and its unrolled
    rule there, and ``jax._src.interpreters.mlir.register_lowering``; a release without them is
    left as it is.

    Returns:
      Whether the unrolled lowering is now registered for the CPU.
    """
    try:
        from jax._src.interpreters import mlir
    except ImportError:
        return False
    for name in ("jax._src.random.threefry2x32", "jax._src.prng"):
        try:
            module = importlib.import_module(name)
        except ImportError:
            continue
        primitive = getattr(module, "threefry2x32_p", None)
        unrolled = getattr(module, "_threefry2x32_lowering_rule", None)
        if primitive is not None and unrolled is not None:
            mlir.register_lowering(primitive, unrolled, platform="cpu")
            _STATE["threefry_unrolled"] = True
            return True
    return False


def threefry_unrolled() -> bool:
    """Whether :func:`unroll_threefry` registered its lowering in this process."""
    return _STATE["threefry_unrolled"]
