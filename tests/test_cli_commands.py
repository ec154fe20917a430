"""The thin command modules of jvs.cli (run, sweep, compare, worst_case, sensitivity, design,
certify, config, __main__): each option is a shorthand for one config key, bad arguments are
refused before anything runs, ``jvs config`` prints the resolved config."""

from __future__ import annotations

import argparse
import subprocess
import sys

import pytest
import yaml

from jvs.app import config as cfgmod
from jvs.cli import certify, common, compare, design, sensitivity, sweep, worst_case
from jvs.cli import config as config_cmd
from jvs.cli import run as run_cmd


def _parse(module, argv):
    p = argparse.ArgumentParser()
    module.add_arguments(p)
    return p.parse_args(argv)


def _config(module, command, argv, tmp_path):
    f = tmp_path / "c.yaml"
    f.write_text("{}\n")
    args = _parse(module, [str(f), *argv])
    return common.load(args, command, common.flag_overrides(args, module.FLAGS))


def test_worst_case_options_are_config_keys(tmp_path):
    argv = [
        "--starts",
        "3",
        "--iterations",
        "7",
        "--learning-rate",
        "0.02",
        "--objective",
        "pose_integral",
        "--anywhere",
    ]
    wc = _config(worst_case, "worst-case", argv, tmp_path).worst_case
    assert (wc.n_starts, wc.iterations, wc.learning_rate, wc.objective, wc.constraint) == (
        3,
        7,
        0.02,
        "pose_integral",
        "none",
    )
    default = _config(worst_case, "worst-case", [], tmp_path).worst_case
    assert default == cfgmod.Config().worst_case  # no option: the config's values


def test_sensitivity_options_are_config_keys(tmp_path):
    argv = [
        "--at",
        "0,0,0,0,0,0.01,0,0,0,0",
        "--box",
        "0.5",
        "--grid",
        "r_tilde_x,log_fx_scale",
        "--points",
        "3",
        "--grid-scale",
        "2",
    ]
    s = _config(sensitivity, "sensitivity", argv, tmp_path).sensitivity
    assert s.at == (0.0, 0.0, 0.0, 0.0, 0.0, 0.01, 0.0, 0.0, 0.0, 0.0)
    assert (s.box, s.grid, s.points, s.grid_scale) == (0.5, ("r_tilde_x", "log_fx_scale"), 3, 2.0)


def test_design_options_are_config_keys(tmp_path):
    argv = [
        "--train",
        "8",
        "--test",
        "16",
        "--iterations",
        "4",
        "--alpha",
        "0.5",
        "--learning-rate",
        "0.2",
        "--scale",
        "0.25",
        "--objective",
        "pose_integral",
    ]
    cfg = _config(design, "design", argv, tmp_path)
    d = cfg.design
    assert (d.train, d.test, d.iterations, d.alpha, d.learning_rate, d.scale) == (8, 16, 4, 0.5, 0.2, 0.25)
    assert cfg.worst_case.objective == "pose_integral"


def test_compare_options_are_config_keys(tmp_path):
    c = _config(compare, "compare", ["--laws", "ibvs,pbvs", "--estimators", "pbvs=vanishing_f"], tmp_path).compare
    assert c.laws == ("ibvs", "pbvs") and c.estimators == ("pbvs=vanishing_f",)


def test_every_flag_names_a_key_the_command_reads():
    for module, command in (
        (worst_case, "worst-case"),
        (sensitivity, "sensitivity"),
        (design, "design"),
        (compare, "compare"),
    ):
        for key in module.FLAGS.values():
            section = key.split(".")[0]
            assert section in cfgmod.USES[command], (command, key)


@pytest.mark.parametrize(
    "module, argv",
    [
        (worst_case, ["c.yaml", "--starts", "0"]),
        (worst_case, ["c.yaml", "--learning-rate", "-1"]),
        (design, ["c.yaml", "--train", "x"]),
        (sensitivity, ["c.yaml", "--at", "1,a"]),
        (sensitivity, ["c.yaml", "--points", "0"]),
        (run_cmd, ["--trial", "-2"]),
    ],
)
def test_bad_option_values_stop_the_parser(module, argv):
    with pytest.raises(SystemExit) as e:
        _parse(module, argv)
    assert e.value.code == 2


def test_run_refuses_inconsistent_arguments(tmp_path):
    with pytest.raises(cfgmod.ConfigError, match="config: give a YAML config file, or --from-sweep DIR --trial I"):
        run_cmd.run(_parse(run_cmd, []))
    with pytest.raises(cfgmod.ConfigError, match="--trial: names a trial of --from-sweep DIR; give --from-sweep too"):
        run_cmd.run(_parse(run_cmd, ["c.yaml", "--trial", "3"]))
    with pytest.raises(
        cfgmod.ConfigError, match=r"config: 'c.yaml' given with --from-sweep \(the sweep's config is used\)"
    ):
        run_cmd.run(_parse(run_cmd, ["c.yaml", "--from-sweep", str(tmp_path)]))


