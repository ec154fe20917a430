"""A new user's first day, round two: resume, size guards, compare's estimators, gradients, the
commands the tool prints, results to take away, the smaller traps, and docs that describe the
software. Subprocess tests are tiny (a few trials, short horizons) and share one persistent
compilation cache, so each later process loads the executables the first one compiled."""

from __future__ import annotations

import glob
import json
import os
import re
import shlex
import signal
import subprocess
import sys
import time

import jax
import jax.numpy as jnp
import numpy as np
import pytest
import yaml

from jvs import cli, loop, outcomes
from jvs.app import config as cfgmod
from jvs.app import factory, plotting
from jvs.app.studies import compare as compare_study
from jvs.app.studies import run as run_study
from jvs.batch import chunks
from jvs.batch import sweep as sweep_mod
from jvs.control import stopping

ROOT = os.path.join(os.path.dirname(__file__), "..")


def _env(cache: str) -> dict:
    """The environment of a `jvs` subprocess: this checkout first on the path, a shared
    compilation cache, the suite's XLA flags; float32 as a user's session (x64 off)."""
    env = dict(os.environ)
    env["PYTHONPATH"] = os.path.abspath(ROOT) + os.pathsep + env.get("PYTHONPATH", "")
    env["JAX_COMPILATION_CACHE_DIR"] = cache
    env["JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS"] = "0"
    env["JAX_PERSISTENT_CACHE_MIN_ENTRY_SIZE_BYTES"] = "0"
    env.pop("JAX_ENABLE_X64", None)
    return env


def _jvs(argv, cwd, cache, timeout=600) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "jvs.cli", *argv],
        cwd=cwd,
        env=_env(cache),
        capture_output=True,
        text=True,
        timeout=timeout,
    )


def _printed_commands(text: str) -> list[list[str]]:
    """Every `jvs ...` command a report prints in backticks, as argv (without `jvs`)."""
    return [shlex.split(c)[1:] for c in re.findall(r"`(jvs [^`]+)`", text)]


# --------------------------------------------------------------------------- 1: resume after a real SIGINT

SWEEP = {
    "sweep": {"n_trials": 32, "chunk_size": 2, "block_size": 2, "seed": 3},
    # the oracle keeps the compile short; 300 steps of scan make each chunk take a while
    "loop": {"estimator": "oracle", "horizon": {"max_steps": 300}},
    "output": {"figures": False},
}


@pytest.fixture(scope="module")
def work(tmp_path_factory):
    d = tmp_path_factory.mktemp("round2")
    (d / "sweep.yaml").write_text(yaml.safe_dump(SWEEP))
    return d


@pytest.fixture(scope="module")
def reference(work):
    """An uninterrupted sweep (its process also fills the compilation cache)."""
    res = _jvs(["sweep", "sweep.yaml", "--out", "ref"], work, str(work / "cache"))
    assert res.returncode == 0, res.stderr
    return work / "ref"


def test_sigint_then_the_same_command_resumes_bitwise(work, reference):
    cmd = [sys.executable, "-m", "jvs.cli", "sweep", "sweep.yaml", "--out", "run"]
    # A child inherits an ignored SIGINT (a shell starts background jobs so), not a handled one:
    # with the suite run in the background the interrupt would be lost.
    previous = signal.signal(signal.SIGINT, signal.default_int_handler)
    try:
        proc = subprocess.Popen(cmd, cwd=work, env=_env(str(work / "cache")), stderr=subprocess.PIPE, text=True)
    finally:
        signal.signal(signal.SIGINT, previous)
    lines = []
    for line in proc.stderr:  # interrupt once two chunks are written
        lines.append(line)
        if "chunk 1:" in line:
            proc.send_signal(signal.SIGINT)
            break
    _, rest = proc.communicate(timeout=300)
    err = "".join(lines) + rest
    assert proc.returncode == 130, err
    assert "interrupted; rerun the same command to resume" in err
    # the run's identity is in the folder, so the rerun recognises it
    assert yaml.safe_load((work / "run" / "config.yaml").read_text())["command"] == "sweep"
    done = len(glob.glob(str(work / "run" / "chunks" / "chunk_*.npz")))
    assert 2 <= done < 16, done

    again = _jvs(["sweep", "sweep.yaml", "--out", "run"], work, str(work / "cache"))
    assert again.returncode == 0, again.stderr
    assert f"resuming: {done} of 16 chunks done ({2 * done}/32 trials)" in again.stderr
    counts = [int(m) for m in re.findall(r"chunk \d+: (\d+)/32 trials", again.stderr)]
    assert counts == list(range(2 * done + 2, 33, 2))  # counting on from the chunks already there
    with np.load(work / "run" / "trials.npz") as a, np.load(reference / "trials.npz") as b:
        for k in sweep_mod.METRICS:
            np.testing.assert_array_equal(a[k], b[k], err_msg=k)


