"""jvs.app.studies.certify.schema: the certify study's sections (defaults, refusals naming the
dotted key and the value), the study read back from what it writes, overrides, the run folder."""

from __future__ import annotations

import os

import numpy as np
import pytest
import yaml

from jvs.app.studies.certify import schema as cs

DATA = os.path.join(os.path.dirname(__file__), "data")
BASE = dict(
    camera=dict(file="opencv_camera.yml"),
    hand_eye=dict(file="hand_eye.yaml"),
    target=dict(kind="square", side_m=0.12, distance_m=0.4),
)


def _refused(make, message: str):
    with pytest.raises(cs.StudyError) as e:
        make()
    assert str(e.value).startswith(message), str(e.value)


def test_candidates_are_the_recipes_then_the_other_laws():
    from jvs.control import laws
    from jvs.loop import recipes

    names = cs.candidates()
    assert names[: len(recipes.RECIPES)] == tuple(recipes.RECIPES)
    assert set(names) == set(recipes.RECIPES) | set(laws.LAWS) and len(set(names)) == len(names)
    assert set(cs.DEFAULT_LAWS) <= set(names)


def test_check_names():
    assert cs.check_names("study.laws", ["ibvs", "paper"]) == ("ibvs", "paper")
    _refused(lambda: cs.check_names("study.laws", []), "study.laws: must be a non-empty list of recipe or law names")
    _refused(lambda: cs.check_names("study.laws", "ibvs"), "study.laws: must be a non-empty list")
    _refused(
        lambda: cs.check_names("worst_case.laws", ["ibsv"]),
        "worst_case.laws: 'ibsv' is neither a recipe nor a law (did you mean 'ibvs'?); known: ",
    )
    _refused(
        lambda: cs.check_names("study.laws", ["pbvs", "ibvs", "pbvs"]),
        "study.laws: 'pbvs' is named 2 times; name each recipe or law once",
    )


def test_study_section_normalises_ranges_and_scales():
    s = cs.StudySection(start_rot_deg=[1, 5], scales=[4, 0.5, 1], laws=["ibvs"])
    assert s.start_rot_deg == (1.0, 5.0) and isinstance(s.start_rot_deg[0], float)
    assert s.scales == (0.5, 1.0, 4.0)  # sorted
    assert s.laws == ("ibvs",)


@pytest.mark.parametrize(
    "kwargs, message",
    [
        (dict(draws=0), "study.draws: must be an integer ≥ 1, got 0"),
        (dict(draws=True), "study.draws: must be an integer ≥ 1, got True"),
        (dict(draws=1_000_000), "study.draws: must be < 1000000, got 1000000"),
        (dict(scale_draws=2.0), "study.scale_draws: must be an integer ≥ 1, got 2.0"),
        (dict(seed=2000), "study.seed: must be an integer in [0, 2000), got 2000"),
        (dict(noise_px=-0.1), "study.noise_px: must be a number ≥ 0, got -0.1"),
        (dict(tolerance_mm=0), "study.tolerance_mm: must be a number > 0, got 0"),
        (dict(dt=float("inf")), "study.dt: must be a number > 0, got inf"),
        (
            dict(start_rot_deg=[5, 1]),
            "study.start_rot_deg: must be a range [low, high] with 0 ≤ low ≤ high, got [5, 1]",
        ),
        (dict(start_rot_deg=[5, 95]), "study.start_rot_deg: must be at most 90.0, got [5, 95]"),
        (dict(start_trans_mm=[10]), "study.start_trans_mm: must be a range [low, high]"),
        (dict(scales=[1, 0]), "study.scales: must be a list of numbers > 0, got [1, 0]"),
        (dict(scales=[]), "study.scales: must be a list of numbers > 0, got []"),
        (dict(dtype="float16"), "study.dtype: must be float32 or float64, got 'float16'"),
        (dict(laws=["paper", "parer"]), "study.laws: 'parer' is neither a recipe nor a law (did you mean 'paper'?)"),
    ],
)
def test_study_section_refusals(kwargs, message):
    _refused(lambda: cs.StudySection(**kwargs), message)