def test_sweep_force_is_refused_with_several_processes(monkeypatch):
    monkeypatch.setenv("JVS_COORDINATOR", "localhost:1234")
    monkeypatch.setenv("JVS_NUM_PROCESSES", "2")
    p = argparse.ArgumentParser()
    sweep.add_arguments(p)
    with pytest.raises(
        cfgmod.ConfigError, match="--force: several processes share one run folder; empty it first instead"
    ):
        sweep.run(p.parse_args(["c.yaml", "--force"]))


def test_certify_reports_a_bad_study_in_one_line(tmp_path, capsys):
    study = tmp_path / "study.yaml"
    study.write_text("camera: {file: nowhere.yml}\nhand_eye: identity\n")
    args = _parse(certify, [str(study), "--draws", "5"])
    assert certify.run(args) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("jvs certify: error: ") and "nowhere.yml: file not found" in err[0]
    args = _parse(certify, [str(study), "--laws", "ibvs,ibsv"])  # an option is a key of the study too
    tmp_camera = tmp_path / "cam.yaml"
    tmp_camera.write_text(
        "K: [[500, 0, 320], [0, 500, 240], [0, 0, 1]]\nimage_size: [640, 480]\ncamera_matrix_std_dev: [1, 1, 1, 1]\n"
    )
    study.write_text(f"camera: {{file: {tmp_camera}}}\nhand_eye: identity\n")
    assert certify.run(args) == 2
    assert "study.laws: 'ibsv' is neither a recipe nor a law (did you mean 'ibvs'?)" in capsys.readouterr().err


def test_config_prints_the_resolved_config(tmp_path, capsys):
    assert (
        config_cmd.run(_parse(config_cmd, ["sweep.n_trials=7", "--for", "sweep"])) == 0
    )  # an override in place of the file
    printed = yaml.safe_load(capsys.readouterr().out)
    assert printed["command"] == "sweep" and printed["sweep"]["n_trials"] == 7
    assert "trial" not in printed  # only the sections the command reads
    f = tmp_path / "c.yaml"
    f.write_text("loop: {horizon: {max_steps: 33}}\n")
    assert config_cmd.run(_parse(config_cmd, [str(f)])) == 0
    run = yaml.safe_load(capsys.readouterr().out)
    assert run["command"] == "run" and run["loop"]["horizon"]["max_steps"] == 33
    assert run["control"] == {"k_omega": 2.0, "k_v": 3e-4, "literal": False}  # every default spelled out
    with pytest.raises(cfgmod.ConfigError, match="config: a certify study names its calibration files"):
        config_cmd.run(_parse(config_cmd, ["--for", "certify"]))


def test_python_m_jvs_cli_is_the_jvs_command():
    r = subprocess.run([sys.executable, "-m", "jvs.cli", "--version"], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0 and r.stdout.startswith("jvs "), (r.stdout, r.stderr)


def test_the_command_ends_after_its_threads_exit_handlers_and_output(tmp_path):
    """entry() skips the interpreter's teardown but not what comes before it: a thread that is not
    a daemon is waited for, every atexit handler runs, all the output arrives, the status is kept."""
    marks = tmp_path / "marks.txt"
    script = f"""
import atexit, sys, threading, time
from jvs import cli
def late():
    time.sleep(0.3)
    open({str(marks)!r}, "a").write("thread\\n")
atexit.register(lambda: open({str(marks)!r}, "a").write("atexit\\n"))
threading.Thread(target=late).start()
sys.argv = ["jvs"] + sys.argv[1:]
cli.entry()
"""
    r = subprocess.run(
        [sys.executable, "-c", script, "config", "--for", "sweep"], capture_output=True, text=True, timeout=300
    )
    assert r.returncode == 0, r.stderr
    assert yaml.safe_load(r.stdout)["command"] == "sweep"  # the whole config, flushed
    assert marks.read_text() == "thread\natexit\n"
    bad = subprocess.run(
        [sys.executable, "-c", script, "config", str(tmp_path / "missing.yaml")],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert bad.returncode == 2 and "jvs config: error:" in bad.stderr


def test_import_of_jvs_cli_leaves_matplotlib_and_scipy_unimported():
    """The figures' and the report's heavier modules load where they are used (a sweep imports them
    while its trials run), not when the command starts."""
    code = "import sys, jvs.cli; print(sorted(m for m in ('matplotlib', 'scipy', 'mujoco') if m in sys.modules))"
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0 and r.stdout.strip() == "[]", (r.stdout, r.stderr)
