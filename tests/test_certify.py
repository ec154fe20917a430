"""``jvs certify`` on a tiny budget (16 draws, IBVS, short horizon): its shares against a direct
``loop.run_batch`` of the same draws, Theorem 1's share, the scale sweep, the worst-case replay,
the run folder and the command.

One certificate is computed per module; the command test runs the same study, so it reuses every
compilation (the rollouts, the search and the replay are jitted at module level in jvs.app.studies.certify's modules).
"""

from __future__ import annotations

import dataclasses
import json
import math
import os

import jax
import jax.numpy as jnp
import numpy as np
import pytest
import yaml

from jvs import cli, loop, outcomes
from jvs.app import calibfiles, config, report
from jvs.app.studies import certify
from jvs.app.studies.certify import loops, page, run
from jvs.control import laws as control
from jvs.control import stability
from jvs.geometry import camera as cam
from jvs.geometry import lens, lie
from jvs.plants.kinematic import KinematicPlant

DATA = os.path.join(os.path.dirname(__file__), "data")
N = 16
SEED = 3
STUDY = dict(
    camera=dict(file="opencv_camera.yml"),
    hand_eye=dict(file="hand_eye.yaml"),
    target=dict(kind="square", side_m=0.12, distance_m=0.4),
    study=dict(
        laws=["ibvs", "paper"],
        draws=N,
        seed=SEED,
        noise_px=0.0,
        max_steps=150,
        scales=[1.0, 16.0],
        scale_draws=N,
        block_size=N,
    ),
    worst_case=dict(laws="best", starts=2, iterations=2, horizon=20),
)


PROGRESS: list[str] = []  # the progress lines of the module's certificate


@pytest.fixture(scope="module")
def made(tmp_path_factory):
    out = str(tmp_path_factory.mktemp("certify"))
    study = certify.study_from_dict(dict(STUDY, output=dict(dir=out)), DATA)
    report = certify.certify(study, progress=PROGRESS.append)
    report.write(out)
    return study, report, out


def wilson_reference(k, n, z=1.959963984540054):
    """The Wilson score interval, written from its definition (the roots in p of
    (k/n − p)² = z² p (1 − p) / n)."""
    a = 1 + z * z / n
    b = -(2 * k / n + z * z / n)
    c = (k / n) ** 2
    disc = math.sqrt(max(b * b - 4 * a * c, 0.0))
    return (-b - disc) / (2 * a), (-b + disc) / (2 * a)