@pytest.mark.parametrize(
    "make, message",
    [
        (lambda: cs.WorstCaseSection(k_sigma=0), "worst_case.k_sigma: must be a number > 0, got 0"),
        (
            lambda: cs.WorstCaseSection(laws="worst"),
            "worst_case.laws: must be best, all, none or a list of recipe or law names",
        ),
        (lambda: cs.WorstCaseSection(starts=0), "worst_case.starts: must be an integer ≥ 1, got 0"),
        (lambda: cs.WorstCaseSection(horizon=1.5), "worst_case.horizon: must be an integer ≥ 1, got 1.5"),
        (lambda: cs.WorstCaseSection(learning_rate=-1.0), "worst_case.learning_rate: must be a number > 0, got -1.0"),
        (lambda: cs.RequiredSection(laws="all"), "required.laws: must be best or none, got 'all'"),
        (
            lambda: cs.RequiredSection(draws=380),
            "required.draws: must be an integer ≥ 381 (fewer draws cannot certify 99 % even with no failure), got 380",
        ),
        (
            lambda: cs.RequiredSection(resolution=1.0),
            "required.resolution: must be a number > 1 (the bracket's ratio), got 1.0",
        ),
        (
            lambda: cs.RequiredSection(range=(2.0, 16.0)),
            "required.range: must be [low, high] with 0 < low ≤ 1 ≤ high, got (2.0, 16.0)",
        ),
        (
            lambda: cs.PlantSection(kind="robot"),
            "plant.kind: must be one of ['kinematic', 'arm', 'mjx_arm', 'mjcf'], got 'robot'",
        ),
        (lambda: cs.PlantSection(arm="kuka"), "plant.arm: must be one of ['puma560', 'ur5e'], got 'kuka'"),
        (lambda: cs.PlantSection(physics_dt=0), "plant.physics_dt: must be > 0, got 0"),
        (
            lambda: cs.PlantSection(kind="arm", tool="tcp"),
            "plant.tool: is read with kind mjcf only (kind is 'arm'); remove it",
        ),
        (
            lambda: cs.PlantSection(kind="mjcf", file="panda.xml", tool="tcp"),
            "plant.joints: kind mjcf needs the list of joint names",
        ),
    ],
)
def test_other_section_refusals(make, message):
    _refused(make, message)


def test_worst_case_and_required_sections_accept_their_spellings():
    assert cs.WorstCaseSection(laws=["ibvs", "paper"]).laws == ("ibvs", "paper")
    assert cs.RequiredSection(range=[0.5, 2]).range == (0.5, 2.0)
    p = cs.PlantSection(kind="mjcf", file="panda.xml", tool="tcp", joints=["a", "b"] * 3 + ["c"], qd_max_deg_s=100)
    assert isinstance(p.joints, tuple)  # a list as the config reader's tuple
    assert p.config(tool_offset=(0, 0, 0.1, 0, 0, 0)).tool_offset == (0, 0, 0.1, 0, 0, 0)


def test_study_from_dict_reads_the_files_and_sections():
    s = cs.study_from_dict(
        dict(BASE, study=dict(draws=50, laws=["ibvs"]), output=dict(dir="out")), DATA, source="x.yaml"
    )
    assert s.camera.source == os.path.join(DATA, "opencv_camera.yml")  # relative to base_dir
    assert s.camera.uncertainty  # the file states the camera's σ
    assert s.hand_eye.uncertainty == ("rotation_std_deg", "translation_std_mm")
    assert s.study.draws == 50 and s.study.laws == ("ibvs",) and s.study.seed == 0
    assert s.target == dict(kind="square", side_m=0.12, distance_m=0.4)
    assert s.source == "x.yaml" and s.output.dir == "out"
    assert cs.study_from_dict(dict(BASE, target=dict(kind="paper")), DATA).target["distance_m"] == 0.5


@pytest.mark.parametrize(
    "change, message",
    [
        (dict(studdy={}), "studdy: unknown section (did you mean 'study'? known: camera, hand_eye, target, "),
        (dict(study=dict(drawz=5)), "study.drawz: unknown key (did you mean 'draws'? known: "),
        (dict(study=[1]), "study: must be a mapping, got [1]"),
        (
            dict(camera=dict(file="opencv_camera.yml", sigma=1)),
            "camera.sigma: unknown key (known: covariance_px2, file, std_px)",
        ),
        (
            dict(camera=dict(file="ros_camera_info.yaml")),
            "camera.std_px: missing: ros_camera_info.yaml states no uncertainty",
        ),
        (dict(camera={}), "camera.file: missing: the camera calibration file"),
        (dict(hand_eye=None), "hand_eye: missing: the camera in the tool frame"),
        (dict(target=dict(kind="square", distance_m=-1)), "target.distance_m: must be a number > 0, got -1"),
        (dict(target=dict(kind="cube")), "target: kind: expected one of"),
    ],
)
def test_study_from_dict_refusals(change, message):
    _refused(lambda: cs.study_from_dict(dict(BASE, **change), DATA), message)