# --------------------------------------------------------------------------- 5 and 6: printed commands, results


def test_sweep_results_and_the_printed_replay_commands(work, reference):
    with np.load(reference / "trials.npz") as z:
        assert list(z["outcome_names"]) == list(outcomes.NAMES)  # labels stored with the codes
        for name in ("a_est", "r_tilde_axis", "start_rot_axis", "t_tilde_dir", "start_trans_dir", "key"):
            assert name in z, name
        n = z["outcome"].shape[0]
        assert z["a_est"].shape == (n, 3, 3) and z["key"].shape == (n, 2)
        axis = z["start_rot_axis"]
        np.testing.assert_allclose(np.linalg.norm(axis, axis=1), 1.0, rtol=1e-5)  # every start rotates
        np.testing.assert_allclose(
            np.linalg.norm(z["start_rotvec_deg"], axis=1), z["param_start_rot_deg"], rtol=1e-4, atol=1e-4
        )
        codes, steps = z["outcome"], z["steps"]
    header, *rows = (reference / "trials.csv").read_text().splitlines()
    cols = header.split(",")
    assert len(rows) == n and {"trial", "outcome", "outcome_label", "a_est_00", "start_rot_axis_x"} <= set(cols)
    first = dict(zip(cols, rows[0].split(",")))
    assert first["outcome_label"] == outcomes.NAMES[int(first["outcome"])] == outcomes.NAMES[codes[0]]
    summary = json.loads((reference / "summary.json").read_text())
    assert summary["failed_at_step_0"] + summary["failed_in_transit"] == int(
        np.sum((codes != outcomes.CONVERGED) & (codes != outcomes.TIMEOUT))
    )
    assert sum(v["at_step_0"] for v in summary["outcomes_by_step"].values()) == int(np.sum(steps == 0))

    # the report's replay command, as printed; then the replay's own printed commands
    commands = _printed_commands((reference / "report.md").read_text())
    assert commands and commands[0][:2] == ["run", "--from-sweep"]
    res = _jvs(commands[0], reference.parent, str(work / "cache"))
    assert res.returncode == 0, res.stderr
    i = int(commands[0][commands[0].index("--trial") + 1])
    replay = reference / f"trial_{i}"
    got = json.loads((replay / "summary.json").read_text())
    assert got["sweep"]["outcome"] == outcomes.NAMES[codes[i]] and got["outcome"] == got["sweep"]["outcome"]
    assert abs(got["steps"] - int(steps[i])) <= 2
    with np.load(reference / "trials.npz") as z:  # run again in a block of the sweep's size: the sweep's bits
        swept = {k: z[k][i] for k in ("steps", "rot_err_deg", "trans_err_mm")}
    block = got["sweep_block"]
    assert block["equal_to_sweep"] and block["outcome"] == outcomes.NAMES[codes[i]]
    assert block["steps"] == swept["steps"] and block["rot_err_deg"] == float(swept["rot_err_deg"])
    assert block["trans_err_mm"] == float(swept["trans_err_mm"])
    assert (replay / "features.png").exists() and (replay / "trajectory.npz").exists()
    again = _printed_commands((replay / "report.md").read_text())
    assert [c[0] for c in again] == ["run", "plot"]
    for argv in again:
        res = _jvs(argv, reference.parent, str(work / "cache"))
        assert res.returncode == 0, (argv, res.stderr)