def test_share_against_direct_run_batch(made):
    """Every draw rerun on its own through loop.run_batch (its true camera and lens in the scene,
    the nominal belief, intrinsics and lens, in the trial) gives the certificate's outcomes,
    errors and so its shares."""
    study, rep, _ = made
    draws = calibfiles.draw_calibrations(study.camera, study.hand_eye, N, seed=SEED)
    np.testing.assert_array_equal(rep.arrays["draws.npz"]["d_intrinsics"], draws.d_intrinsics)
    np.testing.assert_array_equal(rep.arrays["draws.npz"]["d_rot"], draws.d_rot)
    ll = loops.loop_for("ibvs", 0.0, 150, 0.04, 4, True, 20)
    dt = jnp.float32
    target = calibfiles.target_from_spec(study.target, dtype=dt)
    goal = lie.Pose(jnp.eye(3, dtype=dt), jnp.array([0.0, 0.0, -0.4], dt))
    z_goal = np.full(4, 0.4)  # the square's corners lie in the plane the goal camera faces
    gains = dataclasses.replace(control.LAWS["ibvs"].default_gains(dt), depth="desired", z_goal=jnp.asarray(z_goal, dt))
    names = study.camera.lens_names()  # the file's plumb_bob lens, with its uncertainty
    assert names and np.all(np.std(rep.arrays["draws.npz"]["d_distortion"], axis=0) > 0)
    np.testing.assert_array_equal(rep.arrays["draws.npz"]["d_distortion"], draws.d_distortion)
    believed = jax.tree.map(lambda k: k[None], lens.from_coefficients(study.camera.distortion, dtype=dt))
    run = jax.jit(loop.run_batch)
    got = {k: [] for k in ("outcome", "steps", "rot_err_deg", "trans_err_mm")}
    for i in range(N):
        true_lens = lens.Lens(**{k: jnp.asarray(draws.distortion[i, j], dt) for j, k in enumerate(names)})
        scene = loop.Scene(cam.Camera(jnp.asarray(draws.a_true[i], dt), 640, 480, lens=true_lens), target, goal)
        trial = loop.Trial(
            calibration=cam.Calibration(
                jnp.asarray(study.camera.a, dt)[None],
                jnp.asarray(draws.r_tilde[i], dt)[None],
                jnp.asarray(draws.t_tilde[i], dt)[None],
            ),
            start=lie.Pose(
                lie.so3_exp(jnp.asarray(rep.arrays["draws.npz"]["start_rotvec"][i], dt))[None],
                jnp.asarray(rep.arrays["draws.npz"]["start_trans"][i], dt)[None],
            ),
            noise_px=jnp.zeros((1,), dt),
            key=jax.random.PRNGKey(1_000_000 * SEED + i)[None],
            gains=jax.tree.map(lambda g: g[None], gains),
            lens_est=believed,
        )
        res = run(KinematicPlant(), scene, trial, ll.loop)
        for k in got:
            got[k].append(np.asarray(getattr(res, k))[0])
    got = {k: np.asarray(v) for k, v in got.items()}
    np.testing.assert_array_equal(got["outcome"], rep.arrays["draws.npz"]["ibvs.outcome"])
    np.testing.assert_array_equal(got["steps"], rep.arrays["draws.npz"]["ibvs.steps"])
    np.testing.assert_allclose(
        got["rot_err_deg"], rep.arrays["draws.npz"]["ibvs.rot_err_deg"], rtol=1e-4, atol=1e-4
    )  # float32, batch 16 against 1
    np.testing.assert_allclose(got["trans_err_mm"], rep.arrays["draws.npz"]["ibvs.trans_err_mm"], rtol=1e-4, atol=1e-3)
    within = (got["outcome"] == outcomes.CONVERGED) & (got["rot_err_deg"] <= 0.3) & (got["trans_err_mm"] <= 3.0)
    s = rep.summary["laws"]["ibvs"]["within_tolerance"]
    assert s["k"] == int(within.sum()) and s["n"] == N
    assert s["share"] == pytest.approx(within.mean())
    np.testing.assert_allclose((s["wilson_low"], s["wilson_high"]), wilson_reference(int(within.sum()), N), atol=1e-12)
    assert 0 < s["k"]  # the tiny budget still converges somewhere: the comparison means something
    conv = got["outcome"] == outcomes.CONVERGED
    assert rep.summary["laws"]["ibvs"]["time_s"]["median"] == pytest.approx(0.04 * np.median(got["steps"][conv]))
    # every start sees the whole target with its draw's true camera
    assert rep.summary["starts_visible"] == 1.0


def test_theorem1_and_scales(made):
    study, rep, _ = made
    draws = calibfiles.draw_calibrations(study.camera, study.hand_eye, N, seed=SEED)
    m = [
        float(stability.theorem1_margin(jnp.asarray(a), jnp.asarray(study.camera.a), jnp.asarray(r)))
        for a, r in zip(draws.a_true, draws.r_tilde)
    ]
    t1 = rep.summary["theorem1"]
    assert t1["share_inside"] == pytest.approx(np.mean(np.asarray(m) > 0))
    assert t1["min_margin"] == pytest.approx(min(m), abs=1e-5)
    rows = rep.summary["laws"]["ibvs"]["scales"]
    assert [r["scale"] for r in rows] == [1.0, 16.0]
    assert rows[0]["share"] == rep.summary["laws"]["ibvs"]["within_tolerance"]["share"]  # scale 1 is the main run
    big = {k: rep.arrays["draws.npz"][f"ibvs.scale_16.{k}"] for k in ("outcome", "rot_err_deg", "trans_err_mm")}
    k16 = int(
        np.sum((big["outcome"] == outcomes.CONVERGED) & (big["rot_err_deg"] <= 0.3) & (big["trans_err_mm"] <= 3.0))
    )
    assert rows[1]["k"] == k16
    margin = rep.summary["laws"]["ibvs"]["sigma_margin"]
    assert margin == run.sigma_margin([1.0, 16.0], [r["wilson_low"] for r in rows])
    assert margin is None  # 16 draws bound no share above 80.6 %: not certified at 99 %, whatever the share
    # the planar square cannot serve the paper's law: reported, not run
    assert rep.summary["laws"]["paper"]["status"] == "not applicable"
    assert "8 target corners" in rep.summary["laws"]["paper"]["reason"]
    assert rep.summary["recommended_law"] == "ibvs"
    w = rep.summary["laws"]["ibvs"]["within_tolerance"]
    assert w["wilson_low"] < 0.99  # the verdict is worded on the Wilson lower bound, not the share
    assert rep.summary["verdict"].startswith(
        "Not certified: ibvs has 16 of 16" if w["share"] >= 0.99 else "Not certified: no asked law reaches 99 %"
    )
    assert f"{math.floor(1000 * w['wilson_low']) / 10:.1f} %" in rep.summary["verdict"]


