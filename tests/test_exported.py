"""jvs.batch.exported: traced programs stored through ``jax.export``, read back without tracing.

A hit runs bitwise what the plain function runs; a second process reads the file without running
the function's Python code (a counter inside it stays 0), on a 2-device ``jit(shard_map(...))``;
another shape, dtype, key or jvs source misses; a corrupt file and a program ``jax.export`` refuses
fall back to the plain function with one warning; a cache turned off stores nothing.
"""

from __future__ import annotations

import dataclasses
import json
import os
import subprocess
import sys
import textwrap
import warnings

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jvs.batch import exported

ROOT = os.path.join(os.path.dirname(os.path.abspath(__file__)), "..")
needs_serialization = pytest.mark.skipif(
    __import__("importlib").util.find_spec("flatbuffers") is None, reason="jax.export serialization needs flatbuffers"
)


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class Pair:
    """A pytree dataclass argument: (3, 3) matrix ``m`` and (n, 3) points ``p``."""

    m: jax.Array
    p: jax.Array


TRACES = {"n": 0}


def _body(pair: Pair, scale):
    TRACES["n"] += 1  # runs only while the function is traced
    q = pair.p @ pair.m.T
    return {"q": q * scale, "norm": jnp.sqrt(jnp.sum(q * q, axis=-1)), "none": None}


FUN = jax.jit(_body)


def _args(n: int = 5, dtype=np.float32):
    rng = np.random.default_rng(7)
    pair = Pair(m=jnp.asarray(rng.normal(size=(3, 3)), dtype), p=jnp.asarray(rng.normal(size=(n, 3)), dtype))
    return pair, jnp.asarray(1.5, dtype)


def _bitwise(a, b) -> bool:
    la, lb = jax.tree.leaves(a), jax.tree.leaves(b)
    return jax.tree.structure(a) == jax.tree.structure(b) and all(
        np.asarray(x).dtype == np.asarray(y).dtype and np.asarray(x).tobytes() == np.asarray(y).tobytes()
        for x, y in zip(la, lb, strict=True)
    )


@pytest.fixture
def fresh():
    """No program of an earlier test in this process's memory, nor a warning already given."""
    exported._MEMO.clear()
    exported._WARNED.clear()
    yield
    exported._MEMO.clear()
    exported._WARNED.clear()


@needs_serialization
def test_miss_then_hit_bitwise_and_untraced(tmp_path, fresh):
    args = _args()
    plain = FUN(*args)
    miss = exported.cached(FUN, "pair-v1", *args, folder=str(tmp_path))
    assert isinstance(miss, exported.Cached) and miss.status == "miss" and os.path.isfile(miss.path)
    assert os.path.dirname(miss.path) == str(tmp_path)
    assert _bitwise(miss(*args), plain)
    exported._MEMO.clear()  # as a new process: only the file is left
    before = TRACES["n"]
    hit = exported.cached(FUN, "pair-v1", *args, folder=str(tmp_path))
    assert hit.status == "hit" and hit.path == miss.path
    out = hit(*args)
    compiled = hit.lower(*args).compile()  # the runner's use: lower, compile, check memory, call
    assert compiled.memory_analysis() is not None
    assert TRACES["n"] == before, "a hit ran the function's Python code"
    assert _bitwise(out, plain) and _bitwise(compiled(*args), plain)
    assert out["none"] is None
    assert exported.cached(FUN, "pair-v1", *args, folder=str(tmp_path)) is hit  # one object per process


@needs_serialization
def test_key_changes_miss(tmp_path, fresh):
    base = exported.cached(FUN, "pair-v1", *_args(), folder=str(tmp_path))
    others = {
        "shape": exported.cached(FUN, "pair-v1", *_args(n=6), folder=str(tmp_path)),
        "dtype": exported.cached(FUN, "pair-v1", *_args(dtype=np.float64), folder=str(tmp_path)),
        "key": exported.cached(FUN, "pair-v2", *_args(), folder=str(tmp_path)),
        "tree": exported.cached(FUN, "pair-v1", Pair(m=_args()[0].p, p=_args()[0].m), _args()[1], folder=str(tmp_path)),
    }
    paths = {name: c.path for name, c in others.items()}
    assert all(c.status == "miss" for c in others.values()), {n: c.status for n, c in others.items()}
    assert len(set(paths.values()) | {base.path}) == 5
    assert _bitwise(others["dtype"](*_args(dtype=np.float64)), FUN(*_args(dtype=np.float64)))
    # an edited jvs package, another x64 setting: other names for the same program
    key = exported.file_key(FUN, "pair-v1", _args())
    source = exported._SOURCE["jvs"]
    try:
        exported._SOURCE["jvs"] = "0" * 64
        assert exported.file_key(FUN, "pair-v1", _args()) != key
    finally:
        exported._SOURCE["jvs"] = source
    x64 = bool(jax.config.jax_enable_x64)
    try:
        jax.config.update("jax_enable_x64", not x64)
        assert exported.file_key(FUN, "pair-v1", _args()) != key
    finally:
        jax.config.update("jax_enable_x64", x64)
    assert exported.file_key(FUN, "pair-v1", _args()) == key


