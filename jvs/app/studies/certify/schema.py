"""The study of ``jvs certify``: its sections, parsed from YAML or a dict, and written back.

:func:`study_from_dict` and :func:`load_study` read a study (the calibration files through
:mod:`jvs.app.calibfiles`), refusing a bad key or value with :class:`StudyError` naming it;
:func:`study_dict` is the resolved study as plain data (the run folder's ``config.yaml``) and
:func:`prepare_out` checks the run folder before anything runs.
"""

from __future__ import annotations

import copy
import dataclasses
import math
import os
from typing import Any

import numpy as np

from jvs.app import calibfiles, report
from jvs.app import config as cfgmod

#: the candidates a study runs unless it names others: every recipe and the classic laws
DEFAULT_LAWS = ("paper", "modern", "handover", "ibvs", "pbvs", "vs_2_5d")
PLANTS = cfgmod.PLANT_KINDS
#: ``study.block_size: auto`` per JAX backend: the draws stepped together
AUTO_BLOCK = {"cpu": 256, "gpu": 4096, "cuda": 4096, "rocm": 4096, "tpu": 4096}
#: the share a verdict asks for, and the confidence of the intervals
TARGET_SHARE = 0.99


class StudyError(cfgmod.ConfigError):
    """A bad study config value; the message names the dotted key and the value (a
    :class:`jvs.app.config.ConfigError`, so every command's bad input is one kind of error)."""


def _fail(key: str, msg: str):
    raise StudyError(f"{key}: {msg}")


def _num(v) -> bool:
    return isinstance(v, (int, float, np.integer, np.floating)) and not isinstance(v, bool) and math.isfinite(v)


def candidates() -> tuple[str, ...]:
    """Every name a study may ask for, by the project's registries: the recipes
    (:data:`jvs.loop.recipes.RECIPES`: ``paper``, ``modern``, ``handover``), then the laws
    (:data:`jvs.control.laws.LAWS`) no recipe is named after (``taylor_ostrowski``, ``ibvs``, ...)."""
    from jvs.control import laws
    from jvs.loop import recipes

    return (*recipes.RECIPES, *(k for k in laws.LAWS if k not in recipes.RECIPES))


def check_names(key: str, names) -> tuple[str, ...]:
    """``names`` as a tuple of distinct :func:`candidates`; :class:`StudyError` naming ``key`` and
    the name (a near miss with the closest known one) otherwise."""
    known = candidates()
    if not isinstance(names, (list, tuple)) or not names:
        _fail(key, f"must be a non-empty list of recipe or law names ({', '.join(known)}), got {names!r}")
    for x in names:
        if x not in known:
            close = cfgmod.close_match(str(x), known)
            hint = f" (did you mean {close!r}?)" if close else ""
            _fail(key, f"{x!r} is neither a recipe nor a law{hint}; known: {', '.join(known)}")
        if list(names).count(x) > 1:
            _fail(key, f"{x!r} is named {list(names).count(x)} times; name each recipe or law once")
    return tuple(names)


# --------------------------------------------------------------------------- the study's schema


