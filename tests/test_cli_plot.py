"""jvs.cli.plot: ``jvs plot RUN_DIR`` redraws a ``jvs run`` folder from its trajectory.npz, hands
any other command's folder to the rerun of its recorded config, and refuses a folder that holds
no run (naming ``run_dir``)."""

from __future__ import annotations

import argparse
import os

import matplotlib
import numpy as np
import pytest
import yaml

from jvs.app import config as cfgmod
from jvs.cli import plot, rerun

RUN_FILES = ["features.png", "errors.png", "velocities.png", "lyapunov.png", "path3d.png"]


@pytest.fixture(autouse=True)
def _agg():
    old = matplotlib.get_backend()
    matplotlib.use("Agg")
    yield
    matplotlib.use(old)


def _parse(argv):
    p = argparse.ArgumentParser()
    plot.add_arguments(p)
    return p.parse_args(argv)


def _run_folder(path, with_trajectory=True):
    os.makedirs(path)
    with open(os.path.join(path, "config.yaml"), "w") as f:
        yaml.safe_dump({"command": "run"}, f)
    if with_trajectory:
        n, t = 12, np.arange(12)
        decay = np.exp(-t / 4.0)
        goal = np.array([[270.0, 190.0], [370.0, 190.0], [370.0, 290.0], [270.0, 290.0]])
        np.savez(
            os.path.join(path, "trajectory.npz"),
            dt=0.04,
            stop_d_px=15.0,
            image_size=np.array([800, 600]),
            active=np.ones(n, bool),
            corners=goal[None] + decay[:, None, None] * 30.0,
            goal_corners=goal,
            tool_rot=np.broadcast_to(np.eye(3), (n, 3, 3)),
            tool_trans=np.stack([decay * 0.01, 0 * decay, 0.4 + 0 * decay], 1),
            goal_tool_rot=np.eye(3),
            goal_tool_trans=np.array([0.0, 0.0, 0.4]),
            theta_est=0.1 * decay,
            d=100.0 * decay,
            twist=np.stack([decay * 0.01] * 6, 1),
            lyapunov=decay,
        )


def test_plot_redraws_a_run_folder(tmp_path, capsys):
    folder = str(tmp_path / "run")
    _run_folder(folder)
    assert plot.run(_parse([folder])) == 0
    printed = capsys.readouterr().out.splitlines()
    assert printed == [f"wrote {os.path.join(folder, name)}" for name in RUN_FILES]
    assert all(os.path.getsize(os.path.join(folder, name)) > 5_000 for name in RUN_FILES)


def test_plot_passes_the_recorded_size_threshold_and_scale(tmp_path, monkeypatch):
    folder = str(tmp_path / "run")
    _run_folder(folder)
    seen = {}

    def fake(data, dt, out_dir, log_scale=True, *, stop_d_px=None, image_size=(640, 480)):
        seen.update(keys=set(data), dt=dt, out_dir=out_dir, log=log_scale, stop=stop_d_px, size=image_size)
        return []

    from jvs.app import plotting

    monkeypatch.setattr(plotting, "run_figures", fake)
    assert plot.run(_parse([folder, "--linear"])) == 0
    assert (seen["dt"], seen["out_dir"], seen["log"], seen["stop"], seen["size"]) == (
        0.04,
        folder,
        False,
        15.0,
        (800, 600),
    )
    assert not {"dt", "stop_d_px", "image_size"} & seen["keys"]  # the settings are not per-step arrays


def test_plot_hands_another_command_to_the_rerun(tmp_path, monkeypatch):
    folder = tmp_path / "sweep"
    folder.mkdir()
    recorded = {"command": "sweep", "sweep": {"n_trials": 4}}
    (folder / "config.yaml").write_text(yaml.safe_dump(recorded))
    calls = []
    monkeypatch.setattr(
        rerun, "execute", lambda command, rec, out, force: calls.append((command, rec, out, force)) or 0
    )
    assert plot.run(_parse([str(folder)])) == 0
    assert calls == [("sweep", recorded, str(folder), False)]  # into the folder itself, never forced


def test_plot_refusals_name_run_dir(tmp_path):
    with pytest.raises(cfgmod.ConfigError, match=r"run_dir: .* holds no jvs run \(no readable config.yaml\)"):
        plot.run(_parse([str(tmp_path)]))
    (tmp_path / "config.yaml").write_text("just: text\n")  # a YAML file with no command
    with pytest.raises(cfgmod.ConfigError, match="holds no jvs run"):
        plot.run(_parse([str(tmp_path)]))
    folder = str(tmp_path / "run")
    _run_folder(folder, with_trajectory=False)
    with pytest.raises(cfgmod.ConfigError, match=r"run_dir: no trajectory.npz in .* \(make one with `jvs run`\)"):
        plot.run(_parse([folder]))
