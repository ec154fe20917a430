"""Multi-process sweep: ``jvs sweep`` on two jax.distributed CPU processes on localhost equals
one process; blocks, merging and the environment checked on their own."""

from __future__ import annotations

import json
import os
import socket
import subprocess
import sys

import numpy as np
import pytest
import yaml

from jvs import cli
from jvs.batch import execution as distributed

#: a small sweep: 10 trials of at most 25 steps, the oracle estimator, chunks of 4
SWEEP = {
    "loop": {"estimator": "oracle", "horizon": {"max_steps": 25}},
    "sweep": {"n_trials": 10, "chunk_size": 4, "block_size": 4, "distribution": {"r_tilde_deg": [0, 60]}},
    "output": {"figures": False},
}


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_block_tiles_the_batch():
    spans = [distributed.block(10, p, 3) for p in range(3)]
    assert spans == [(0, 3), (3, 6), (6, 10)]
    with pytest.raises(ValueError, match="process_index"):
        distributed.block(10, 3, 3)


@pytest.mark.slow
def test_jvs_sweep_on_two_processes_equals_one_process(tmp_path):
    """The same ``jvs sweep`` command on two jax.distributed CPU processes: each runs its block,
    process 0 writes the report, and the trials are bitwise those of one process."""
    cfg = tmp_path / "sweep.yaml"
    cfg.write_text(yaml.safe_dump(SWEEP))
    env = {k: v for k, v in os.environ.items() if not k.startswith("JVS_")}
    env["JAX_PLATFORMS"] = "cpu"
    command = [sys.executable, "-m", "jvs.cli", "sweep", str(cfg), "--out"]
    subprocess.run([*command, str(tmp_path / "one")], env=env, check=True, timeout=600)

    port = _free_port()
    procs = [
        subprocess.Popen(
            [*command, str(tmp_path / "two")],
            env=dict(env, JVS_COORDINATOR=f"127.0.0.1:{port}", JVS_NUM_PROCESSES="2", JVS_PROCESS_ID=str(p)),
        )
        for p in range(2)
    ]
    for p in procs:
        assert p.wait(timeout=600) == 0
    blocks = sorted(os.listdir(tmp_path / "two" / "chunks"))
    assert blocks == ["process_0000", "process_0001"]
    one, two = np.load(tmp_path / "one" / "trials.npz"), np.load(tmp_path / "two" / "trials.npz")
    assert set(one.files) == set(two.files)
    for k in one.files:
        np.testing.assert_array_equal(two[k], one[k], err_msg=k)
    summary = lambda d: json.loads((tmp_path / d / "summary.json").read_text())
    assert summary("two") == summary("one")


def test_force_is_refused_with_several_processes(tmp_path, monkeypatch, capsys):
    """Several processes share one folder: ``--force`` (which would clear it under the others)
    is refused before anything connects or runs."""
    cfg = tmp_path / "sweep.yaml"
    cfg.write_text(yaml.safe_dump(SWEEP))
    monkeypatch.setenv("JVS_COORDINATOR", "127.0.0.1:1")
    monkeypatch.setenv("JVS_NUM_PROCESSES", "2")
    monkeypatch.setenv("JVS_PROCESS_ID", "0")
    assert cli.main(["sweep", str(cfg), "--out", str(tmp_path / "out"), "--force"]) == 2
    assert "--force" in capsys.readouterr().err and not (tmp_path / "out").exists()


def test_merge_refuses_an_incomplete_block(tmp_path):
    (tmp_path / "process_0000").mkdir()
    with pytest.raises(ValueError, match="not complete"):
        distributed.merge(str(tmp_path))
    with pytest.raises(ValueError, match="no process_"):
        distributed.merge(str(tmp_path / "process_0000"))


def test_bad_environment(monkeypatch):
    monkeypatch.setenv("JVS_COORDINATOR", "127.0.0.1:1")
    monkeypatch.setenv("JVS_NUM_PROCESSES", "two")
    monkeypatch.setenv("JVS_PROCESS_ID", "0")
    with pytest.raises(ValueError, match="JVS_NUM_PROCESSES"):
        distributed.initialize_from_env()


def test_wait_for_blocks_names_the_missing_ones(tmp_path):
    (tmp_path / "process_0001").mkdir()
    (tmp_path / "process_0001" / "share.json").write_text("{}")
    with pytest.raises(TimeoutError, match=r"\[0, 2\]"):
        distributed.wait_for_blocks(str(tmp_path), 3, timeout_s=0.0, poll_s=0.0)
    for p in (0, 2):
        (tmp_path / f"process_{p:04d}").mkdir()
        (tmp_path / f"process_{p:04d}" / "share.json").write_text("{}")
    distributed.wait_for_blocks(str(tmp_path), 3, timeout_s=0.0, poll_s=0.0)  # all there: returns


def test_merge_joins_the_blocks_of_this_process_count_only(tmp_path):
    """Two blocks of a 5-trial sweep merge in trial order; a leftover folder of an earlier run
    with more processes is not read when the process count is given."""
    for p, (start, stop) in enumerate([(0, 2), (2, 5)]):
        sub = tmp_path / f"process_{p:04d}"
        sub.mkdir()
        np.savez(sub / "metrics.npz", steps=np.arange(start, stop))
        (sub / "share.json").write_text(json.dumps(dict(n=5, start=start, stop=stop, process_count=2)))
    (tmp_path / "process_0002").mkdir()  # a leftover, incomplete
    with pytest.raises(ValueError, match="not complete"):
        distributed.merge(str(tmp_path))
    np.testing.assert_array_equal(distributed.merge(str(tmp_path), 2)["steps"], np.arange(5))
