"""Traced programs kept on disk: :func:`cached` exports a jitted function once (``jax.export``) and
later processes call the stored program without tracing the Python function again.

JAX's persistent compilation cache (:mod:`jvs.runtime`) skips XLA's compiling in a second run, but
not the tracing of the Python program that comes before it (seconds for a closed loop, more than
its compiling once that is cached). :func:`cached` keeps the traced program as well: on a miss it
exports ``fun`` for the example arguments' shapes, dtypes and shardings, serializes it into the
compilation cache's folder (``exported/`` under it) and calls the stored program; on a hit it
deserializes the file and calls it (``Exported.call``), so ``fun``'s Python code does not run.
A miss and a hit run the same stored program, whose outputs are bitwise those of ``fun``: the
exported StableHLO is the program ``fun`` lowers to, compiled by the same XLA.

The file's name is the SHA-256 of everything that can change the program (:func:`file_key`): the
caller's ``key`` (the static configuration the function closes over, e.g. the ``repr`` of a
frozen config dataclass), the function's name, the arguments' pytree structure (every node's
type and static data, NumPy arrays among it by their bytes' hash: :func:`tree_text`) and avals
(shape, dtype, weak type, sharding), the JAX, jaxlib and Python versions, the backend (platform, device
kind and count, process count), the JAX settings that change tracing (``jax_enable_x64``, the
default matmul precision, promotion rules, the PRNG) and whether :func:`jvs.runtime.unroll_threefry`
is in force, and a hash of every file of the jvs package (:func:`source_hash`), so an edited jvs
never reads a stale program.

Arguments are pytrees of arrays (pytree dataclasses included): the exported program works on
the flat leaves (``jax.tree.flatten``), and the outputs' tree is stored beside it. A function
that is ``jit(shard_map(...))`` over a 1-D mesh exports with its arguments' ``NamedSharding``; a
hit needs arguments sharded the same way (they are part of the key).

Where the folder comes from: ``folder="default"`` is JAX's compilation cache folder as
:func:`jvs.runtime.init` set it (``jax_compilation_cache_dir`` while ``jax_enable_compilation_cache``
is on); ``JVS_CACHE_DIR=off``, ``output.compile_cache: off`` or a process that set no cache turn
this off too, and :func:`cached` then returns ``fun`` itself. Exporting or reading failures (a
primitive ``jax.export`` refuses, a corrupt file, a missing ``flatbuffers`` package, which JAX's
serialization needs) warn once and return ``fun``; they never raise. Files are written atomically
(a temporary file, then ``os.replace``) and the folder is kept under :data:`MAX_BYTES` by removing
the least recently used files.
"""

from __future__ import annotations

import hashlib
import importlib.util
import json
import os
import pickle
import platform
import re
import tempfile
import threading
import warnings
from collections.abc import Callable, Hashable
from typing import Any

import jax
import numpy as np

#: the file format; part of every key, so a change of format reads no old file
FORMAT = 1
#: the first bytes of every file
MAGIC = b"JVSEXPORTED\x01"
#: the folder's bound in bytes (the least recently used files beyond it are removed)
MAX_BYTES = 1 << 30
#: the JAX settings, beside the versions and the backend, that change what a function traces to
CONFIG_KEYS = (
    "jax_enable_x64",
    "jax_default_matmul_precision",
    "jax_numpy_rank_promotion",
    "jax_numpy_dtype_promotion",
    "jax_default_prng_impl",
    "jax_threefry_partitionable",
    "jax_enable_custom_prng",
    "jax_use_shardy_partitioner",
)

_LOCK = threading.Lock()
_MEMO: dict[str, Cached | None] = {}
_WARNED: set[str] = set()
_SOURCE: dict[str, str] = {}