@dataclasses.dataclass(frozen=True)
class PlantSection:
    """``kind``: kinematic (ideal SE(3) body), arm (pure-JAX arm), mjx_arm (MJX), mjcf (a user's
    MJCF arm, :mod:`jvs.plants.mjcf`); ``arm``: a name of :data:`jvs.plants.arms.ARMS`;
    ``physics_dt``, ``integrator``: the MJX plants'. ``kind: mjcf`` reads ``file`` (the MJCF),
    ``tool`` (its site or body at the flange: the certificate puts the camera at ``tool`` ∘ the
    nominal hand-eye), ``joints`` (driven, base to tool), ``qd_max_deg_s`` (their speed limits),
    ``q_nom_deg`` (the joints at the goal; null: the keyframe ``home``) and ``dynamics``
    (``kinematic`` or ``mjx``), as ``jvs run``'s ``plant`` section (:class:`jvs.app.config.PlantConfig`)."""

    kind: str = "kinematic"
    arm: str = "puma560"
    physics_dt: float = 0.02
    integrator: str = "implicitfast"
    file: str | None = None
    tool: str | None = None
    joints: Any = None
    qd_max_deg_s: Any = None
    q_nom_deg: Any = None
    dynamics: str = "kinematic"

    def __post_init__(self):
        from jvs.plants import arms

        if self.kind not in cfgmod.PLANT_KINDS:
            _fail("plant.kind", f"must be one of {list(cfgmod.PLANT_KINDS)}, got {self.kind!r}")
        if self.arm not in arms.ARMS:
            _fail("plant.arm", f"must be one of {list(arms.ARMS)}, got {self.arm!r}")
        if not (_num(self.physics_dt) and self.physics_dt > 0):
            _fail("plant.physics_dt", f"must be > 0, got {self.physics_dt!r}")
        for name in ("joints", "qd_max_deg_s", "q_nom_deg"):  # lists as the config reader's tuples
            if isinstance(getattr(self, name), list):
                object.__setattr__(self, name, tuple(getattr(self, name)))
        mjcf_keys = ("file", "tool", "joints", "qd_max_deg_s", "q_nom_deg", "dynamics")
        if self.kind != "mjcf":
            for k in mjcf_keys:
                if getattr(self, k) != getattr(PlantSection, k):
                    _fail(f"plant.{k}", f"is read with kind mjcf only (kind is {self.kind!r}); remove it")
            return
        try:
            self.config()
        except cfgmod.ConfigError as e:
            raise StudyError(f"plant.{e}") from None

    def config(self, tool_offset=None) -> cfgmod.PlantConfig:
        """``jvs run``'s plant section of an MJCF arm, the camera at ``tool_offset`` in the tool."""
        return cfgmod.PlantConfig(
            kind="mjcf",
            physics_dt=self.physics_dt,
            integrator=self.integrator,
            file=self.file,
            tool=self.tool,
            joints=self.joints,
            qd_max_deg_s=self.qd_max_deg_s,
            q_nom_deg=self.q_nom_deg,
            dynamics=self.dynamics,
            tool_offset=tool_offset,
        )


@dataclasses.dataclass(frozen=True)
class StudySection:
    """What is run: laws, draws, seed, noise, tolerance, starts, horizon, the scale sweep.

    Attributes:
      laws: recipe or law names (:func:`candidates`), each once.
      draws: calibration draws at the stated uncertainty (scale 1).
      seed: the seed of every draw (calibrations, starts, pixel noise), in [0, 2000): draw i's
        pixel noise is ``jvs run``'s ``trial.seed`` 1000000 · seed + i.
      noise_px: pixel noise σ on every corner and edge sample (px).
      tolerance_deg, tolerance_mm: "converged within tolerance" at the tool.
      start_rot_deg, start_trans_mm: ranges of the start displacement from the goal (uniform
        angle / distance, uniform directions); starts whose true camera does not see the whole
        target are redrawn (a servo starts with the target in view).
      max_steps: step limit of every law but ``modern``; ``modern_max_steps`` for that one.
      dt: control period (s).
      scales: uncertainty scales of the sweep (every σ times s).
      scale_draws: draws per scale other than 1 (the first ones of the scale-1 draws' standard
        normals, each with the first of its start candidates its own true camera sees the target
        from); scale 1 is the main run, every draw.
      block_size: draws stepped together (the queue's slots, the one compiled shape): a positive
        integer, or ``auto``, :data:`AUTO_BLOCK` by backend (a GPU needs many trials per kernel).
      workers: processes that run the draws, one per CPU core (a positive integer, or ``auto``:
        one per core on the CPU backend for enough draws, :func:`jvs.batch.execution.resolve`);
        the results do not depend on it.
      dtype: float32 or float64.
    """

    laws: tuple = DEFAULT_LAWS
    draws: int = 10000
    seed: int = 0
    noise_px: float = 0.1
    tolerance_deg: float = 0.3
    tolerance_mm: float = 3.0
    start_rot_deg: tuple = (2.0, 10.0)
    start_trans_mm: tuple = (10.0, 50.0)
    max_steps: int = 1000
    modern_max_steps: int = 10000
    dt: float = 0.04
    scales: tuple = (0.5, 1.0, 2.0, 4.0, 8.0)
    scale_draws: int = 1000
    block_size: Any = "auto"
    workers: Any = "auto"
    dtype: str = "float32"

    def __post_init__(self):
        object.__setattr__(self, "laws", check_names("study.laws", self.laws))
        for name, low in (
            ("draws", 1),
            ("max_steps", 1),
            ("modern_max_steps", 1),
            ("scale_draws", 1),
        ):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int) or v < low:
                _fail(f"study.{name}", f"must be an integer ≥ {low}, got {v!r}")
        if isinstance(self.seed, bool) or not isinstance(self.seed, int) or not 0 <= self.seed < 2000:
            _fail("study.seed", f"must be an integer in [0, 2000), got {self.seed!r}")
        if self.draws >= 1_000_000:
            _fail("study.draws", f"must be < 1000000, got {self.draws!r}")
        for name in ("noise_px",):
            if not (_num(getattr(self, name)) and getattr(self, name) >= 0):
                _fail(f"study.{name}", f"must be a number ≥ 0, got {getattr(self, name)!r}")
        for name in ("tolerance_deg", "tolerance_mm", "dt"):
            if not (_num(getattr(self, name)) and getattr(self, name) > 0):
                _fail(f"study.{name}", f"must be a number > 0, got {getattr(self, name)!r}")
        for name, hi in (("start_rot_deg", 90.0), ("start_trans_mm", None)):
            v = getattr(self, name)
            if not (isinstance(v, (list, tuple)) and len(v) == 2 and all(_num(x) for x in v) and 0 <= v[0] <= v[1]):
                _fail(f"study.{name}", f"must be a range [low, high] with 0 ≤ low ≤ high, got {v!r}")
            if hi is not None and v[1] > hi:
                _fail(f"study.{name}", f"must be at most {hi}, got {v!r}")
            object.__setattr__(self, name, (float(v[0]), float(v[1])))
        s = self.scales
        if not (isinstance(s, (list, tuple)) and s and all(_num(x) and x > 0 for x in s)):
            _fail("study.scales", f"must be a list of numbers > 0, got {s!r}")
        object.__setattr__(self, "scales", tuple(sorted(float(x) for x in s)))
        b = self.block_size
        if b != "auto" and (isinstance(b, bool) or not isinstance(b, int) or b < 1):
            _fail("study.block_size", f"must be an integer ≥ 1 or auto, got {b!r}")
        w = self.workers
        if w != "auto" and (isinstance(w, bool) or not isinstance(w, int) or w < 1):
            _fail("study.workers", f"must be a positive integer or auto, got {w!r}")
        if self.dtype not in ("float32", "float64"):
            _fail("study.dtype", f"must be float32 or float64, got {self.dtype!r}")


