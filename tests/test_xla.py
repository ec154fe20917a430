"""`jvs.runtime.use_xla_cpu_kernels`: the flag goes into XLA_FLAGS unless the caller decided, in
this process (tests/conftest.py calls it) the CPU programs carry no YNNPACK fusion, and JAX's
Threefry is lowered unrolled with its known bits."""

from __future__ import annotations

import os
import subprocess
import sys

import jax
import jax.numpy as jnp
import pytest
from jax.extend.random import threefry_2x32
from jaxlib import version

from jvs import runtime as xla


def test_the_flag_is_added_once_and_a_callers_choice_wins():
    env = {"XLA_FLAGS": "--xla_backend_optimization_level=0"}
    assert xla.use_xla_cpu_kernels(env)
    assert env["XLA_FLAGS"] == "--xla_backend_optimization_level=0 " + xla.FLAG
    assert not xla.use_xla_cpu_kernels(env)  # already there: unchanged
    assert env["XLA_FLAGS"].count(xla.FLAG) == 1
    mine = {"XLA_FLAGS": "--xla_cpu_experimental_ynn_fusion_type=dot"}
    assert not xla.use_xla_cpu_kernels(mine) and mine["XLA_FLAGS"].endswith("=dot")
    off = {"JVS_XLA_CPU_KERNELS": "0"}
    assert not xla.use_xla_cpu_kernels(off) and "XLA_FLAGS" not in off
    empty: dict[str, str] = {}
    assert xla.use_xla_cpu_kernels(empty) and empty["XLA_FLAGS"] == xla.FLAG


def test_an_unknown_jaxlib_gets_no_flag(monkeypatch):
    """XLA aborts the process on a flag it does not know: only versions known to have it get it."""
    monkeypatch.setattr(version, "__version__", "9.1.0")
    env: dict[str, str] = {}
    assert not xla.use_xla_cpu_kernels(env) and env == {}


@pytest.mark.skipif(jax.default_backend() != "cpu", reason="a CPU backend setting")
@pytest.mark.skipif(xla.FLAG not in os.environ.get("XLA_FLAGS", ""), reason="not applied (another jaxlib)")
def test_the_suites_cpu_programs_have_no_ynnpack_fusion():
    """The batched 9 × 9 products of the squarings were YNNPACK fusions by default; with the
    flag that tests/conftest.py sets they are XLA's own code."""
    f = jax.jit(jax.vmap(lambda a, b: (a[:, :, None] * b[None, :, :]).sum(1)))
    x = jnp.ones((64, 9, 9), jnp.float32)
    assert "ynn_fusion" not in f.lower(x, x).compile().as_text()


def test_the_jvs_command_applies_it(monkeypatch, capsys):
    """``jvs`` (cli.main) puts the flag into XLA_FLAGS before its first JAX computation."""
    from jvs import cli

    monkeypatch.delenv("XLA_FLAGS", raising=False)  # restored after the test
    monkeypatch.delenv("JVS_XLA_CPU_KERNELS", raising=False)
    assert cli.main(["config", "--for", "run"]) == 0
    assert xla.FLAG in os.environ["XLA_FLAGS"]


def test_importing_jvs_starts_no_backend_and_sets_no_flag():
    """The library promise: ``import jvs`` (and its command package) changes no process-wide
    setting and starts no JAX backend, so a script can still call use_xla_cpu_kernels after it."""
    code = (
        "import os, jvs, jvs.cli, jvs.loop\n"
        "from jax._src import xla_bridge\n"
        "assert not xla_bridge._backends, xla_bridge._backends\n"
        "assert 'XLA_FLAGS' not in os.environ, os.environ['XLA_FLAGS']\n"
    )
    env = {k: v for k, v in os.environ.items() if k != "XLA_FLAGS"}
    subprocess.run([sys.executable, "-c", code], env=env, check=True, timeout=300)


@pytest.mark.skipif(jax.default_backend() != "cpu", reason="a CPU lowering")
def test_threefry_is_unrolled_on_the_cpu_and_its_bits_are_threefrys():
    """With the unrolled lowering (which tests/conftest.py's use_xla_cpu_kernels registers too) the
    program has no loop (JAX's own CPU lowering has one), and its bits are the Threefry-2x32
    known answer (Salmon et al., SC 2011)."""
    assert xla.unroll_threefry()
    key = jnp.array([0x13198A2E, 0x03707344], jnp.uint32)
    count = jnp.array([0x243F6A88, 0x85A308D3], jnp.uint32)
    f = jax.jit(threefry_2x32)
    assert " while(" not in f.lower(key, count).compile().as_text()
    assert [int(x) for x in f(key, count)] == [0xC4923A9C, 0x483DF7A0]


def test_a_cache_entry_without_its_access_time_is_removed(tmp_path):
    """An entry a process left half-written (``KEY-cache`` without ``KEY-atime``) is removed, so
    JAX's bounded cache keeps storing new programs; complete entries and other files stay."""
    from jvs import runtime

    for name in ("a-cache", "a-atime", "b-cache", "c-atime", "notes.txt"):
        (tmp_path / name).write_bytes(b"x")
    assert runtime.repair_cache(str(tmp_path)) == 1
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a-atime", "a-cache", "c-atime", "notes.txt"]
    assert runtime.repair_cache(str(tmp_path / "missing")) == 0