class Cached:
    """A stored program, called like the function it was exported from.

    Attributes:
      status: ``"miss"`` (exported and written by this call of :func:`cached`) or ``"hit"`` (read).
      path: the file.
      exported: the :class:`jax.export.Exported` program (on the flat leaves of the arguments).
    """

    def __init__(self, exported: jax.export.Exported, out_tree, status: str, path: str):
        self.exported, self.out_tree, self.status, self.path = exported, out_tree, status, path

        def call(*args):
            return jax.tree.unflatten(out_tree, exported.call(*jax.tree.leaves(args)))

        self._jitted = jax.jit(call)

    def __call__(self, *args):
        """The function's outputs for ``args`` (the example arguments' structure, avals and shardings)."""
        return self._jitted(*args)

    def lower(self, *args):
        """``jax.jit(...).lower`` of the stored program (``.compile()`` then takes ``args``' pytrees)."""
        return self._jitted.lower(*args)

    def cache_size(self) -> int:
        """Executables of the stored program compiled in this process (one per argument shape)."""
        return self._jitted._cache_size()

    def trace(self, *args):
        """``jax.jit(...).trace`` of the stored program: one call of it, not ``fun``'s code."""
        return self._jitted.trace(*args)

    def __repr__(self) -> str:
        return f"Cached({self.status}, {self.path!r})"


def cache_folder(folder: str | None = "default") -> str | None:
    """The folder of the stored programs: ``exported/`` under JAX's compilation cache folder for
    ``"default"`` (None while that cache is off or unset), None for ``"off"``/None, else ``folder``."""
    if folder is None or (isinstance(folder, str) and folder.strip().lower() in ("off", "")):
        return None
    if folder != "default":
        return os.path.abspath(os.path.expanduser(folder))
    if not jax.config.jax_enable_compilation_cache or not jax.config.jax_compilation_cache_dir:
        return None
    return os.path.join(os.path.abspath(os.path.expanduser(jax.config.jax_compilation_cache_dir)), "exported")


def source_hash() -> str:
    """SHA-256 (hex) of the jvs package's files (paths and bytes; caches and bytecode left out),
    computed once per process."""
    if "jvs" not in _SOURCE:
        root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
        h = hashlib.sha256()
        for base, dirs, files in os.walk(root):
            dirs[:] = sorted(d for d in dirs if d != "__pycache__" and not d.startswith("."))
            for name in sorted(files):
                if name.endswith((".pyc", ".pyo")) or name.startswith("."):
                    continue
                path = os.path.join(base, name)
                h.update(os.path.relpath(path, root).encode() + b"\0")
                with open(path, "rb") as fh:
                    h.update(hashlib.sha256(fh.read()).digest())
        _SOURCE["jvs"] = h.hexdigest()
    return _SOURCE["jvs"]


def _spec(x) -> jax.ShapeDtypeStruct:
    """The shape, dtype, weak type and sharding (a ``jax.Array``'s, a ``ShapeDtypeStruct``'s, else
    None) of one leaf."""
    if isinstance(x, jax.ShapeDtypeStruct):
        return x
    t = jax.typeof(x)
    sharding = x.sharding if isinstance(x, jax.Array) else None
    return jax.ShapeDtypeStruct(t.shape, t.dtype, sharding=sharding, weak_type=bool(getattr(t, "weak_type", False)))


def _aval(x) -> list:
    """[shape, dtype, weak_type, sharding] of one leaf, as text-friendly values."""
    s = _spec(x)
    return [list(s.shape), str(s.dtype), bool(s.weak_type), repr(s.sharding)]


def _environment() -> dict:
    """The versions, backend and settings that change an exported program (part of the key)."""
    import jaxlib

    from jvs import runtime

    device = jax.devices()[0]
    return dict(
        jax=jax.__version__,
        jaxlib=jaxlib.__version__,
        python=platform.python_version(),
        backend=jax.default_backend(),
        device_kind=str(getattr(device, "device_kind", "")),
        platform_version=str(getattr(device.client, "platform_version", "")),
        device_count=jax.device_count(),
        local_device_count=jax.local_device_count(),
        process_count=jax.process_count(),
        config={name: repr(getattr(jax.config, name, None)) for name in CONFIG_KEYS},
        threefry_unrolled=runtime.threefry_unrolled(),
        jvs_source=source_hash(),
    )


