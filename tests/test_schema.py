"""jvs.app.schema: each config section's defaults and its refusals (the message names the key
and the value), the gains of a law spelled out, and the helpers every unknown-key message uses."""

from __future__ import annotations

import dataclasses

import pytest

from jvs import loop
from jvs.app import schema as sc
from jvs.batch import sampling


def _refused(make, message: str):
    with pytest.raises(sc.ConfigError) as e:
        make()
    assert str(e.value).startswith(message), str(e.value)


def test_fail_names_the_key():
    with pytest.raises(sc.ConfigError, match=r"^trial.seed: must be ≥ 0$"):
        sc.fail("trial.seed", "must be ≥ 0")


# --------------------------------------------------------------------------- camera, target, trial


def test_camera_lens_coefficients():
    assert sc.CameraConfig().lens_coefficients() == ((0.0, 0.0, 0.0, 0.0, 0.0), "plumb_bob")
    c = sc.CameraConfig(k1=-0.2, k3=0.01, k5=0.002)
    assert c.lens_coefficients() == ((-0.2, 0.0, 0.0, 0.0, 0.01, 0.0, 0.002, 0.0), "rational_polynomial")


@pytest.mark.parametrize(
    "kwargs, message",
    [
        (dict(fx=0.0), "fx: focal length must be > 0, got 0.0"),
        (dict(fy=-1.0), "fy: focal length must be > 0, got -1.0"),
        (dict(width=8), "width: image size must be ≥ 16 px, got 8"),
        (dict(mode="film"), "mode: must be one of ['ideal', 'image'], got 'film'"),
        (dict(psf_sigma_px=-0.5), "psf_sigma_px: must be ≥ 0, got -0.5"),
        (dict(photometric_noise=-0.1), "photometric_noise: must be ≥ 0, got -0.1"),
    ],
)
def test_camera_refusals(kwargs, message):
    _refused(lambda: sc.CameraConfig(**kwargs), message)


@pytest.mark.parametrize(
    "kwargs, message",
    [
        (dict(kind="cube"), "kind: must be one of ['paper', 'square', 'cloud', 'points'], got 'cube'"),
        (dict(n_directions=5), "n_directions: must be 4 or 6, got 5"),
        (dict(scale=0.0), "scale: must be > 0, got 0.0"),
        (dict(distance_m=-0.5), "distance_m: must be > 0, got -0.5"),
        (dict(n_points=2), "n_points: must be ≥ 3, got 2"),
        (dict(half_extent_m=(0.1, 0.1)), "half_extent_m: must be 3 numbers ≥ 0, got (0.1, 0.1)"),
        (dict(kind="points"), "points: kind 'points' needs the list of (x, y, z) target points"),
        (dict(kind="points", points=((0, 0), (1, 1), (2, 2))), "points: must be a list of ≥ 3 [x, y, z] points"),
        (dict(points=((0, 0, 0),) * 3), "points: is read only with kind 'points', not 'paper'"),
        (dict(goal_image_px=(1.0, 2.0)), "goal_image_px: must be a list of [u, v] pixels, one per target point"),
    ],
)
def test_target_refusals(kwargs, message):
    _refused(lambda: sc.TargetConfig(**kwargs), message)


@pytest.mark.parametrize(
    "kwargs, message",
    [
        (dict(a_est=((1.0, 0.0), (0.0, 1.0))), "a_est: must be a 3x3 matrix"),
        (dict(a_est=((500.0, 0, 320), (0, 500.0, 240), (0, 0, 2.0))), "a_est: "),
        (dict(lens_est=(0.1, 0.0, 0.0)), "lens_est: must be [] or 4, 5 or 8 coefficients"),
        (dict(start_trans_m=(0.0, 0.0)), "start_trans_m: must have 3 entries, got (0.0, 0.0)"),
        (dict(start_rotvec_deg=(180.0, 0.0, 0.0)), "start_rotvec_deg: rotation angle must be < 180°"),
        (dict(r_tilde_rotvec_deg=(0.0, 190.0, 0.0)), "r_tilde_rotvec_deg: rotation angle must be < 180°"),
        (dict(noise_px=-0.1), "noise_px: must be ≥ 0, got -0.1"),
        (dict(seed=-1), "seed: must be ≥ 0, got -1"),
        (dict(key=(1, 2, 3)), "key: must be two integers in [0, 2³²) (a raw PRNG key), got (1, 2, 3)"),
        (dict(key=(1, 2**32)), "key: must be two integers in [0, 2³²)"),
        (dict(key=(1.5, 2)), "key: must be two integers in [0, 2³²)"),
    ],
)
def test_trial_refusals(kwargs, message):
    _refused(lambda: sc.TrialConfig(**kwargs), message)