def test_bounds_round_outwards():
    """A lower bound is rounded down and an upper one up: 10000 of 10000 draws bound the share
    to at least 99.96 %, which must not read "at least 100.0 %"."""
    low = run.share(10000, 10000)["wilson_low"]
    assert 0.9996 < low < 0.99962
    assert page.pct_bound(low) == "99.9 %" and page.pct_bound(low, 2) == "99.96 %"
    assert page.pct_bound(0.99961, 2, up=True) == "99.97 %" and page.pct_bound(0.5, 2, up=True) == "50.00 %"
    assert page.pct_bound(1.0) == "100.0 %" and page.pct_bound(0.0) == "0.0 %"
    verdict, _ = run.verdict_of(
        dict(laws=dict(ibvs=dict(status="ran", within_tolerance=run.share(10000, 10000), time_s=dict(median=5.0)))),
        certify.study_from_dict(dict(STUDY, output=dict(dir="unused")), DATA),
    )
    assert "at least 99.9 % of draws" in verdict and "100.0 % of draws" not in verdict


def test_worst_case_replayable(made):
    study, rep, out = made
    w = rep.summary["laws"]["ibvs"]["worst"]
    box = w["box"]
    z = w["z"]
    assert abs(z["log_fx_scale"]) <= box["log_focal"] + 1e-9 and abs(z["pp_dx_px"]) <= box["pp_px"] + 1e-9
    assert max(abs(z[k]) for k in ("r_tilde_x", "r_tilde_y", "r_tilde_z")) <= box["r_tilde_rad"] + 1e-9
    assert box["pp_px"] == pytest.approx(3.0 * 0.61) and box["t_tilde_m"] == pytest.approx(3.0 * 1.5e-3)
    path = os.path.join(out, "worst_ibvs", "config.yaml")
    assert w["config"] == path and os.path.isfile(path)
    with open(path) as f:
        on_disk = yaml.safe_load(f)
    cfg = config.from_dict(on_disk, command="run")  # a `jvs run` config, as written
    np.testing.assert_allclose(np.asarray(cfg.trial.a_est), study.camera.a)  # the controller's belief
    assert cfg.camera.fx == pytest.approx(study.camera.a[0, 0] * math.exp(-z["log_fx_scale"]), rel=1e-6)
    assert cfg.loop.law == "ibvs" and cfg.control["depth"] == "desired"
    assert on_disk == report.plain(rep.children["worst_ibvs"].config)
    assert w["replay"]["outcome"] in outcomes.NAMES


def test_run_folder(made):
    _, rep, out = made
    for name in ("summary.json", "report.md", "draws.npz", "share_vs_scale.png", "errors.png"):
        assert os.path.getsize(os.path.join(out, name)) > 0, name
    with open(os.path.join(out, "summary.json")) as f:
        s = json.load(f)
    assert s["verdict"] == rep.summary["verdict"]
    md = open(os.path.join(out, "report.md")).read()
    assert rep.summary["verdict"] in md and "| ibvs (`ibvs`) |" in md and "| paper | not applicable" in md
    # the camera file's metadata is listed as read past, in the report and the summary
    assert s["calibration"]["camera"]["ignored"] == ["avg_reprojection_error"]
    assert (
        "Ignored (not read: the formats' own metadata): `" in md
        and "opencv_camera.yml`: `avg_reprojection_error`." in md
    )
    assert "known exactly" not in md
    npz = np.load(os.path.join(out, "draws.npz"))
    np.testing.assert_array_equal(npz["ibvs.outcome"], rep.arrays["draws.npz"]["ibvs.outcome"])