def block_size(section: StudySection) -> int:
    """The slots ``study.block_size`` comes to on this process's backend."""
    if section.block_size != "auto":
        return section.block_size
    import jax

    return AUTO_BLOCK.get(jax.default_backend(), 256)


@dataclasses.dataclass(frozen=True)
class WorstCaseSection:
    """The gradient search inside the k-σ box (:func:`jvs.search.worst_case.search`).

    Attributes:
      k_sigma: half-width of the box in standard deviations.
      laws: ``best`` (the verdict's law), ``all``, ``none``, or a list of the study's laws.
      starts, iterations, learning_rate: of the search.
      horizon: steps of each rollout (stop rule off); the search runs in float64 from
        :data:`jvs.search.worst_case.FLOAT64_FROM_STEPS` steps on.
    """

    k_sigma: float = 3.0
    laws: Any = "best"
    starts: int = 8
    iterations: int = 30
    learning_rate: float = 0.3
    horizon: int = 150

    def __post_init__(self):
        if not (_num(self.k_sigma) and self.k_sigma > 0):
            _fail("worst_case.k_sigma", f"must be a number > 0, got {self.k_sigma!r}")
        if isinstance(self.laws, (list, tuple)):
            object.__setattr__(self, "laws", check_names("worst_case.laws", self.laws))
        elif self.laws not in ("best", "all", "none"):
            _fail("worst_case.laws", f"must be best, all, none or a list of recipe or law names, got {self.laws!r}")
        for name in ("starts", "iterations", "horizon"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int) or v < 1:
                _fail(f"worst_case.{name}", f"must be an integer ≥ 1, got {v!r}")
        if not (_num(self.learning_rate) and self.learning_rate > 0):
            _fail("worst_case.learning_rate", f"must be a number > 0, got {self.learning_rate!r}")


#: the parameter groups of the required calibration: their names in a study and in the report
GROUPS = {
    "intrinsics": "intrinsics (fx, fy, cx, cy)",
    "hand_eye_rotation": "hand-eye rotation",
    "hand_eye_translation": "hand-eye translation",
    "distortion": "distortion coefficients",
}