@pytest.fixture(scope="module")
def worst_case_run(tmp_path_factory):
    d = tmp_path_factory.mktemp("wc")
    cfg = {
        "trial": {"start_rotvec_deg": [3.0, -3.0, 2.0], "start_trans_m": [0.01, -0.01, 0.02]},
        "loop": {"estimator": "oracle", "horizon": {"max_steps": 3}},
        "worst_case": {"iterations": 1, "replay_factor": 2},
        "output": {"figures": False},
    }
    (d / "wc.yaml").write_text(yaml.safe_dump(cfg))
    argv = ["worst-case", str(d / "wc.yaml"), "--out", str(d / "wc"), "--starts", "2"]
    assert cli.main(argv) == 0
    return d


def test_worst_case_replay_folder_is_a_run_folder_and_its_command_runs(worst_case_run, work):
    run_dir = worst_case_run / "wc" / "worst_run"
    for name in ("config.yaml", "summary.json", "report.md", "trajectory.npz"):
        assert (run_dir / name).exists(), name
    saved = yaml.safe_load((run_dir / "config.yaml").read_text())
    assert saved["command"] == "run" and saved["loop"]["save"]["trajectory"] is True
    summary = json.loads((worst_case_run / "wc" / "summary.json").read_text())
    replay = summary["worst"]["replay"]
    assert replay["outcome"] == json.loads((run_dir / "summary.json").read_text())["outcome"]
    commands = _printed_commands((worst_case_run / "wc" / "report.md").read_text())
    assert commands == [["run", str(run_dir / "config.yaml")]]
    res = _jvs(commands[0], worst_case_run, str(work / "cache"))
    assert res.returncode == 0, res.stderr
    assert json.loads(res.stdout.rsplit("wrote", 1)[0])["outcome"] == replay["outcome"]


def test_each_command_has_its_own_default_folder(capsys):
    dirs = {c: cfgmod.from_dict({}, command=c).output.dir for c in cfgmod.USES}
    assert len(set(dirs.values())) == len(dirs), dirs
    assert dirs["worst-case"] == "runs/worst_case" and dirs["sensitivity"] == "runs/sensitivity"
    # the shipped worst_case.yaml names no folder, so `jvs worst-case` then `jvs sensitivity` on it
    # (the README's order) write two folders
    shipped = cfgmod.read_yaml(os.path.join(ROOT, "configs", "worst_case.yaml"))
    assert "dir" not in (shipped.get("output") or {})
    assert cli.main(["config", "--for", "sensitivity", os.path.join(ROOT, "configs", "worst_case.yaml")]) == 0
    assert yaml.safe_load(capsys.readouterr().out)["output"]["dir"] == "runs/sensitivity"


def test_an_empty_config_is_refused_printing_a_command_that_runs(tmp_path):
    empty = tmp_path / "empty.yaml"
    empty.write_text("")
    args = cli.argparse.Namespace(config=str(empty), overrides=[], out=None)
    with pytest.raises(cfgmod.ConfigError, match="is empty") as refused:
        cli.common.load(args, "run")
    printed = _printed_commands(str(refused.value))
    assert printed == [["config", "--for", "run"]]
    res = _jvs(printed[0], tmp_path, str(tmp_path / "cache"))
    assert res.returncode == 0 and yaml.safe_load(res.stdout)["command"] == "run", res.stderr


# --------------------------------------------------------------------------- 2: size guards