def test_command(made, tmp_path, rerun_check):
    """`jvs certify` on the same study writes the same certificate (and reuses the compilations)."""
    study, rep, _ = made
    cfg = dict(STUDY)
    cfg["camera"] = dict(file=os.path.join(DATA, "opencv_camera.yml"))
    cfg["hand_eye"] = dict(file=os.path.join(DATA, "hand_eye.yaml"))
    path = tmp_path / "certify.yaml"
    path.write_text(yaml.safe_dump(cfg))
    out = tmp_path / "run"
    assert cli.main(["certify", str(path), "--out", str(out)]) == 0
    with open(out / "summary.json") as f:
        s = json.load(f)
    assert s["laws"]["ibvs"]["within_tolerance"] == rep.summary["laws"]["ibvs"]["within_tolerance"]
    with open(out / "config.yaml") as f:
        resolved = yaml.safe_load(f)
    assert resolved["command"] == "certify" and resolved["study"]["draws"] == N
    again = certify.load_study(str(out / "config.yaml"))  # the run folder's study reads back as it ran
    assert again.study == study.study and again.worst_case == study.worst_case and again.target == study.target
    np.testing.assert_allclose(again.camera.cov, study.camera.cov, rtol=1e-12)
    np.testing.assert_allclose(again.hand_eye.matrix(), study.hand_eye.matrix(), atol=1e-12)
    np.testing.assert_allclose(again.hand_eye.trans_std_m, study.hand_eye.trans_std_m, rtol=1e-12)
    rerun_check(out)
    # a non-empty folder that holds no certify run is refused; a bad key names itself
    assert cli.main(["certify", str(path), "--out", str(tmp_path)]) == 2
    assert cli.main(["certify", str(path), "study.draws=0", "--out", str(out)]) == 2
    assert cli.main(["certify", str(path), "--laws", "ibvs,ibvs", "--out", str(tmp_path / "twice")]) == 2
    assert not os.path.exists(tmp_path / "twice")  # refused before any folder is made


@pytest.mark.parametrize(
    "change, key",
    [
        (dict(study=dict(laws=["lqr"])), "study.laws"),
        (dict(study=dict(laws=["ibvs", "ibvs"])), "study.laws: 'ibvs' is named 2 times"),
        (dict(study=dict(laws=["taylor_ostrowsky"])), "(did you mean 'taylor_ostrowski'?)"),
        (dict(worst_case=dict(laws=["pbvs", "pbvs"])), "worst_case.laws: 'pbvs' is named 2 times"),
        (dict(study=dict(draws=0)), "study.draws"),
        (dict(study=dict(start_rot_deg=[10, 2])), "study.start_rot_deg"),
        (dict(plant=dict(kind="mjx_arm", arm="ur10")), "plant.arm"),
        (dict(worst_case=dict(laws="some")), "worst_case.laws"),
        (dict(output=dict(folder="x")), "output.folder"),
        (dict(extra=dict()), "extra"),
        (dict(target=dict(kind="chessboard", cols=1)), "cols"),
        (dict(camera=dict(file="nope.yml")), "nope.yml"),
        (dict(camera=dict(file="opencv_camera.yml", std_px=[1, 2])), "std_px"),
        (dict(hand_eye=dict(file="hand_eye.yaml", rotation_std_deg=-1)), "rotation_std_deg"),
        # as strict as configs: a near miss is refused with the suggestion
        (dict(study=dict(draw=16)), "study.draw: unknown key (did you mean 'draws'?"),
        (dict(studdy=dict()), "studdy: unknown section (did you mean 'study'?"),
        (dict(camera=dict(file="opencv_camera.yml", std_pxx=1)), "camera.std_pxx: unknown key (did you mean 'std_px'?"),
        (
            dict(hand_eye=dict(file="hand_eye.yaml", rotation_std_dg=0.1)),
            "hand_eye.rotation_std_dg: unknown key (did you mean 'rotation_std_deg'?",
        ),
        (
            dict(
                hand_eye=dict(
                    translatoin=[0, 0, 0], quaternion_xyzw=[0, 0, 0, 1], rotation_std_deg=0, translation_std_mm=0
                )
            ),
            "hand_eye: translatoin: not a key of a hand-eye file (did you mean 'translation'?)",
        ),
        (
            dict(hand_eye=dict(translation=[0, 0, 0], quaternion_xyzw=[0, 0, 0, 1], eye_on_hand=True)),
            "hand_eye.eye_on_hand: unknown key",
        ),
        # a certificate needs its uncertainty stated
        (
            dict(camera=dict(file="ros_camera_info.yaml")),
            "camera.std_px: missing: ros_camera_info.yaml states no uncertainty",
        ),
        (dict(hand_eye=None), "hand_eye: missing"),
        (dict(hand_eye="identiy"), "hand_eye: must be a mapping (file, or a hand-eye file's keys) or identity"),
        (dict(hand_eye=dict(file="hand_eye_easy.yaml")), "hand_eye.rotation_std_deg: missing: its file states no σ"),
        (
            dict(hand_eye=dict(file="hand_eye_easy.yaml", rotation_std_deg=0.1)),
            "hand_eye.translation_std_mm: missing",
        ),
        (
            dict(hand_eye=dict(translation=[0, 0, 0], quaternion_xyzw=[0, 0, 0, 1], translation_std_mm=1)),
            "hand_eye.rotation_std_deg: missing: the study states no σ",
        ),
    ],
)
def test_bad_study_refused(change, key):
    data = {k: (dict(v) if isinstance(v, dict) else v) for k, v in STUDY.items()}
    for k, v in change.items():
        data[k] = v
    with pytest.raises(certify.StudyError) as e:
        certify.study_from_dict(data, DATA)
    assert key in str(e.value), str(e.value)


