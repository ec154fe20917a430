"""jvs.cli.common: what every command shares: its progress lines, a config loaded from the file,
the command's flags and overrides (the command line wins), argument types, and the run folder an
error leaves empty removed."""

from __future__ import annotations

import argparse
import json
import os

import pytest

from jvs.app import config as cfgmod
from jvs.app import report
from jvs.cli import common


def _args(config, overrides=(), out=None):
    return argparse.Namespace(config=str(config), overrides=list(overrides), out=out)


def test_say_and_progress_write_to_stderr(capsys):
    common.say("sweep", "chunk 1/3")
    common.progress("run")("compiling")
    captured = capsys.readouterr()
    assert captured.out == "" and captured.err == "jvs sweep: chunk 1/3\njvs run: compiling\n"


def test_load_file_then_flags_then_overrides_then_out(tmp_path, capsys):
    cfg_file = tmp_path / "c.yaml"
    cfg_file.write_text("sweep: {n_trials: 10, seed: 3}\noutput: {dir: from_file}\n")
    args = _args(cfg_file, ["sweep.seed=5"], out=str(tmp_path / "out"))
    cfg = common.load(args, "sweep", ["sweep.n_trials=20", "sweep.seed=4"])
    assert cfg.sweep.n_trials == 20  # a flag over the file
    assert cfg.sweep.seed == 5  # an override over a flag
    assert cfg.output.dir == str(tmp_path / "out")  # --out over output.dir
    assert common.load(_args(cfg_file), "sweep").output.dir == "from_file"


def test_load_refuses_an_empty_file(tmp_path):
    empty = tmp_path / "empty.yaml"
    empty.write_text("# nothing\n")
    with pytest.raises(cfgmod.ConfigError) as e:
        common.load(_args(empty), "sweep")
    assert str(e.value).startswith(
        f"config: {empty} is empty; give the keys to change (`jvs config --for sweep` lists them)"
    )
    (tmp_path / "defaults.yaml").write_text("{}\n")
    assert common.load(_args(tmp_path / "defaults.yaml"), "sweep").sweep == cfgmod.SweepConfig()


def test_flag_overrides():
    args = argparse.Namespace(starts=4, objective=None, at=[0.0, 1.5, -2.0], anywhere="none")
    keys = {
        "starts": "worst_case.n_starts",
        "objective": "worst_case.objective",
        "at": "sensitivity.at",
        "anywhere": "worst_case.constraint",
        "missing": "x.y",
    }
    assert common.flag_overrides(args, keys) == [
        "worst_case.n_starts=4",
        "sensitivity.at=[0.0, 1.5, -2.0]",
        "worst_case.constraint=none",
    ]


def test_argument_types():
    assert common.non_negative_int("0") == 0 and common.non_negative_int("12") == 12
    assert common.positive(float)("0.5") == 0.5 and common.positive(int)("3") == 3
    assert common.floats("1,2.5,-3") == [1.0, 2.5, -3.0]
    for parse, text, message in (
        (common.non_negative_int, "-1", "must be ≥ 0, got -1"),
        (common.non_negative_int, "1.5", "expected an int, got '1.5'"),
        (common.positive(int), "0", "must be > 0, got 0"),
        (common.positive(float), "nan", "must be > 0, got nan"),
        (common.positive(float), "x", "expected a float, got 'x'"),
        (common.floats, "1,,2", "expected comma-separated numbers, got '1,,2'"),
    ):
        with pytest.raises(argparse.ArgumentTypeError, match=message):
            parse(text)


def test_config_args():
    p = argparse.ArgumentParser()
    common.config_args(p)
    a = p.parse_args(["c.yaml", "sweep.seed=1", "loop.horizon.max_steps=5", "--out", "o", "--force"])
    assert (a.config, a.overrides, a.out, a.force) == (
        "c.yaml",
        ["sweep.seed=1", "loop.horizon.max_steps=5"],
        "o",
        True,
    )
    optional = argparse.ArgumentParser()
    common.config_args(optional, required=False)
    assert optional.parse_args([]).config is None


def test_remove_unfinished_folder_keeps_folders_with_results(tmp_path, monkeypatch):
    monkeypatch.setattr(common, "_STARTED", [])
    only_config, empty_chunks, with_result, with_chunk = (str(tmp_path / n) for n in ("a", "b", "c", "d"))
    for d in (only_config, empty_chunks, with_result, with_chunk):
        os.makedirs(d)
        open(os.path.join(d, "config.yaml"), "w").close()
        assert common.started(d) == d
    os.makedirs(os.path.join(empty_chunks, "chunks"))
    open(os.path.join(with_result, "summary.json"), "w").close()
    os.makedirs(os.path.join(with_chunk, "chunks"))
    open(os.path.join(with_chunk, "chunks", "chunk_00000.npz"), "w").close()
    common.started(str(tmp_path / "never_made"))  # a folder that is not there: nothing to do
    common.remove_unfinished_folder()
    assert not os.path.exists(only_config) and not os.path.exists(empty_chunks)
    assert os.path.exists(with_result) and os.path.exists(with_chunk)


def test_finish_writes_the_report_and_prints(tmp_path, capsys):
    out = str(tmp_path / "run")
    rep = report.Report(command="run", summary={"steps": 3}, markdown="# done\n")
    assert common.finish(rep, out, "headline") == 0
    assert capsys.readouterr().out == f"headline\nwrote {out}\n"
    with open(os.path.join(out, "summary.json")) as f:
        assert json.load(f) == {"steps": 3}
    assert open(os.path.join(out, "report.md")).read() == "# done\n"