def _static_text(x) -> str:
    """A pytree node's static data as text that is the same from process to process: NumPy
    arrays (bare, or wrapped as MJX models keep them, in an ``array`` attribute) by dtype, shape
    and the SHA-256 of their bytes, containers item by item, anything else by ``repr``."""
    array = x if isinstance(x, np.ndarray) else getattr(x, "array", None)
    if isinstance(array, np.ndarray):
        digest = hashlib.sha256(np.ascontiguousarray(array).tobytes()).hexdigest()[:16]
        return f"ndarray({array.dtype}, {array.shape}, {digest})"
    if isinstance(x, (tuple, list)):
        return f"{type(x).__name__}({', '.join(map(_static_text, x))})"
    if isinstance(x, dict):
        return f"dict({', '.join(f'{k!r}: {_static_text(v)}' for k, v in x.items())})"
    return repr(x)


def tree_text(treedef) -> str:
    """``treedef`` as text that names every node's type and static data (:func:`_static_text`):
    ``str(treedef)`` prints an MJX model's static arrays by their object addresses."""
    data = treedef.node_data()
    if data is None:
        return "*"
    node_type, static = data
    children = ", ".join(tree_text(c) for c in treedef.children())
    return f"{node_type.__module__}.{node_type.__qualname__}[{_static_text(static)}]({children})"


def key_text(fun: Callable, key: Hashable, args: tuple) -> str:
    """The text whose SHA-256 names ``fun``'s file for ``args`` (JSON; :func:`file_key`)."""
    leaves, treedef = jax.tree.flatten(args)
    return json.dumps(
        dict(
            format=FORMAT,
            key=key if isinstance(key, str) else repr(key),
            function=f"{getattr(fun, '__module__', '')}.{getattr(fun, '__qualname__', type(fun).__qualname__)}",
            tree=tree_text(treedef),
            avals=[_aval(x) for x in leaves],
            environment=_environment(),
        ),
        sort_keys=True,
    )


def file_key(fun: Callable, key: Hashable, args: tuple) -> str:
    """SHA-256 (hex) of :func:`key_text`: the file name of ``fun``'s program for ``args``."""
    return hashlib.sha256(key_text(fun, key, args).encode()).hexdigest()


def cached(fun: Callable, key: Hashable, *args: Any, folder: str | None = "default") -> Callable:
    """``fun``'s program for the shapes, dtypes and shardings of ``args``, traced once per key.

    Args:
      fun: a function of pytrees of arrays, usually ``jax.jit(...)`` (``jit(shard_map(...))`` over a
        1-D mesh included); static arguments are not supported: close over them and name them in
        ``key``.
      key: what the program depends on beyond its arguments' avals and the jvs source (the static
        configuration the function closes over): a string, or anything whose ``repr`` is stable
        from process to process (a frozen dataclass of plain values; no object addresses).
      *args: example arguments (arrays or ``jax.ShapeDtypeStruct`` with their ``sharding``), the
        same pytrees the returned callable is called with.
      folder: ``"default"`` (:func:`cache_folder`), ``"off"``/None, or a folder.

    Returns:
      A :class:`Cached` program (``status`` ``"hit"`` or ``"miss"``; call it, or ``.lower(*args)``)
      whose outputs are bitwise those of ``fun(*args)``; ``fun`` itself when the folder is off or
      the program cannot be exported, written or read (a warning once per program says why).
    """
    where = cache_folder(folder)
    if where is None:
        return fun
    text = key_text(fun, key, args)
    if re.search(r" at 0x[0-9a-fA-F]+", text):
        _warn(f"addr:{text}", "the key or the arguments' tree holds an object address (no stable key); not stored")
        return fun
    name = hashlib.sha256(text.encode()).hexdigest()
    path = os.path.join(where, f"{name}.jaxexport")
    with _LOCK:
        if path in _MEMO:  # this process has it already (or knows it fails)
            return _MEMO[path] or fun
    if importlib.util.find_spec("flatbuffers") is None:
        _warn("flatbuffers", "JAX's export serialization needs the flatbuffers package; programs are traced")
        return fun
    program = _read(path, text, fun) if os.path.exists(path) else _export(fun, args, path, text)
    if program is not None:
        try:  # the stored program against the arguments (avals, shardings, devices)
            program.trace(*args)
        except Exception as e:  # noqa: BLE001 - any failure falls back to the plain function
            _warn(path, f"the stored program {path} does not take these arguments ({_reason(e)})")
            program = None
    with _LOCK:
        return _MEMO.setdefault(path, program) or fun


