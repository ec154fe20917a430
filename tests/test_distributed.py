"""Multi-process sweep: two jax.distributed CPU processes on localhost, merged = one process."""

from __future__ import annotations

import os
import socket
import subprocess
import sys
import textwrap

import numpy as np
import pytest

from jvs import distributed

SCRIPT = textwrap.dedent(
    """
    import sys
    from jvs import distributed, loop, sampling
    from jvs.plants.kinematic import KinematicPlant
    out = sys.argv[1]
    pid, count = distributed.initialize_from_env()
    scene = loop.default_scene()
    trials, _ = sampling.sample(sampling.TrialDistribution(r_tilde_deg=(0, 60)), scene, 10, seed=3)
    cfg = loop.Loop(estimator="oracle", horizon=loop.Horizon(max_steps=25))
    if count == 1 and len(sys.argv) > 2:  # the reference: one process, whole batch
        import numpy as np
        from jvs import sweep
        m = sweep.sweep(KinematicPlant(), scene, trials, cfg, chunk_size=4, block_size=4, progress=False)
        np.savez(sys.argv[2], **m)
    else:
        distributed.run_share(KinematicPlant(), scene, trials, cfg, out, pid, count, chunk_size=4, block_size=4,
                               progress=False)
    """
)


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
def test_two_processes_merge_to_the_single_process_sweep(tmp_path):
    script = tmp_path / "share.py"
    script.write_text(SCRIPT)
    env = {k: v for k, v in os.environ.items() if not k.startswith("JVS_")}
    env["JAX_PLATFORMS"] = "cpu"
    ref = tmp_path / "ref.npz"
    subprocess.run([sys.executable, str(script), str(tmp_path / "unused"), str(ref)], env=env, check=True, timeout=600)

    out = tmp_path / "multi"
    port = _free_port()
    procs = [
        subprocess.Popen(
            [sys.executable, str(script), str(out)],
            env=dict(env, JVS_COORDINATOR=f"127.0.0.1:{port}", JVS_NUM_PROCESSES="2", JVS_PROCESS_ID=str(p)),
        )
        for p in range(2)
    ]
    for p in procs:
        assert p.wait(timeout=600) == 0
    merged = distributed.merge(str(out))
    expected = dict(np.load(ref))
    assert set(merged) == set(expected)
    for k in expected:
        np.testing.assert_array_equal(merged[k], expected[k], err_msg=k)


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