@dataclasses.dataclass(frozen=True)
class RequiredSection:
    """The required calibration: the uncertainty scale s at which the recommended law's certified
    share (the 95 % Wilson lower bound of the share within tolerance) crosses the 99 % target,
    overall (every σ × s) and per parameter group (that group's σ × s, the others as stated), by
    bisection in log s.

    Attributes:
      laws: ``best`` (the verdict's law) or ``none``.
      draws: draws per scale point (the first ones of the scale-1 standard normals; at least 381,
        fewer cannot certify 99 % even with no failure).
      points: the most scale points run per group (s = 1 is shared by the groups): first ×4 or ÷4
        steps from s = 1 until the target is crossed, then geometric bisection.
      resolution: the bisection stops when the bracket's ratio high / low is at most this.
      range: the smallest and largest scale searched.
    """

    laws: str = "best"
    draws: int = 1000
    points: int = 4
    resolution: float = 1.5
    range: tuple = (0.0625, 16.0)

    def __post_init__(self):
        if self.laws not in ("best", "none"):
            _fail("required.laws", f"must be best or none, got {self.laws!r}")
        for name, low in (("draws", 381), ("points", 1)):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int) or v < low:
                why = " (fewer draws cannot certify 99 % even with no failure)" if name == "draws" else ""
                _fail(f"required.{name}", f"must be an integer ≥ {low}{why}, got {v!r}")
        if not (_num(self.resolution) and self.resolution > 1):
            _fail("required.resolution", f"must be a number > 1 (the bracket's ratio), got {self.resolution!r}")
        r = self.range
        if not (isinstance(r, (list, tuple)) and len(r) == 2 and all(_num(x) for x in r) and 0 < r[0] <= 1 <= r[1]):
            _fail("required.range", f"must be [low, high] with 0 < low ≤ 1 ≤ high, got {r!r}")
        object.__setattr__(self, "range", (float(r[0]), float(r[1])))


@dataclasses.dataclass(frozen=True)
class OutputSection:
    dir: str = "runs/certify"
    figures: bool = True


@dataclasses.dataclass(frozen=True)
class Study:
    """A whole certificate: the calibration (files read), target, plant, what to run.

    Attributes:
      camera: the nominal intrinsics and their uncertainty (:class:`jvs.app.calibfiles.CameraCalibration`).
      hand_eye: the nominal hand-eye transform and its uncertainty (:class:`jvs.app.calibfiles.HandEye`).
      target: the target spec (:func:`jvs.app.calibfiles.target_from_spec`) plus ``distance_m``, the
        goal camera's distance along its optical axis to the target's origin.
      plant, study, worst_case, required, output: the sections.
      source: the config file read ("" when built in code).
    """

    camera: calibfiles.CameraCalibration
    hand_eye: calibfiles.HandEye
    target: dict = dataclasses.field(default_factory=lambda: {"kind": "paper", "distance_m": 0.5})
    plant: PlantSection = PlantSection()
    study: StudySection = StudySection()
    worst_case: WorstCaseSection = WorstCaseSection()
    required: RequiredSection = RequiredSection()
    output: OutputSection = OutputSection()
    source: str = ""

    def __post_init__(self):
        t = dict(self.target)
        d = t.get("distance_m", 0.5)
        if not (_num(d) and d > 0):
            _fail("target.distance_m", f"must be a number > 0, got {d!r}")
        t["distance_m"] = float(d)
        object.__setattr__(self, "target", t)
        try:
            calibfiles.target_from_spec(t, "target")
        except calibfiles.CalibFileError as e:
            raise StudyError(str(e)) from None


def _unknown(key: str, name, known) -> None:
    """Refuse an unknown key of the study, with the closest known one (:func:`jvs.app.config.close_match`)."""
    close = cfgmod.close_match(name, known)
    hint = f"did you mean {close!r}? " if close else ""
    _fail(key, f"unknown key ({hint}known: {', '.join(known)})")


def _section(cls, data, name: str):
    if data is None:
        return cls()
    if not isinstance(data, dict):
        _fail(name, f"must be a mapping, got {data!r}")
    known = sorted(f.name for f in dataclasses.fields(cls))
    for k in data:
        if k not in known:
            _unknown(f"{name}.{k}", k, known)
    return cls(**data)


SECTIONS = ("camera", "hand_eye", "target", "plant", "study", "worst_case", "required", "output")