def _export(fun: Callable, args: tuple, path: str, text: str) -> Cached | None:
    """Export ``fun`` for ``args``, write it to ``path``; the program read back from the bytes
    written (the same program a later hit calls), or None (warned) when it cannot be exported."""
    leaves, treedef = jax.tree.flatten(args)
    out: dict = {}

    def flat(*xs):
        result = fun(*jax.tree.unflatten(treedef, xs))
        values, out["tree"] = jax.tree.flatten(result)
        return values

    specs = [_spec(x) for x in leaves]
    try:
        blob = bytes(jax.export.export(jax.jit(flat))(*specs).serialize())
        payload = pickle.dumps(dict(format=FORMAT, key=text, out_tree=out["tree"], exported=blob), protocol=5)
        program = Cached(jax.export.deserialize(bytearray(blob)), out["tree"], "miss", path)
    except Exception as e:  # noqa: BLE001 - an unsupported primitive, effect or tree: trace as before
        _warn(path, f"{_name(fun)} cannot be exported ({_reason(e)}); it is traced in every process")
        return None
    try:
        _write(path, MAGIC + hashlib.sha256(payload).digest() + payload)
    except OSError as e:  # the program is good; only later processes trace again
        _warn(path, f"{path} cannot be written ({_reason(e)})")
    return program


def _read(path: str, text: str, fun: Callable) -> Cached | None:
    """The program stored in ``path``, or None (warned, the file removed) when it is not readable."""
    try:
        with open(path, "rb") as fh:
            data = fh.read()
        head, digest, payload = data[: len(MAGIC)], data[len(MAGIC) : len(MAGIC) + 32], data[len(MAGIC) + 32 :]
        if head != MAGIC or hashlib.sha256(payload).digest() != digest:
            raise ValueError("not a stored program, or its bytes were changed")
        stored = pickle.loads(payload)
        if stored.get("format") != FORMAT or stored.get("key") != text:
            raise ValueError("it holds another program")
        program = Cached(jax.export.deserialize(bytearray(stored["exported"])), stored["out_tree"], "hit", path)
    except Exception as e:  # noqa: BLE001 - a corrupt or foreign file: the plain function
        _warn(path, f"{path} is not readable ({_reason(e)}); {_name(fun)} is traced instead and the file removed")
        try:
            os.remove(path)
        except OSError:
            pass
        return None
    try:
        os.utime(path)  # its last use, for the folder's bound
    except OSError:
        pass
    return program


def _write(path: str, data: bytes) -> None:
    """Write ``data`` to ``path`` atomically, then keep the folder under :data:`MAX_BYTES`."""
    folder = os.path.dirname(path)
    os.makedirs(folder, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=folder, prefix=".tmp-", suffix=".jaxexport")
    try:
        with os.fdopen(fd, "wb") as fh:
            fh.write(data)
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp, 0o666 & ~umask)  # as an open() would have made it (mkstemp's is private)
        os.replace(tmp, path)
    except BaseException:
        try:
            os.remove(tmp)
        except OSError:
            pass
        raise
    _bound(folder, keep=path)


def _bound(folder: str, keep: str) -> None:
    """Remove the least recently used stored programs of ``folder`` beyond :data:`MAX_BYTES`."""
    entries = []
    for entry in os.scandir(folder):
        if entry.name.endswith(".jaxexport") and not entry.name.startswith("."):
            try:
                st = entry.stat()
            except OSError:
                continue
            entries.append((st.st_mtime, st.st_size, entry.path))
    total = sum(size for _, size, _ in entries)
    for _, size, p in sorted(entries):
        if total <= MAX_BYTES:
            break
        if p != keep:
            try:
                os.remove(p)
                total -= size
            except OSError:
                pass


def _name(fun: Callable) -> str:
    return getattr(fun, "__qualname__", None) or type(fun).__qualname__


def _reason(e: BaseException) -> str:
    first = str(e).strip().splitlines()[0] if str(e).strip() else ""
    return f"{type(e).__name__}: {first[:300]}" if first else type(e).__name__


def _warn(what: str, message: str) -> None:
    """``message`` as a RuntimeWarning, once per ``what`` in this process."""
    with _LOCK:
        if what in _WARNED:
            return
        _WARNED.add(what)
    warnings.warn(f"jvs.batch.exported: {message}", RuntimeWarning, stacklevel=3)
