"""jvs.app.studies.reproduce and jvs.cli.reproduce: the config of ``jvs reproduce`` (the paper's
settings first, then the file, then the flags: a flag wins over the file's key) and its table."""

from __future__ import annotations

import argparse

import pytest

from jvs.app import config as cfgmod
from jvs.app import paper, report
from jvs.app.studies import reproduce as study
from jvs.cli import reproduce as command
from jvs.loop import Refill, recipes


def test_the_paper_settings_by_default():
    cfg = study.reproduce_config()
    assert cfg.loop == recipes.recipe("paper", rollout=Refill())  # each set runs as a queue
    assert cfg.trial.noise_px == paper.NOISE_PX
    assert (cfg.plant.kind, cfg.output.dir, cfg.reproduce.trials) == ("arm", "runs/reproduce", 1000)


def test_without_the_paper_settings_the_loop_is_the_config_default():
    cfg = study.reproduce_config(paper_settings=False)
    assert cfg.loop.estimator == cfgmod.Config().loop.estimator and cfg.loop.max_steps == 600
    assert cfg.trial.noise_px == 0.0 and cfg.loop.rollout == Refill()


def test_flags_win_over_the_file(tmp_path):
    f = tmp_path / "r.yaml"
    f.write_text("plant: {kind: arm}\nreproduce: {trials: 7}\ntrial: {seed: 2}\noutput: {dir: from_file}\n")
    cfg = study.reproduce_config(config=str(f), plant="kinematic", max_steps=80, out="o", overrides=["trial.seed=3"])
    assert (cfg.plant.kind, cfg.loop.max_steps, cfg.output.dir) == ("kinematic", 80, "o")
    assert cfg.reproduce.trials == 7  # the file's, no flag given
    assert cfg.trial.seed == 3  # an override over the file
    assert cfg.loop.stop == recipes.RECIPES["paper"].stop  # the paper's rule under the file


def test_a_recipe_flag_names_the_loop_even_over_the_file(tmp_path):
    f = tmp_path / "r.yaml"
    f.write_text("loop: {preset: paper, horizon: {max_steps: 50}}\n")
    cfg = study.reproduce_config(config=str(f), handover=True)
    assert cfg.loop.law == recipes.RECIPES["handover"].law and cfg.loop.max_steps == 50
    with pytest.raises(cfgmod.ConfigError, match="--modern, --handover: give one of them"):
        study.reproduce_config(modern=True, handover=True)


def test_the_command_line_is_the_config():
    p = argparse.ArgumentParser()
    command.add_arguments(p)
    args = p.parse_args(
        ["--plant", "kinematic", "--trials", "0", "--max-steps", "40", "--no-paper-settings", "trial.seed=9"]
    )
    cfg = command.config_of(args)
    assert (cfg.plant.kind, cfg.reproduce.trials, cfg.loop.max_steps, cfg.trial.seed) == ("kinematic", 0, 40, 9)
    assert cfg.trial.noise_px == 0.0  # not the paper's: --no-paper-settings
    assert command.config_of(p.parse_args(["--modern"])).loop == recipes.recipe("modern", rollout=Refill())
    for bad in (["--trials", "-1"], ["--max-steps", "0"], ["--plant", "robot"]):
        with pytest.raises(SystemExit):
            p.parse_args(bad)


def _summary(n, rot, trans):
    return dict(
        n=n,
        mean_rot_deg=rot,
        mean_trans_mm=trans,
        median_rot_deg=rot / 2,
        median_trans_mm=trans / 2,
        outcomes={"converged": n},
    )


def test_table_puts_the_papers_numbers_beside_ours():
    summary = {
        ts.name: dict(paper_size=_summary(ts.n_trials, 0.25 * (i + 1), 2.0), large=None)
        for i, ts in enumerate(paper.SETS)
    }
    summary[paper.SETS[0].name]["large"] = _summary(100, 0.4, 3.25)
    lines = study.table(report.Report(command="reproduce", summary=summary)).splitlines()
    assert len(lines) == 2 + len(paper.SETS)
    first = lines[2]
    ts = paper.SETS[0]
    assert first.startswith(f"| {ts.name} | {ts.paper_mean[0]:.2f} / {ts.paper_mean[1]:.1f} | ")
    assert f"| 0.25 / 2.0 (n={ts.n_trials}) | 0.12 / 1.0 | 0.40 / 3.2 (n=100) | 0.20 / 1.6 | converged 100 |" in first
    assert lines[3].endswith("| — | — | — |")  # no large run of set 2