def test_known_exactly_is_spelled_out(made):
    """std_px: 0 and hand_eye: identity state a calibration known exactly; the report says so."""
    study, rep, _ = made
    data = dict(STUDY, camera=dict(file="ros_camera_info.yaml", std_px=0), hand_eye="identity")
    exact = certify.study_from_dict(data, DATA)
    np.testing.assert_array_equal(exact.camera.cov, np.zeros((4, 4)))
    np.testing.assert_array_equal(exact.hand_eye.matrix(), np.eye(4))
    assert exact.hand_eye.rot_std_rad.max() == 0 and exact.hand_eye.trans_std_m.max() == 0
    assert exact.camera.ignored == ("camera_name", "rectification_matrix", "projection_matrix")
    # its run folder's config.yaml reads back (the uncertainty spelled out there)
    again = certify.study_from_dict(certify.study_dict(exact), DATA)
    np.testing.assert_array_equal(again.hand_eye.matrix(), np.eye(4))
    summary = dict(rep.summary, calibration=calibfiles.describe(exact.camera, exact.hand_eye))
    md = page.markdown(summary, exact, {}, None)
    assert md.count("(known exactly)") == 2, md
    assert "`rectification_matrix`, `projection_matrix`." in md


@pytest.mark.parametrize("name", ["certify_kinematic.yaml", "certify_ur5e.yaml", "certify_chessboard.yaml"])
def test_shipped_configs_load(name):
    """The configs in configs/ read (their calibration files too) without running anything."""
    study = certify.load_study(os.path.join(os.path.dirname(__file__), "..", "configs", name))
    assert study.camera.std.min() > 0 and study.hand_eye.rot_std_rad.min() > 0
    assert study.study.draws == 10000
    if name == "certify_ur5e.yaml":
        assert (study.plant.kind, study.plant.arm) == ("mjx_arm", "ur5e")


def test_arm_setup_carries_the_hand_eye():
    """On an arm plant the controller's camera frame is the flange ∘ the nominal hand-eye: the
    plant built for a law has that tool, and the UR5e's table (no rollout here)."""
    from jvs.plants import arms

    data = dict(STUDY, plant=dict(kind="arm", arm="ur5e"), target=dict(kind="paper", distance_m=0.5))
    study = certify.study_from_dict(data, DATA)
    ll = loops.loop_for("ibvs", 0.0, 50, 0.04, 24, False, 20)
    _, setup = loops.setup_law(study, ll, jnp.float32)
    assert setup.plant.dh is arms.UR5E
    np.testing.assert_allclose(np.asarray(setup.plant.tool.trans), study.hand_eye.trans, atol=1e-7)
    np.testing.assert_allclose(np.asarray(setup.plant.tool.rot), study.hand_eye.rot, atol=1e-6)
    goal = setup.plant.tool_pose(setup.plant.init(setup.scene.goal_camera))
    np.testing.assert_allclose(np.asarray(goal.trans), [0.0, 0.0, -0.5], atol=1e-5)


def test_candidates_are_the_registries():
    """Certify's candidates are the project's recipes and laws by their registry names: a recipe
    runs as the recipe (the hand-over recipe among the defaults), a law on jvs's default loop."""
    from jvs.control import stopping
    from jvs.loop import recipes

    assert set(certify.candidates()) == set(recipes.RECIPES) | set(control.LAWS)
    assert "handover" in certify.DEFAULT_LAWS and set(certify.DEFAULT_LAWS) <= set(certify.candidates())
    study = certify.study_from_dict(dict(STUDY, study=dict(laws=["taylor_ostrowski", "paper", "handover"])), DATA)
    assert study.study.laws == ("taylor_ostrowski", "paper", "handover")
    hz = loop.Horizon(max_steps=150, dt=0.04)
    ho = loops.loop_for("handover", 0.1, 150, 0.04, 24, False, 20)
    assert ho.loop == dataclasses.replace(recipes.handover(horizon=hz), rollout=loop.Refill())
    assert ho.law == "handover" and ho.run_section["stop"]["kind"] == "handover"
    paper = loops.loop_for("paper", 0.2, 150, 0.04, 24, False, 20)  # the d(T) threshold scales with σ
    assert paper.loop.stop == stopping.PoseStop(d_px=30.0, theta_deg=180.0)
    assert paper.loop.sensing == recipes.RECIPES["paper"].sensing and paper.law == "taylor_ostrowski"
    to = loops.loop_for("taylor_ostrowski", 0.1, 150, 0.04, 24, False, 20)
    assert (to.law, to.loop.estimator, type(to.loop.stop)) == ("taylor_ostrowski", "vanishing", stopping.NoiseAwareStop)
    assert loops.loop_for("taylor_ostrowski", 0.0, 150, 0.04, 24, False, 20).loop.stop is None  # the law's own
    # a planar target takes the homography variant; the feature rule at twice its noise floor
    pb = loops.loop_for("pbvs", 0.5, 150, 0.04, 4, True, 20)
    assert pb.law == "pbvs_homography" and pb.loop.stop == stopping.FeatureStop(px=2.0 * 2.0 * 2.0 * 0.5, hold=3)
    with pytest.raises(ValueError, match="neither a recipe nor a law"):
        loops.loop_for("lqr", 0.1, 150, 0.04, 24, False, 20)