def test_top_level_must_be_a_mapping():
    _refused(lambda: cs.study_from_dict([1, 2], DATA), "config must be a mapping at the top level, got list")


def _same_study(a: cs.Study, b: cs.Study) -> None:
    np.testing.assert_allclose(a.camera.a, b.camera.a)
    np.testing.assert_allclose(a.camera.cov, b.camera.cov)
    np.testing.assert_allclose(a.hand_eye.matrix(), b.hand_eye.matrix(), atol=1e-15)
    np.testing.assert_allclose(a.hand_eye.rot_std_rad, b.hand_eye.rot_std_rad)
    np.testing.assert_allclose(a.hand_eye.trans_std_m, b.hand_eye.trans_std_m)
    for name in ("target", "plant", "study", "worst_case", "required", "output"):
        assert getattr(a, name) == getattr(b, name), name


def test_study_dict_reads_back_as_the_same_study(tmp_path):
    cov = [[4.0, 1.0, 0, 0], [1.0, 4.0, 0, 0], [0, 0, 1.0, 0], [0, 0, 0, 1.0]]
    data = dict(BASE, camera=dict(file="opencv_camera.yml", covariance_px2=cov), study=dict(draws=40, scales=[2, 1]))
    s = cs.study_from_dict(data, DATA)
    d = cs.study_dict(s)
    assert d["command"] == "certify" and d["camera"]["covariance_px2"] == cov  # correlated: the whole covariance
    assert d["study"]["scales"] == [1.0, 2.0] and d["study"]["draws"] == 40
    text = yaml.safe_dump(d)  # plain data: a config.yaml
    again = cs.study_from_dict(yaml.safe_load(text), str(tmp_path))  # absolute file paths: any base_dir
    _same_study(s, again)
    plain = cs.study_from_dict(BASE, DATA)
    assert "std_px" in cs.study_dict(plain)["camera"]  # uncorrelated: the standard deviations


def test_load_study_with_overrides(tmp_path):
    p = tmp_path / "study.yaml"
    data = dict(
        BASE,
        camera=dict(file=os.path.join(DATA, "opencv_camera.yml")),
        hand_eye=dict(file=os.path.join(DATA, "hand_eye.yaml")),
    )
    p.write_text(yaml.safe_dump(data))
    s = cs.load_study(str(p), ["study.draws=200", "worst_case.laws=none", "required.range=[0.5, 4]"])
    assert (s.study.draws, s.worst_case.laws, s.required.range, s.source) == (200, "none", (0.5, 4.0), str(p))
    _refused(
        lambda: cs.load_study(str(p), ["target.kind.sub=1"]),
        "target.kind.sub: cannot set a sub-key of 'kind', which is not a mapping",
    )
    _refused(lambda: cs.load_study(str(p), ["study.draws"]), "")  # not KEY=VALUE: the config's own message


def test_prepare_out_refuses_a_folder_of_another_study(tmp_path):
    out = str(tmp_path / "run")
    s = cs.study_from_dict(dict(BASE, output=dict(dir=out)), DATA)
    assert cs.prepare_out(s, force=False) == out and os.path.isdir(out)
    config = os.path.join(out, "config.yaml")
    with open(config, "w") as f:
        yaml.safe_dump(cs.study_dict(s), f)
    open(os.path.join(out, "kept.txt"), "w").close()
    assert cs.prepare_out(s, force=False) == out  # the same study: its files replaced, the rest kept
    assert os.listdir(out) == ["kept.txt"]
    with open(config, "w") as f:
        yaml.safe_dump(cs.study_dict(s), f)
    other = cs.study_from_dict(dict(BASE, study=dict(draws=99), output=dict(dir=out)), DATA)
    _refused(
        lambda: cs.prepare_out(other, force=False),
        f"output.dir: {out!r} holds a `jvs certify` run whose config differs at study.draws",
    )
    assert cs.prepare_out(other, force=True) == out and not os.listdir(out)  # --force: the other run goes