def study_from_dict(data: dict, base_dir: str = ".", source: str = "") -> Study:
    """A :class:`Study` from a parsed certify config; relative file paths are relative to ``base_dir``.

    Sections: ``camera`` (``file``; ``std_px`` [σ_fx, σ_fy, σ_cx, σ_cy] or ``covariance_px2``
    4 × 4 over the file's), ``hand_eye`` (``file``, or the keys of a hand-eye file inline;
    ``rotation_std_deg``, ``translation_std_mm`` over the file's; or ``identity``, spelled out),
    ``target`` (:func:`jvs.app.calibfiles.target_from_spec`, ``distance_m``), ``plant``, ``study``,
    ``worst_case``, ``output``. A certificate needs its uncertainty stated: the camera's (in its
    file, or ``std_px`` / ``covariance_px2``; ``std_px: 0`` says "known exactly") and the hand-eye's
    rotation and translation σ (in its file or the study; 0 says known exactly).

    Raises:
      StudyError: naming the dotted key (calibration files: the file and its key); an unknown key
      with the closest known one.
    """
    data = copy.deepcopy(data) if data is not None else {}
    if not isinstance(data, dict):
        raise StudyError(f"config must be a mapping at the top level, got {type(data).__name__}")
    data.pop("command", None)
    data.pop("ran_with", None)  # a run folder's record of what it ran with (jvs.runtime.provenance)
    for k in data:
        if k not in SECTIONS:
            close = cfgmod.close_match(k, SECTIONS)
            _fail(
                str(k), f"unknown section ({f'did you mean {close!r}? ' if close else ''}known: {', '.join(SECTIONS)})"
            )

    def resolve(p):
        if not isinstance(p, str) or not p:
            return p
        return p if os.path.isabs(p) else os.path.normpath(os.path.join(base_dir, p))

    try:
        c = data.get("camera") or {}
        if not isinstance(c, dict) or "file" not in c:
            _fail("camera.file", "missing: the camera calibration file (ROS camera_info or OpenCV FileStorage)")
        extra = [k for k in c if k not in ("file", "std_px", "covariance_px2")]
        if extra:
            _unknown(f"camera.{extra[0]}", extra[0], ["covariance_px2", "file", "std_px"])
        camera = calibfiles.read_camera(resolve(c["file"]))
        camera = camera.with_uncertainty(c.get("std_px"), c.get("covariance_px2"), "camera")
        if not camera.uncertainty:
            _fail(
                "camera.std_px",
                f"missing: {c['file']} states no uncertainty of (fx, fy, cx, cy) and a certificate needs it: "
                "give std_px [σ_fx, σ_fy, σ_cx, σ_cy] (px) or covariance_px2 (4×4, px²); std_px: 0 says known exactly",
            )
        h = data.get("hand_eye")
        if h is None:
            _fail(
                "hand_eye",
                "missing: the camera in the tool frame (file, or its keys inline, with rotation_std_deg and "
                "translation_std_mm); write hand_eye: identity for a camera frame that is the tool frame, exactly",
            )
        elif h == "identity":
            hand_eye = calibfiles.HandEye.identity().with_uncertainty(0.0, 0.0, "hand_eye")
        elif not isinstance(h, dict):
            _fail("hand_eye", f"must be a mapping (file, or a hand-eye file's keys) or identity, got {h!r}")
        else:
            over = {k: h[k] for k in ("rotation_std_deg", "translation_std_mm") if k in h}
            if "file" in h:
                extra = [k for k in h if k not in ("file", "rotation_std_deg", "translation_std_mm")]
                if extra:
                    _unknown(f"hand_eye.{extra[0]}", extra[0], ["file", "rotation_std_deg", "translation_std_mm"])
                hand_eye = calibfiles.read_hand_eye(resolve(h["file"]))
            else:
                hand_eye = calibfiles.hand_eye_from_mapping({k: v for k, v in h.items() if k not in over}, "hand_eye")
                if hand_eye.ignored:  # the study's own keys: no format's metadata to read past
                    _unknown(f"hand_eye.{hand_eye.ignored[0]}", hand_eye.ignored[0], sorted(calibfiles.HAND_EYE_KEYS))
            hand_eye = hand_eye.with_uncertainty(
                over.get("rotation_std_deg"), over.get("translation_std_mm"), "hand_eye"
            )
            missing = [k for k in ("rotation_std_deg", "translation_std_mm") if k not in hand_eye.uncertainty]
            if missing:
                _fail(
                    f"hand_eye.{missing[0]}",
                    f"missing: {'its file' if 'file' in h else 'the study'} states no σ of the hand-eye "
                    f"{missing[0].split('_')[0]} and a certificate needs it: give {missing[0]} (a number or one per "
                    "axis; 0 says known exactly)",
                )
        plant = data.get("plant")
        if isinstance(plant, dict) and isinstance(plant.get("file"), str):
            # a path relative to the study (a name of a shipped model where no such file is there)
            near = resolve(plant["file"])
            plant = dict(plant, file=near) if os.path.isfile(near) else plant
        target = dict(data.get("target") or {"kind": "paper"})
        if "file" in target:
            target["file"] = resolve(target["file"])
        study = Study(
            camera=camera,
            hand_eye=hand_eye,
            target=target,
            plant=_section(PlantSection, plant, "plant"),
            study=_section(StudySection, data.get("study"), "study"),
            worst_case=_section(WorstCaseSection, data.get("worst_case"), "worst_case"),
            required=_section(RequiredSection, data.get("required"), "required"),
            output=_section(OutputSection, data.get("output"), "output"),
            source=source,
        )
    except calibfiles.CalibFileError as e:
        raise StudyError(str(e)) from None
    except TypeError as e:
        raise StudyError(f"bad section: {e}") from None
    if study.plant.kind == "mjcf":
        mjcf_model(study.plant)  # the file, its tool and joints, the goal inside the limits
    return study