def test_trial_accepts_its_spellings():
    sc.TrialConfig(a_est=((500.0, 0, 320), (0, 500.0, 240), (0, 0, 1.0)), lens_est=(), key=(0, 2**32 - 1))
    for n in (4, 5, 8):
        sc.TrialConfig(lens_est=(0.0,) * n)


# --------------------------------------------------------------------------- plant


def test_plant_refusals():
    _refused(lambda: sc.PlantConfig(kind="robot"), "kind: must be one of ['kinematic', 'arm', 'mjx_arm', 'mjcf']")
    _refused(lambda: sc.PlantConfig(arm="kuka"), "arm: must be one of ['puma560', 'ur5e'], got 'kuka'")
    _refused(lambda: sc.PlantConfig(physics_dt=0.0), "physics_dt: must be > 0, got 0.0")
    _refused(
        lambda: sc.PlantConfig(kind="arm", file="x.xml"), "file: is read with kind mjcf only (kind is 'arm'); remove it"
    )
    _refused(
        lambda: sc.PlantConfig(tool=(0.0, 0.0, 0.1)),
        "tool: must be null or 6 numbers [x, y, z (m), rx, ry, rz (deg)], got [0.0, 0.0, 0.1]",
    )
    _refused(lambda: sc.PlantConfig(tool=(0, 0, 0.1, 0, 0, True)), "tool: must be null or 6 numbers")
    sc.PlantConfig(kind="arm", tool=(0.0, 0.0, 0.1, 0.0, 0.0, 90.0))


MJCF = dict(
    kind="mjcf", file="panda.xml", tool="tcp", joints=tuple(f"joint{i}" for i in range(1, 8)), qd_max_deg_s=120.0
)


@pytest.mark.parametrize(
    "change, message",
    [
        (dict(file=None), "file: kind mjcf needs the path of the MJCF file, got None"),
        (dict(tool=None), "tool: kind mjcf needs the name of the tool site (or body) of panda.xml, got None"),
        (dict(joints=()), "joints: kind mjcf needs the list of joint names it drives (in panda.xml), got []"),
        (dict(q_nom_deg=(0.0,) * 6), "q_nom_deg: needs one value per joint (7), got 6 (file panda.xml)"),
        (dict(qd_max_deg_s=None), "qd_max_deg_s: kind mjcf needs the joint speed limits"),
        (dict(qd_max_deg_s=(100.0,) * 6), "qd_max_deg_s: kind mjcf needs the joint speed limits"),
        (dict(qd_max_deg_s=-1.0), "qd_max_deg_s: kind mjcf needs the joint speed limits"),
        (dict(dynamics="rigid"), "dynamics: must be 'kinematic' or 'mjx', got 'rigid'"),
        (dict(tool_offset=(0.0, 0.0, 0.1)), "tool_offset: must be null or 6 numbers"),
    ],
)
def test_mjcf_plant_refusals(change, message):
    _refused(lambda: sc.PlantConfig(**dict(MJCF, **change)), message)


def test_mjcf_plant_accepts_one_limit_per_joint():
    sc.PlantConfig(**dict(MJCF, qd_max_deg_s=(100.0,) * 7, q_nom_deg=(0.0,) * 7, tool_offset=(0, 0, 0.1, 0, 0, 0)))


# --------------------------------------------------------------------------- sweep, grid, output, commands


def test_grid_and_sweep_refusals():
    x = sampling.Axis("focal_scale", 0.8, 1.2, 3)
    _refused(lambda: sc.GridConfig(x=x), "y: a grid needs both axes x and y")
    _refused(lambda: sc.GridConfig(y=x), "x: a grid needs both axes x and y")
    _refused(
        lambda: sc.GridConfig(x=x, y=sampling.Axis("focal_scale_x", 0.9, 1.1, 3)),
        "y: the axes x (focal_scale) and y (focal_scale_x) set the same parameter",
    )
    _refused(lambda: sc.GridConfig(per_cell=0), "per_cell: must be ≥ 1, got 0")
    for name in ("n_trials", "chunk_size", "block_size"):
        _refused(lambda name=name: sc.SweepConfig(**{name: 0}), f"{name}: must be ≥ 1, got 0")
    _refused(lambda: sc.SweepConfig(seed=-3), "seed: must be ≥ 0, got -3")
    for bad in (0, True, "all", 1.5):
        _refused(
            lambda bad=bad: sc.SweepConfig(workers=bad), f"workers: must be a positive integer or auto, got {bad!r}"
        )
    assert sc.SweepConfig(workers="auto").workers == "auto"