def test_bisect_brackets_the_crossing():
    """The bisection steps ×4 from s = 1 until the target is crossed, then halves the bracket in
    log s: on a share that is certified exactly below s* = 3 the bracket holds s*, within the
    resolution, and no scale is run twice."""
    from jvs.app.studies.certify import required

    def share_at(s):
        k = 1000 if s < 3.0 else 900
        return run.share(k, 1000)

    runs = []

    def evaluate(s):
        runs.append(s)
        return share_at(s)

    got = required.bisect(evaluate, {1.0: share_at(1.0)}, points=8, resolution=1.2, scale_range=(1 / 16, 16))
    assert got["low"] < 3.0 <= got["high"] and got["high"] / got["low"] <= 1.2 and got["resolved"]
    assert runs[:1] == [4.0] and len(set(runs)) == len(runs) == got["new_points"] <= 8
    few = required.bisect(evaluate, {1.0: share_at(1.0)}, points=2, resolution=1.2, scale_range=(1 / 16, 16))
    assert (few["low"], few["high"], few["resolved"]) == (2.0, 4.0, False)  # 4, then sqrt(1 · 4)
    # failing already at 1: steps down to the range's end
    bad = required.bisect(lambda s: run.share(900, 1000), {1.0: run.share(900, 1000)}, 5, 1.5, (1 / 16, 16))
    assert bad["low"] is None and [p["scale"] for p in bad["points"]] == [1 / 16, 0.25, 1.0]


def test_lockstep_runs_bisections_side_by_side():
    """Bisections in lockstep: each round asks every running search for its next scale at once,
    and each search ends where it ends alone, with the same points."""
    from jvs.app.studies.certify import required

    crossings = {"a": 3.0, "b": 0.4, "c": 20.0}  # certified exactly below each group's crossing
    share_at = lambda key, s: run.share(1000 if s < crossings[key] else 900, 1000)  # noqa: E731
    alone = {
        key: required.bisect(lambda s, key=key: share_at(key, s), {1.0: share_at(key, 1.0)}, 6, 1.2, (1 / 16, 16))
        for key in crossings
    }
    rounds, ended = [], []

    def evaluate(asked):
        rounds.append(dict(asked))
        return {key: share_at(key, s) for key, s in asked.items()}

    searches = {key: required.bisection({1.0: share_at(key, 1.0)}, 6, 1.2, (1 / 16, 16)) for key in crossings}
    got = required.lockstep(searches, evaluate, lambda key, found: ended.append(key))
    assert got == alone and list(got) == list(crossings) and sorted(ended) == sorted(crossings)
    assert rounds[0] == {"a": 4.0, "b": 0.25, "c": 4.0}  # every search's first point in one round
    assert len(rounds) == max(f["new_points"] for f in alone.values())  # a round per point of the longest
    assert alone["c"]["high"] is None and alone["b"]["low"] is not None  # c passes up to 16; b brackets 0.4


def test_scale_points_share_the_main_runs_queues(made):
    """The scale sweep's draws run in the main run's queues; a draw's result is that of the same
    draws run on their own."""
    from jvs.app.studies.certify import draws as cdraws

    study, rep, _ = made
    dt = jnp.float32
    ll = loops.loop_for("ibvs", 0.0, 150, 0.04, 4, True, 20)
    ll = ll._replace(control=loops.control_section(ll.law, loops.setup_law(study, ll, dt)[1].scene))
    setup = loops.setup_law(study, ll, dt)[1]
    z = calibfiles.standard_normals(N, SEED, calibfiles.normals_width(study.camera))
    d16 = cdraws.group_draws(study, z, None, 16.0)
    trials = cdraws.make_trials(study, d16, cdraws.draw_starts(study, setup.scene, d16, dt), setup.gains, dt)
    alone = cdraws.run_draws(setup.plant, setup.scene, loops.true_cameras(study, d16, dt), trials, ll.loop, N, None, 1)
    for k, v in alone.items():
        np.testing.assert_array_equal(rep.arrays["draws.npz"][f"ibvs.scale_16.{k}"], v, err_msg=k)