@needs_serialization
@pytest.mark.parametrize("damage", ["garbage", "flipped", "truncated", "other key"])
def test_corrupt_file_falls_back_once(tmp_path, fresh, damage):
    args = _args()
    path = exported.cached(FUN, "pair-v1", *args, folder=str(tmp_path)).path
    data = open(path, "rb").read()
    if damage == "garbage":
        data = b"not a program"
    elif damage == "flipped":
        data = data[:-10] + bytes([data[-10] ^ 0xFF]) + data[-9:]
    elif damage == "truncated":
        data = data[: len(data) // 2]
    else:  # a well-formed file of another program under this name
        other = exported.cached(FUN, "pair-other", *args, folder=str(tmp_path)).path
        data = open(other, "rb").read()
    with open(path, "wb") as fh:
        fh.write(data)
    exported._MEMO.clear()
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        got = exported.cached(FUN, "pair-v1", *args, folder=str(tmp_path))
        again = exported.cached(FUN, "pair-v1", *args, folder=str(tmp_path))
    assert got is FUN and again is FUN
    assert [w.category for w in caught] == [RuntimeWarning], [str(w.message) for w in caught]
    assert "not readable" in str(caught[0].message)
    assert not os.path.exists(path), "the unreadable file stays"
    assert _bitwise(got(*args), FUN(*args))


def test_unexportable_function_falls_back(tmp_path, fresh):
    f = jax.jit(lambda x: jax.pure_callback(np.sin, jax.ShapeDtypeStruct(x.shape, x.dtype), x) + 1)
    x = jnp.ones(3, jnp.float32)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        assert exported.cached(f, "callback", x, folder=str(tmp_path)) is f
        assert exported.cached(f, "callback", x, folder=str(tmp_path)) is f
    assert len(caught) == 1 and issubclass(caught[0].category, RuntimeWarning)
    assert not any(n.endswith(".jaxexport") for n in os.listdir(tmp_path))


def test_object_address_in_key_stores_nothing(tmp_path, fresh):
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        assert exported.cached(FUN, ("cfg", object()), *_args(), folder=str(tmp_path)) is FUN
    assert len(caught) == 1 and "address" in str(caught[0].message)
    assert os.listdir(tmp_path) == []


class _Wrapped:
    """A NumPy array held as static pytree data the way MJX models hold theirs (``array``; its
    ``repr`` is an object address)."""

    def __init__(self, array):
        self.array = array

    def __hash__(self):
        return hash(self.array.tobytes())

    def __eq__(self, other):
        return np.array_equal(self.array, other.array)


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class Model:
    """A pytree with a static array (``table``) beside its array leaf ``w``."""

    w: jax.Array
    table: _Wrapped = dataclasses.field(metadata=dict(static=True))


def test_static_arrays_are_keyed_by_content(tmp_path, fresh):
    """A static array wrapped as MJX models wrap theirs is keyed by its bytes, not its address:
    the program is stored and read back, the same table in another object gives the same file,
    another table another file."""
    fun = jax.jit(lambda m, x: m.w * x + jnp.asarray(m.table.array, m.w.dtype).sum())
    x = jnp.arange(3.0, dtype=jnp.float32)
    model = lambda t: Model(w=jnp.ones(3, jnp.float32), table=_Wrapped(np.asarray(t, np.float32)))
    text = exported.key_text(fun, "model-v1", (model([1, 2]), x))
    assert " at 0x" not in text and "ndarray(float32, (2,)" in text
    assert text == exported.key_text(fun, "model-v1", (model([1, 2]), x))
    assert text != exported.key_text(fun, "model-v1", (model([1, 3]), x))
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # no "object address" warning
        program = exported.cached(fun, "model-v1", model([1, 2]), x, folder=str(tmp_path))
    assert isinstance(program, exported.Cached)
    np.testing.assert_array_equal(program(model([1, 2]), x), fun(model([1, 2]), x))
    exported._MEMO.clear()
    assert exported.cached(fun, "model-v1", model([1, 2]), x, folder=str(tmp_path)).status == "hit"
    exported.cached(fun, "model-v1", model([1, 3]), x, folder=str(tmp_path))
    assert sum(n.endswith(".jaxexport") for n in os.listdir(tmp_path)) == 2


def test_disabled_cache_does_nothing(tmp_path, fresh):
    for off in ("off", None, "OFF"):
        assert exported.cached(FUN, "pair-v1", *_args(), folder=off) is FUN
    enabled, folder = jax.config.jax_enable_compilation_cache, jax.config.jax_compilation_cache_dir
    try:
        jax.config.update("jax_compilation_cache_dir", str(tmp_path))
        jax.config.update("jax_enable_compilation_cache", False)  # what runtime.init(compile_cache="off") sets
        assert exported.cache_folder() is None
        assert exported.cached(FUN, "pair-v1", *_args()) is FUN
        jax.config.update("jax_enable_compilation_cache", True)
        assert exported.cache_folder() == os.path.join(str(tmp_path), "exported")
    finally:
        jax.config.update("jax_enable_compilation_cache", enabled)
        jax.config.update("jax_compilation_cache_dir", folder)
    assert os.listdir(tmp_path) == []


@needs_serialization
def test_folder_bound_removes_least_recently_used(tmp_path, fresh, monkeypatch):
    first = exported.cached(FUN, "a", *_args(), folder=str(tmp_path)).path
    os.utime(first, (1, 1))
    monkeypatch.setattr(exported, "MAX_BYTES", os.path.getsize(first) + 1)
    second = exported.cached(FUN, "b", *_args(), folder=str(tmp_path)).path
    assert os.path.exists(second) and not os.path.exists(first)


CHILD = textwrap.dedent(
    """
    import json, os, sys
    import jax, numpy as np
    from jax.sharding import Mesh, NamedSharding, PartitionSpec as P
    from jvs.batch import exported

    exported._SOURCE["jvs"] = os.environ["SOURCE"]  # the parent's hash: the package as it was read once
    calls = {"n": 0}

    def local(m, x):
        calls["n"] += 1
        return {"y": jax.numpy.tanh(x @ m), "s": jax.numpy.sum(x, axis=1)}

    devices = jax.devices()
    mesh = Mesh(np.array(devices), ("batch",))
    f = jax.jit(jax.shard_map(local, mesh=mesh, in_specs=(P(), P("batch")), out_specs=P("batch")))
    m = jax.device_put(np.linspace(-1, 1, 9, dtype=np.float32).reshape(3, 3), NamedSharding(mesh, P()))
    x = jax.device_put(np.arange(24, dtype=np.float32).reshape(8, 3) / 7, NamedSharding(mesh, P("batch")))
    prog = exported.cached(f, "child-v1", m, x, folder=sys.argv[1])
    traced_by_cached = calls["n"]
    out = prog(m, x)
    print(json.dumps(dict(status=getattr(prog, "status", "plain"), devices=len(devices), traced=traced_by_cached,
                          total=calls["n"], y=np.asarray(out["y"]).tobytes().hex(), s=np.asarray(out["s"]).tobytes().hex(),
                          sharded=len(out["y"].sharding.device_set))))
    """
)


@needs_serialization
def test_second_process_hits_without_tracing_on_a_two_device_shard_map(tmp_path, fresh):
    env = dict(
        os.environ,
        XLA_FLAGS="--xla_force_host_platform_device_count=2",
        JAX_PLATFORMS="cpu",
        SOURCE=exported.source_hash(),
        PYTHONPATH=os.pathsep.join(p for p in (os.path.abspath(ROOT), os.environ.get("PYTHONPATH")) if p),
    )

    def child() -> dict:
        res = subprocess.run(
            [sys.executable, "-c", CHILD, str(tmp_path)], env=env, capture_output=True, text=True, timeout=120
        )
        assert res.returncode == 0, res.stderr[-3000:]
        return json.loads(res.stdout.strip().splitlines()[-1])

    first, second = child(), child()
    assert first["devices"] == 2 and first["sharded"] == 2
    assert first["status"] == "miss" and first["traced"] == 1 and first["total"] == 1
    assert second["status"] == "hit" and second["traced"] == 0 and second["total"] == 0
    assert second["sharded"] == 2
    assert (second["y"], second["s"]) == (first["y"], first["s"])
