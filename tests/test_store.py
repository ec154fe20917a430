"""jvs.batch.store: files written whole or not at all, chunks read back only when complete, the
inputs' hash, and a folder of another sweep refused naming the field."""

from __future__ import annotations

import json
import os

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jvs.batch import store


def test_atomic_write_leaves_the_old_file_when_writing_fails(tmp_path):
    path = str(tmp_path / "a.json")
    store.save_json(path, {"x": 1})

    def fail(fh):
        fh.write(b"partial")
        raise RuntimeError("disk full")

    with pytest.raises(RuntimeError, match="disk full"):
        store.atomic_write(path, fail)
    with open(path) as f:
        assert json.load(f) == {"x": 1}  # the complete old file, not the partial new one
    assert os.listdir(tmp_path) == ["a.json"]  # no temporary left behind
    store.atomic_write(path, lambda fh: fh.write(b"new"))
    assert open(path, "rb").read() == b"new"


def test_chunk_round_trip(tmp_path):
    assert store.chunk_path(str(tmp_path), 7) == os.path.join(str(tmp_path), "chunk_00007.npz")
    path = store.chunk_path(str(tmp_path), 0)
    arrays = dict(outcome=np.array([0, 1, 2], np.int32), steps=np.array([5, 6, 7]), extra=np.zeros(3))
    store.save_npz(path, arrays)
    got = store.load_chunk(path, ("outcome", "steps"), 3)
    assert set(got) == {"outcome", "steps"}
    np.testing.assert_array_equal(got["outcome"], arrays["outcome"])
    assert got["outcome"].dtype == np.int32


def test_an_incomplete_chunk_is_none(tmp_path):
    path = store.chunk_path(str(tmp_path), 1)
    assert store.load_chunk(path, ("outcome",), 3) is None  # missing
    store.save_npz(path, dict(outcome=np.zeros(3)))
    assert store.load_chunk(path, ("outcome", "steps"), 3) is None  # an array missing
    assert store.load_chunk(path, ("outcome",), 4) is None  # another length
    with open(path, "wb") as f:
        f.write(b"PK\x03\x04 not a zip")
    assert store.load_chunk(path, ("outcome",), 3) is None  # unreadable: recomputed, never trusted


def _inputs():
    plant = dict(gain=jnp.ones(3))
    scene = dict(points=jnp.arange(6.0).reshape(2, 3))
    trials = dict(key=jax.random.split(jax.random.PRNGKey(0), 4), x=jnp.zeros(4))
    return plant, scene, trials


def test_inputs_hash_is_stable_and_sees_every_input():
    plant, scene, trials = _inputs()
    h = store.inputs_hash(plant, scene, trials, "cfg")
    assert h == store.inputs_hash(*_inputs(), "cfg") and len(h) == 64
    changed = [
        store.inputs_hash(dict(gain=jnp.ones(3).at[1].set(2.0)), scene, trials, "cfg"),  # a value
        store.inputs_hash(plant, dict(points=scene["points"].astype(jnp.float32)), trials, "cfg"),  # a dtype
        store.inputs_hash(plant, dict(points=scene["points"].reshape(3, 2)), trials, "cfg"),  # a shape
        store.inputs_hash(plant, scene, dict(trials, key=jax.random.split(jax.random.PRNGKey(1), 4)), "cfg"),  # a key
        store.inputs_hash(plant, scene, dict(trials, y=jnp.zeros(4)), "cfg"),  # the structure
        store.inputs_hash(plant, scene, trials, "other cfg"),
    ]
    assert h not in changed and len(set(changed)) == len(changed)


def test_inputs_hash_reads_typed_keys():
    plant, scene, trials = _inputs()
    typed = dict(trials, key=jax.random.wrap_key_data(trials["key"]))
    assert store.inputs_hash(plant, scene, typed, "cfg") == store.inputs_hash(plant, scene, trials, "cfg")


MANIFEST = dict(version=store.MANIFEST_VERSION, n=100, chunk_size=32, block_size=16, inputs_hash="abc", started="t0")


def test_prepare_dir_creates_resumes_and_cleans(tmp_path):
    out = str(tmp_path / "sweep")
    store.prepare_dir(out, MANIFEST)
    with open(os.path.join(out, "manifest.json")) as f:
        assert json.load(f) == MANIFEST
    stale = os.path.join(out, "chunk_00000.npz.tmp.12345")
    open(stale, "w").close()
    store.prepare_dir(out, dict(MANIFEST, started="t1"))  # same identity: resumed (other fields free)
    assert not os.path.exists(stale)  # an interrupted write is never complete
    with open(os.path.join(out, "manifest.json")) as f:
        assert json.load(f)["started"] == "t0"  # the manifest kept


@pytest.mark.parametrize(
    "field, value", [("n", 200), ("chunk_size", 64), ("block_size", 8), ("inputs_hash", "def"), ("version", 1)]
)
def test_prepare_dir_refuses_another_sweep_naming_the_field(tmp_path, field, value):
    out = str(tmp_path / "sweep")
    store.prepare_dir(out, MANIFEST)
    with pytest.raises(ValueError) as e:
        store.prepare_dir(out, dict(MANIFEST, **{field: value}))
    old = MANIFEST[field]
    assert f"manifest {field}={old!r}, these inputs give {field}={value!r}" in str(e.value)
    assert str(e.value).startswith(f"out_dir {out!r} holds a different sweep")