def test_group_draws_scale_one_group(made):
    """A group's scale multiplies that group's deviations only; no group is the uniform scale."""
    from jvs.app.studies.certify import draws as cdraws

    study = made[0]
    z = calibfiles.standard_normals(8, SEED, calibfiles.normals_width(study.camera))
    one = calibfiles.calibrations_from_normals(study.camera, study.hand_eye, z, 1.0)
    for group, scaled in [
        ("intrinsics", "d_intrinsics"),
        ("hand_eye_rotation", "d_rot"),
        ("hand_eye_translation", "d_trans"),
        ("distortion", "d_distortion"),
    ]:
        d = cdraws.group_draws(study, z, group, 2.5)
        for f in ("d_intrinsics", "d_rot", "d_trans", "d_distortion"):
            np.testing.assert_allclose(getattr(d, f), (2.5 if f == scaled else 1.0) * getattr(one, f), rtol=1e-12)
        np.testing.assert_allclose(d.a_true[:, 0, 0], study.camera.a[0, 0] + d.d_intrinsics[:, 0], rtol=1e-12)
        np.testing.assert_allclose(d.distortion, study.camera.lens_nominal + d.d_distortion, rtol=1e-12)
    every = cdraws.group_draws(study, z, None, 2.5)
    np.testing.assert_array_equal(
        every.a_true, calibfiles.calibrations_from_normals(study.camera, study.hand_eye, z, 2.5).a_true
    )


def test_report_to_hand_on(made):
    """report.html is one self-contained page (figures inline); draws.csv one row per draw; the
    required calibration per parameter group; the inputs with their SHA-256; the limits."""
    import csv
    import hashlib

    study, rep, out = made
    page = open(os.path.join(out, "report.html")).read()
    assert page.count('src="data:image/png;base64,') == len(rep.figures) == 3
    assert 'src="' not in page.replace('src="data:image/png;base64,', "")  # nothing outside the page
    assert "<h2>Required calibration</h2>" in page and "<h2>Limits</h2>" in page and "latency" in page
    sha = hashlib.sha256(open(os.path.join(DATA, "opencv_camera.yml"), "rb").read()).hexdigest()
    assert rep.summary["inputs"]["camera"]["sha256"] == sha and sha in page
    req = rep.summary["required"]
    assert req["law"] == "ibvs" and list(req["groups"]) == [
        "intrinsics",
        "hand_eye_rotation",
        "hand_eye_translation",
        "distortion",
    ]
    for f in [req["overall"], *req["groups"].values()]:
        # 16 draws certify nothing (Wilson lower bound ≤ 80.6 %): down to the range's end, every point run
        assert f["low"] is None and f["high"] == min(p["scale"] for p in f["points"]) == 1 / 16
        assert all(p["n"] == N for p in f["points"])
    k = rep.summary["laws"]["ibvs"]["within_tolerance"]["k"]
    with open(os.path.join(out, "draws.csv")) as fh:
        rows = list(csv.DictReader(fh))
    assert len(rows) == N and sum(int(r["ibvs.within_tolerance"]) for r in rows) == k
    assert {r["ibvs.outcome"] for r in rows} <= {"stopped", "timeout", "feature_lost", "degenerate"}
    np.testing.assert_allclose([float(r["d_fx_px"]) for r in rows], rep.arrays["draws.npz"]["d_intrinsics"][:, 0])
    md = rep.markdown
    assert "| law (what it runs) | within 0.3° / 3 mm | stopped (stop rule fired) |" in md