def mjcf_model(p: PlantSection):
    """The MJCF arm of ``plant`` (:func:`jvs.plants.mjcf.load`); :class:`StudyError` naming the
    ``plant`` key and the file (a missing file or name, the goal outside the joint limits)."""
    from jvs.app import factory
    from jvs.plants import mjcf

    rad = lambda v: None if v is None else np.deg2rad(np.asarray(v, np.float64))  # noqa: E731
    try:
        return mjcf.load(p.file, p.tool, p.joints, qd_max=rad(p.qd_max_deg_s), q_nom=rad(p.q_nom_deg))
    except mjcf.ModelError as e:
        raise StudyError(f"plant.{factory.MJCF_CONFIG_KEYS.get(e.key, e.key)}: {e.detail}") from None


def load_study(path: str, overrides=()) -> Study:
    """Read a certify config file plus dotted overrides (``study.draws=200``)."""
    from jvs.app import config

    try:
        data = config.read_yaml(path)
        data = {} if data is None else data
        for o in overrides:
            key, value = config.parse_override(o)
            node = data
            parts = key.split(".")
            for p in parts[:-1]:
                if not isinstance(node.setdefault(p, {}), dict):
                    _fail(key, f"cannot set a sub-key of {p!r}, which is not a mapping")
                node = node[p]
            node[parts[-1]] = value
    except config.ConfigError as e:
        raise StudyError(str(e)) from None
    return study_from_dict(data, os.path.dirname(os.path.abspath(path)), source=path)


def study_dict(study: Study) -> dict:
    """The resolved study as plain data (the run folder's ``config.yaml``; ``jvs certify`` runs it
    again): the calibration files, their uncertainty and every section, defaults spelled out."""
    c, h = study.camera, study.hand_eye
    d = dict(
        command="certify",
        camera=dict(file=os.path.abspath(c.source), std_px=[float(x) for x in c.std]),
        hand_eye=dict(
            camera_in_tool=[[float(v) for v in row] for row in h.matrix()],
            rotation_std_deg=[float(x) for x in np.rad2deg(h.rot_std_rad)],
            translation_std_mm=[float(x) for x in 1e3 * h.trans_std_m],
        ),
        target=dict(study.target),
    )
    if np.any(c.cov != np.diag(np.diag(c.cov))):  # correlated: the whole covariance
        d["camera"] = dict(file=os.path.abspath(c.source), covariance_px2=[[float(v) for v in row] for row in c.cov])
    for name in ("plant", "study", "worst_case", "required", "output"):
        sec = getattr(study, name)
        d[name] = {f.name: report.plain(getattr(sec, f.name)) for f in dataclasses.fields(sec)}
    assert set(d) - {"command"} <= set(SECTIONS)
    return d


def prepare_out(study: Study, force: bool) -> str:
    """Check the run folder ``study.output.dir`` for a certificate of ``study``
    (:func:`jvs.app.report.prepare_folder`: a folder of another run or another study is refused
    naming the keys that differ, unless ``force``); :class:`StudyError`. Returns the folder."""
    return report.prepare_folder(study.output.dir, study_dict(study), force, error=StudyError)