def test_too_many_trials_are_refused_before_drawing(tmp_path, capsys):
    path = tmp_path / "s.yaml"
    path.write_text(yaml.safe_dump({"loop": {"horizon": {"max_steps": 2}}}))
    t0 = time.monotonic()
    assert cli.main(["sweep", str(path), "sweep.n_trials=100000000000", "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("jvs sweep: error: sweep.n_trials: 100000000000 trials need about")
    assert time.monotonic() - t0 < 120  # refused from two probe draws, not after allocating
    assert not (tmp_path / "o").exists()  # nothing left behind


@pytest.fixture(scope="module")
def tiny_batch():
    scene = loop.default_scene(jnp.float32)
    from jvs.batch import sampling

    trials, _ = sampling.sample(sampling.TrialDistribution(), scene, 3, seed=0)
    return scene, trials, loop.Loop(estimator="oracle", horizon=loop.Horizon(max_steps=2))


def test_a_block_larger_than_the_batch_is_capped_and_a_block_too_large_is_refused(tiny_batch, tmp_path, monkeypatch):
    from jvs.plants.kinematic import KinematicPlant

    scene, trials, lp = tiny_batch
    with monkeypatch.context() as m:  # nothing free: the compiled block is refused, naming the key
        m.setattr(chunks, "free_bytes", lambda device=None: 1)
        with pytest.raises(sweep_mod.TooLarge, match=r"^block_size: one compiled block of 3 trials"):
            sweep_mod.sweep(KinematicPlant(), scene, trials, lp, block_size=10**8, progress=False)
    m = sweep_mod.sweep(
        KinematicPlant(), scene, trials, lp, block_size=10**8, progress=False, out_dir=str(tmp_path / "s")
    )
    assert m["outcome"].shape == (3,)
    assert json.loads((tmp_path / "s" / "manifest.json").read_text())["block_size"] == 3


# --------------------------------------------------------------------------- 3: compare


def test_compare_estimators_per_law():
    laws = ["taylor_ostrowski", "ibvs", "pbvs"]
    assert compare_study.compare_estimators(laws, None, "essential") == {
        "taylor_ostrowski": "vanishing",
        "ibvs": None,
        "pbvs": "essential",
    }
    got = compare_study.compare_estimators(laws, "taylor_ostrowski=vanishing_f", "essential")
    assert got["taylor_ostrowski"] == "vanishing_f"
    with pytest.raises(cfgmod.ConfigError, match=r"^compare.estimators \(--estimators\)"):
        compare_study.compare_estimators(laws, "pbvs=nonsense", "essential")


def test_compare_states_each_law_s_estimator_and_draws_a_figure(tmp_path):
    path = tmp_path / "c.yaml"
    cfg = {
        "loop": {"estimator": "essential", "horizon": {"max_steps": 3}},
        "sweep": {"n_trials": 2, "block_size": 2},
    }
    path.write_text(yaml.safe_dump(cfg))
    out = tmp_path / "cmp"
    # the oracle keeps the compile short; without --estimators the paper's law would run vanishing
    # (test_compare_estimators_per_law), never the config's essential
    argv = ["compare", str(path), "--laws", "taylor_ostrowski,ibvs", "--estimators", "taylor_ostrowski=oracle"]
    assert cli.main([*argv, "--out", str(out)]) == 0
    laws = json.loads((out / "summary.json").read_text())["laws"]
    assert laws["taylor_ostrowski"]["estimator"] == "oracle" and laws["ibvs"]["estimator"] is None
    report = (out / "report.md").read_text()
    assert "| taylor_ostrowski | oracle |" in report and "| ibvs | none |" in report
    assert (out / "compare.png").exists() and (out / "ibvs" / "trials.csv").exists()


def test_readme_lists_compare_under_using_it():
    text = open(os.path.join(ROOT, "README.md")).read()
    using = text.split("## Using it", 1)[1].split("\n## ", 1)[0]
    assert "jvs compare configs/compare_laws.yaml" in using and "jvs run --from-sweep" in using


# --------------------------------------------------------------------------- 4: gradients


def test_make_trial_takes_a_traced_a_est():
    a = jnp.asarray([[500.0, 0.0, 320.0], [0.0, 500.0, 240.0], [0.0, 0.0, 1.0]], jnp.float32)

    def f(s):
        trial = loop.make_trial(a_est=a.at[0, 0].multiply(s), start_trans=(0.01, 0.0, 0.0))
        return jnp.sum(trial.calibration.a_est)

    assert float(jax.grad(f)(jnp.float32(1.0))) == 500.0
    with pytest.raises(ValueError, match="positive focal lengths"):  # concrete values are still checked
        loop.make_trial(a_est=a.at[0, 0].set(-1.0))


def test_a_gradient_through_the_early_exit_says_why_it_cannot():
    from jvs.plants.kinematic import KinematicPlant

    scene = loop.default_scene(jnp.float32)
    lp = loop.Loop(estimator="oracle", horizon=loop.Horizon(max_steps=2), rollout=loop.EarlyExit())

    def f(s):
        trial = loop.make_trial(a_est=scene.camera.a.at[0, 0].multiply(s), start_trans=(0.01, 0.0, 0.0))
        return loop.run_trial(KinematicPlant(), scene, trial, lp).trans_err_mm

    with pytest.raises(ValueError, match="while_loop"):
        jax.grad(f)(jnp.float32(1.0))


# --------------------------------------------------------------------------- 7: the smaller traps


def _err(data, command="run") -> str:
    with pytest.raises(cfgmod.ConfigError) as info:
        cfgmod.from_dict(data, command=command)
    return str(info.value)


def test_a_misspelled_key_gets_a_suggestion_and_only_the_command_s_sections():
    assert "did you mean 'n_trials'?" in _err({"sweep": {"n_trial": 3}}, "sweep")
    msg = _err({"loooop": {}}, "run")
    assert msg.startswith("loooop: unknown key (did you mean 'loop'?") and "sweep" not in msg
    assert "did you mean 'k_omega'?" in _err({"control": {"k_omga": 1.0}})


def test_duplicate_yaml_keys_are_refused(tmp_path):
    path = tmp_path / "dup.yaml"
    path.write_text("loop:\n  estimator: oracle\n  estimator: vanishing\n")
    with pytest.raises(cfgmod.ConfigError, match="duplicate key 'estimator'.*line 3") as info:
        cfgmod.read_yaml(str(path))
    assert "\n" not in str(info.value)


def test_yaml_1_1_booleans_are_refused(tmp_path):
    path = tmp_path / "b.yaml"
    path.write_text("output:\n  figures: yes\n")
    data = cfgmod.read_yaml(str(path))
    assert data["output"]["figures"] == "yes"  # a string, as YAML 1.2 reads it
    assert "must be true or false, got 'yes'" in _err(data)
    assert cfgmod.from_dict({"output": {"figures": False}}).output.figures is False


def test_home_is_expanded_in_output_dir():
    cfg = cfgmod.from_dict({"output": {"dir": "~/jvs_runs/a"}}, command="run")
    assert cfg.output.dir == os.path.join(os.path.expanduser("~"), "jvs_runs", "a")


def test_an_empty_grid_is_refused():
    assert _err({"sweep": {"grid": {}}}, "sweep").startswith("sweep.grid: an empty grid")


def test_starts_that_do_not_see_the_target_are_found_and_warned(tmp_path, capsys):
    cfg = cfgmod.from_dict({"trial": {"start_trans_m": [0.4, 0.0, 0.0]}}, command="run")
    setup = factory.build(cfg)
    assert factory.hidden_starts(setup, factory.build_trial(cfg, setup)).tolist() == [True]
    ok = cfgmod.from_dict({}, command="run")
    assert factory.hidden_starts(setup, factory.build_trial(ok, setup)).tolist() == [False]
    # `jvs run` says so before it runs, and the outcome says why; stdout is standard JSON
    path = tmp_path / "far.yaml"
    path.write_text(
        yaml.safe_dump(
            {"trial": {"start_trans_m": [0.4, 0.0, 0.0]}, "loop": {"estimator": "oracle", "horizon": {"max_steps": 2}}}
        )
    )
    assert cli.main(["run", str(path), "--out", str(tmp_path / "r"), "output.figures=false"]) == 0
    out = capsys.readouterr()
    assert "warning: trial: from the start the camera does not see every target corner" in out.err
    printed = json.loads(out.out.rsplit("wrote", 1)[0], parse_constant=lambda c: pytest.fail(f"non-JSON {c}"))
    assert printed["steps"] == 0 and printed["lyap_rate_max"] is None
    assert printed["outcome_message"].startswith("the camera at the start does not see")


def test_a_goal_image_the_tracker_loses_has_its_own_message(monkeypatch):
    import types

    image = factory.build(cfgmod.from_dict({"camera": {"mode": "image"}}))
    ideal = factory.build(cfgmod.from_dict({}))
    lost = types.SimpleNamespace(outcome=int(outcomes.FEATURE_LOST), steps=0)
    monkeypatch.setattr(run_study, "goal_image_valid", lambda setup, trial: False)
    assert "goal image" in run_study.why(image, None, lost, hidden=False)
    assert run_study.why(image, None, lost, hidden=True).startswith("the camera at the start")
    assert "goal image" not in run_study.why(ideal, None, lost, hidden=False)  # only image mode tracks it
    monkeypatch.setattr(run_study, "goal_image_valid", lambda setup, trial: True)
    assert "goal image" not in run_study.why(image, None, lost, hidden=False)
    later = types.SimpleNamespace(outcome=int(outcomes.FEATURE_LOST), steps=5)
    assert run_study.why(image, None, later, hidden=False) == outcomes.Outcome.FEATURE_LOST.message


def test_absurd_pixel_noise_is_warned(capsys):
    assert cfgmod.warnings_of(cfgmod.from_dict({"trial": {"noise_px": 0.5}}, command="run"), "run") == []
    (msg,) = cfgmod.warnings_of(cfgmod.from_dict({"trial": {"noise_px": 50.0}}, command="run"), "run")
    assert msg.startswith("trial.noise_px: σ = 50 px")
    sweep_cfg = cfgmod.from_dict({"sweep": {"distribution": {"noise_px": [0.0, 80.0]}}}, command="sweep")
    assert cfgmod.warnings_of(sweep_cfg, "sweep")[0].startswith("sweep.distribution.noise_px")


def test_numpy_integers_are_accepted_by_the_loop():
    assert loop.Horizon(max_steps=np.int64(10)).max_steps == 10
    assert type(loop.Horizon(max_steps=np.int64(10)).max_steps) is int


def test_the_sensitivity_box_asks_for_no_float64_without_x64(tmp_path):
    """With x64 off (a user's session) the box's half-widths in the search dtype do not warn."""
    code = (
        "import warnings; warnings.simplefilter('error')\n"
        "import jax.numpy as jnp, numpy as np\n"
        "from jvs.app import config as c\n"
        "from jvs.app.studies import sensitivity\n"
        "cfg = c.from_dict({'loop': {'horizon': {'max_steps': 5}}}, command='sensitivity')\n"
        "print(sensitivity.box_half_widths(cfg.worst_case, jnp.float32).dtype)\n"
    )
    res = subprocess.run([sys.executable, "-c", code], env=_env(str(tmp_path)), capture_output=True, text=True)
    assert res.returncode == 0 and res.stdout.strip() == "float64", res.stderr


# --------------------------------------------------------------------------- 7: figures


@pytest.fixture
def captured(monkeypatch):
    """The figures plotting would save, kept open for inspection."""
    figs = []

    def keep(fig, path):
        figs.append(fig)
        return path

    monkeypatch.setattr(plotting, "_save", keep)
    yield figs
    import matplotlib.pyplot as plt

    for f in figs:
        plt.close(f)


def _traj(n_steps=4, n=3):
    rng = np.random.default_rng(0)
    return dict(
        active=np.ones(n_steps, bool),
        corners=rng.uniform(0, 400, (n_steps, n, 2)),
        goal_corners=rng.uniform(0, 400, (n, 2)),
        tool_rot=np.tile(np.eye(3), (n_steps, 1, 1)),
        tool_trans=np.zeros((n_steps, 3)),
        goal_tool_rot=np.eye(3),
        goal_tool_trans=np.zeros(3),
        theta_est=np.full(n_steps, 0.01),
        d=np.linspace(5.0, 1.0, n_steps),
        twist=np.zeros((n_steps, 6)),
        lyapunov=np.linspace(1.0, 0.1, n_steps),
    )


def test_points_behind_the_camera_are_not_drawn(captured, tmp_path):
    traj = _traj()
    traj["corners_in_front"] = np.ones((4, 3), bool)
    traj["corners_in_front"][2:, 1] = False  # corner 1 behind the camera from step 2
    plotting.run_figures(traj, 0.04, str(tmp_path))
    ax = captured[0].axes[0]
    xs = [np.asarray(line.get_xdata(), float) for line in ax.lines if len(line.get_xdata()) == 4]  # the tracks
    assert len(xs) == 3 and np.isnan(xs[1][2:]).all() and np.isfinite(xs[1][:2]).all()
    assert np.isfinite(xs[0]).all() and np.isfinite(xs[2]).all()


def test_reproduce_sets_share_one_rotation_scale_and_legends_have_no_empty_entries(captured, tmp_path):
    from jvs.app import paper

    rng = np.random.default_rng(1)
    rows = [
        (ts, dict(rot_err_deg=rng.lognormal(i - 2.0, 0.5, 50), trans_err_mm=rng.lognormal(0, 0.5, 50),
                  outcome=np.zeros(50, int)))
        for i, ts in enumerate(paper.SETS)
    ]  # fmt: skip
    plotting.reproduce_figures(rows, str(tmp_path))
    rot_limits = {tuple(np.round(f.axes[0].get_xlim(), 9)) for f in captured}
    trans_limits = {tuple(np.round(f.axes[1].get_xlim(), 9)) for f in captured}
    assert len(captured) == 3 and len(rot_limits) == 1 and len(trans_limits) == 1
    for f in captured:
        for ax in f.axes:
            legend = ax.get_legend()
            texts = [t.get_text() for t in legend.get_texts()]
            assert not any("(0)" in t for t in texts), texts  # no group without trials
            assert all(h.get_visible() for h in legend.legend_handles), texts


def test_design_gain_ticks_do_not_overlap_and_axes_carry_units(captured, tmp_path):
    it = 20
    history = np.linspace(10.0, 5.0, it)
    for span in (1.3, 40.0):  # a narrow path (linear axes) and one over decades (log axes)
        log_gains = np.stack([np.log(np.linspace(2.0, 2.0 * span, it)), np.log(np.linspace(3e-4, 3e-4 * span, it))], 1)
        plotting.design_figure(history, log_gains, "pose_integral", str(tmp_path / "d.png"))
    for fig in captured:
        fig.canvas.draw()
        renderer = fig.canvas.get_renderer()
        ax = fig.axes[1]
        for axis in (ax.xaxis, ax.yaxis):
            boxes = [t.get_window_extent(renderer) for t in axis.get_ticklabels() if t.get_text() and t.get_visible()]
            assert len(boxes) >= 2
            for a, b in zip(boxes, boxes[1:]):
                assert not a.overlaps(b), [t.get_text() for t in axis.get_ticklabels()]
        assert "(w_r·° + w_t·mm)·s" in fig.axes[0].get_ylabel()  # the CVaR's unit
    per = {k: dict(grad=1.0, curvature=-1.0, box_half_width=0.1) for k in ("log_fx_scale", "r_tilde_x")}
    plotting.sensitivity_figure(per, "final_error", str(tmp_path / "s.png"))
    assert "(w_r·° + w_t·mm)" in captured[-1].axes[0].get_xlabel()
    assert not any("Â" in v for v in plotting.PARAM_LABELS.values())  # no symbol the page does not define


# --------------------------------------------------------------------------- 8: docs


DOCS = [os.path.join(ROOT, "README.md"), os.path.join(ROOT, "BENCHMARKS.md")] + sorted(
    glob.glob(os.path.join(ROOT, "docs", "*.md"))
)
NARRATION = re.compile(
    r"DESIGN\.md|\bsessions?\b|\bDeliver\b|\bissue \d+|\(issue|\bhelper\b|device tool|could not be (?:run|started|had)",
    re.IGNORECASE,
)


@pytest.mark.parametrize("path", DOCS, ids=os.path.basename)
def test_docs_describe_the_software_not_how_it_was_made(path):
    hits = [f"{i}: {line.strip()}" for i, line in enumerate(open(path), 1) if NARRATION.search(line)]
    assert not hits, hits


def test_robustness_limits_are_true():
    text = open(os.path.join(ROOT, "docs", "robustness.md")).read()
    limits = text.split("## Limits\n", 1)[1].split("\n## ", 1)[0]
    assert "early_exit" in limits and "noise_aware" in limits
    assert "scans all `max_steps` even after a trial stops" not in text
    assert loop.ROLLOUTS["early_exit"] is loop.EarlyExit and "noise_aware" in stopping.STOP_RULES


def test_readme_module_table_lists_every_module():
    text = open(os.path.join(ROOT, "README.md")).read()
    table = text.split("## What is in it", 1)[1].split("\n## ", 1)[0]
    listed = set()
    for package, rest in re.findall(r"^\| `jvs/([a-z_/]*)` \|([^\n]*)", table, flags=re.M):  # a row per package
        listed |= {f"{package}{m}" for m in re.findall(r"`([a-z_]+\.py)`", rest)}
    modules = {
        os.path.relpath(p, os.path.join(ROOT, "jvs")).replace(os.sep, "/")
        for p in glob.glob(os.path.join(ROOT, "jvs", "**", "*.py"), recursive=True)
    }
    missing = {m for m in modules if not m.endswith("__init__.py")} - listed
    assert not missing, sorted(missing)