def test_mjcf_plant_section():
    """plant.kind mjcf: a user's MJCF arm (the shipped Panda, gripper held) with the camera at its
    tool site ∘ the nominal hand-eye; a bad site or a goal outside the joint limits is refused at
    load time naming the plant key and the file (no rollout here)."""
    plant = dict(
        kind="mjcf",
        file="panda.xml",
        tool="tcp",
        joints=[f"joint{i}" for i in range(1, 8)],
        qd_max_deg_s=[124.6] * 4 + [149.5] * 3,
    )
    data = dict(STUDY, plant=plant, target=dict(kind="paper", distance_m=0.5))
    study = certify.study_from_dict(data, DATA)
    ll = loops.loop_for("ibvs", 0.0, 50, 0.04, 24, False, 20)
    _, setup = loops.setup_law(study, ll, jnp.float32)
    assert setup.plant.dh.n == 7
    np.testing.assert_allclose(np.asarray(setup.plant.tool.trans), study.hand_eye.trans, atol=1e-7)
    np.testing.assert_allclose(np.asarray(setup.plant.tool.rot), study.hand_eye.rot, atol=1e-6)
    goal = setup.plant.tool_pose(setup.plant.init(setup.scene.goal_camera))
    np.testing.assert_allclose(np.asarray(goal.trans), [0.0, 0.0, -0.5], atol=1e-5)
    section = loops.run_config(study, ll, study.camera.a, {}, "x")["plant"]
    assert section["tool"] == "tcp" and len(section["tool_offset"]) == 6
    config.from_dict(dict(plant=section), command="run")  # the replay's plant section reads in jvs run
    for change, key in [
        (dict(tool="ee"), "plant.tool: no site or body 'ee'"),
        (dict(q_nom_deg=[0, 0, 0, 10, 0, 90, 45]), "plant.q_nom_deg: the goal needs joint 'joint4'"),
        (dict(file="nope.xml"), "plant.file"),
        (dict(joints=["joint1"], qd_max_deg_s=100), "plant.joints: the tool's 6-component twist needs at least 6"),
    ]:
        with pytest.raises(certify.StudyError) as e:
            certify.study_from_dict(dict(data, plant=dict(plant, **change)), DATA)
        assert key in str(e.value), str(e.value)
    with pytest.raises(certify.StudyError, match="plant.joints: is read with kind mjcf only"):
        certify.study_from_dict(dict(STUDY, plant=dict(kind="arm", joints=["j"])), DATA)


def test_progress_estimates_the_time_left(made):
    """The certificate's one tracker counts rollouts done of those planned with the time left; the
    plan shrinks by the points the bisection skipped."""
    import re

    overall = [x for x in PROGRESS if x.startswith("certificate: ")]
    assert overall and all(re.search(r"\d+/\d+ rollouts \(\d+ s; about \d+ s left\)", x) for x in overall)
    done, planned = map(int, re.search(r"(\d+)/(\d+)", overall[-1]).groups())
    assert done == planned  # the last line: nothing left
    new = sum(
        f["new_points"]
        for f in [made[1].summary["required"]["overall"], *made[1].summary["required"]["groups"].values()]
    )
    assert done == N + N + new * N  # ibvs's main run and its 16σ sweep point, then the bisection's points


def test_sigma_margin_passes_over_points_too_small_to_certify():
    """381 draws without a failure are the fewest whose 95 % Wilson lower bound reaches 99 %; a
    scale point with fewer decides nothing (it neither certifies nor ends the margin)."""
    assert not run.can_certify(380) and run.can_certify(381)
    assert run.share(381, 381)["wilson_low"] >= 0.99 > run.share(380, 380)["wilson_low"]
    lows = [run.share(100, 100)["wilson_low"], run.share(1000, 1000)["wilson_low"], run.share(100, 100)["wilson_low"]]
    assert run.sigma_margin([0.5, 1.0, 2.0], lows, [100, 1000, 100]) == 1.0
    assert run.sigma_margin([0.5, 1.0, 2.0], lows) is None  # counted as failures without their sizes
    fail = run.share(985, 1000)["wilson_low"]
    assert run.sigma_margin([1.0, 2.0, 4.0], [lows[1], fail, lows[1]], [1000] * 3) == 1.0  # the first failure ends it


def test_workers_and_block_size_keys():
    """``study.workers`` and ``study.block_size`` take a positive integer or ``auto``; ``auto``
    slots are :data:`AUTO_BLOCK` of the backend (256 on the CPU), capped by nothing else."""
    from jvs.app.studies.certify import schema

    for key, bad in (("workers", 0), ("workers", "two"), ("block_size", 0), ("block_size", True)):
        data = dict(STUDY, study=dict(STUDY["study"], **{key: bad}))
        with pytest.raises(
            certify.StudyError,
            match=f"study.{key}: must be a positive integer or auto|study.{key}: must be an integer ≥ 1 or auto",
        ):
            certify.study_from_dict(data, DATA)
    auto = certify.study_from_dict(dict(STUDY, study=dict(STUDY["study"], block_size="auto")), DATA)
    assert schema.block_size(auto.study) == schema.AUTO_BLOCK[jax.default_backend()] == 256
    assert schema.block_size(certify.study_from_dict(STUDY, DATA).study) == N