def test_output_expands_the_home_folder(monkeypatch):
    monkeypatch.setenv("HOME", "/home/someone")
    assert sc.OutputConfig(dir="~/runs/a").dir == "/home/someone/runs/a"
    _refused(lambda: sc.OutputConfig(dir=""), "dir: must be a non-empty path")


def test_command_sections_refusals():
    with pytest.raises(ValueError, match="laws must name at least one law"):
        sc.CompareConfig(laws=())
    with pytest.raises(ValueError, match=r"laws unknown law\(s\) \['ibsv'\]"):
        sc.CompareConfig(laws=("ibvs", "ibsv"))
    with pytest.raises(ValueError, match="laws names ibvs more than once"):
        sc.CompareConfig(laws=("ibvs", "pbvs", "ibvs"))
    with pytest.raises(ValueError, match="trials must be ≥ 0, got -1"):
        sc.ReproduceConfig(trials=-1)
    with pytest.raises(ValueError, match="iterations must be > 0, got 0"):
        sc.DesignConfig(iterations=0)
    with pytest.raises(ValueError, match=r"alpha must be in \(0, 1\], got 1.5"):
        sc.DesignConfig(alpha=1.5)
    with pytest.raises(ValueError, match="box must be ≥ 0, got -0.1"):
        sc.SensitivityConfig(box=-0.1)
    with pytest.raises(ValueError, match="points must be ≥ 2, got 1"):
        sc.SensitivityConfig(points=1)
    with pytest.raises(ValueError, match="grid_scale must be > 0, got 0"):
        sc.SensitivityConfig(grid_scale=0)


# --------------------------------------------------------------------------- the whole config, gains, helpers


def test_config_spells_out_the_gains_of_its_law():
    cfg = sc.Config()
    assert cfg.control == {"k_omega": 2.0, "k_v": 3e-4, "literal": False}  # shortest decimals, not float32 noise
    ibvs = sc.Config(loop=loop.Loop(law="ibvs"), control={"k": 0.5, "v_max": 0.0, "interaction": "current"})
    assert ibvs.control["k"] == 0.5 and ibvs.control["v_max"] == 0.0 and ibvs.control["interaction"] == "current"
    assert ibvs.control["z_goal"] == 0.5  # the default filled in
    assert isinstance(ibvs.control["k"], float)
    assert sc.Config(control={"k_v": 1}).control["k_v"] == 1.0  # an int is a number


@pytest.mark.parametrize(
    "law, control, message",
    [
        (
            "taylor_ostrowski",
            {"gain": 1.0},
            "control.gain: unknown gain of law 'taylor_ostrowski' (known: k_omega, k_v, literal)",
        ),
        (
            "taylor_ostrowski",
            {"k_omga": 1.0},
            "control.k_omga: unknown gain of law 'taylor_ostrowski' (did you mean 'k_omega'? ",
        ),
        ("taylor_ostrowski", {"law": "ibvs"}, "control.law: unknown gain of law 'taylor_ostrowski'; moved to loop.law"),
        ("taylor_ostrowski", {"k_v": 0.0}, "control.k_v: must be a number > 0, got 0.0"),
        ("taylor_ostrowski", {"k_v": float("nan")}, "control.k_v: must be a number > 0, got nan"),
        ("taylor_ostrowski", {"k_v": True}, "control.k_v: must be a number > 0, got True"),
        ("taylor_ostrowski", {"literal": "yes"}, "control.literal: must be true or false, got 'yes'"),
        ("ibvs", {"v_max": -1.0}, "control.v_max: must be a number ≥ 0 (0: off), got -1.0"),
        ("ibvs", {"interaction": 3}, "control.interaction: must be a str, got 3"),
        ("ibvs", {"interaction": "both"}, "control: "),
    ],
)
def test_gains_refusals(law, control, message):
    _refused(lambda: sc.Config(loop=loop.Loop(law=law), control=control), message)


def test_default_dir_moved_and_close_match():
    assert sc.default_dir("worst-case") == "runs/worst_case" and sc.default_dir("run") == "runs/run"
    assert sc.moved("loop.max_steps") == "loop.horizon.max_steps"
    assert sc.moved("loop.stop_d_px") == sc.MOVED_PREFIXES["loop.stop_"]
    assert sc.moved("loop.horizon") is None
    assert sc.close_match("max_step", ["max_steps", "dt"]) == "max_steps"
    assert sc.close_match("zzz", ["max_steps", "dt"]) is None
    assert sc.close_match(3, [3, 4]) == "3"  # names compared as text


def test_sections_are_frozen():
    with pytest.raises(dataclasses.FrozenInstanceError):
        sc.CameraConfig().fx = 1.0  # type: ignore[misc]
