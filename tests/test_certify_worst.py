"""jvs.app.studies.certify.worst: the k-σ box the worst-case search of a certificate runs in,
and the refusal of a long search without float64. The search and its replay run end to end in
test_certify.py (the module's certificate)."""

from __future__ import annotations

import math
import os

import jax
import numpy as np
import pytest

from jvs.app.studies.certify import schema, worst
from jvs.search import worst_case

DATA = os.path.join(os.path.dirname(__file__), "data")


def _study(**worst_case_section):
    return schema.study_from_dict(
        dict(
            camera=dict(file="ros_camera_info.yaml", std_px=[3.0, 1.0, 2.0, 5.0]),
            hand_eye=dict(file="hand_eye.yaml", rotation_std_deg=[0.1, 0.4, 0.2], translation_std_mm=[1.0, 2.5, 0.5]),
            target=dict(kind="square", side_m=0.12, distance_m=0.4),
            worst_case=worst_case_section,
        ),
        DATA,
    )


def test_the_box_is_k_sigma_of_the_largest_sigma_of_each_group():
    s = _study(k_sigma=2.0)
    b = worst._bounds(s)
    fx, fy = s.camera.a[0, 0], s.camera.a[1, 1]  # 612.3, 611.8 px
    assert b.log_focal == pytest.approx(math.log1p(2.0 * max(3.0 / fx, 1.0 / fy)))
    assert b.pp_px == pytest.approx(2.0 * 5.0)  # max(σ_cx, σ_cy)
    assert b.r_tilde_rad == pytest.approx(2.0 * np.deg2rad(0.4))
    assert b.t_tilde_m == pytest.approx(2.0 * 2.5e-3)
    assert b.skew_px == 0.0  # a calibration file states no skew uncertainty
    wide = worst._bounds(_study(k_sigma=1000.0))
    assert wide.r_tilde_rad == 3.0  # a rotation error stays below π


def test_a_long_search_needs_float64():
    s = _study(horizon=worst_case.FLOAT64_FROM_STEPS)
    with jax.enable_x64(False):
        with pytest.raises(schema.StudyError) as e:
            worst.search_worst(s, None, {}, None, None, "out", None)
    msg = str(e.value)
    assert msg.startswith(f"worst_case.horizon: {worst_case.FLOAT64_FROM_STEPS} steps need float64 gradients")
    assert "enable jax_enable_x64 (the command does) or shorten the horizon" in msg
