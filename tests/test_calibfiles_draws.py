"""jvs.app.calibfiles.draws: true calibrations drawn around the nominal one, from standard
normals whose draw i does not depend on how many are drawn; the frames of the mount error."""

from __future__ import annotations

import numpy as np
import pytest

from jvs.app.calibfiles import draws as dr
from jvs.app.calibfiles.camera import CameraCalibration
from jvs.app.calibfiles.hand_eye import HandEye

A = np.array([[500.0, 0.0, 320.0], [0.0, 510.0, 240.0], [0.0, 0.0, 1.0]])
CAMERA = CameraCalibration(640, 480, A, cov=np.diag([4.0, 9.0, 1.0, 16.0]), uncertainty=("std_px",))
#: the camera turned 90° about the tool's z
R_NOM = np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])
HAND_EYE = HandEye(R_NOM, np.array([0.03, 0.0, 0.05]), rot_std_rad=np.full(3, 0.01), trans_std_m=np.full(3, 2e-3))


def _z(**cols) -> np.ndarray:
    z = np.zeros((1, 10))
    for i, v in cols.items():
        z[0, int(i[1:])] = v
    return z


def test_covariance_root():
    g = np.random.default_rng(0).normal(size=(4, 2))
    for cov in (np.diag([4.0, 9.0, 1.0, 16.0]), g @ g.T):  # full rank and rank 2
        s = dr.covariance_root(cov)
        np.testing.assert_allclose(s @ s.T, cov, atol=1e-12)


def test_standard_normals_do_not_depend_on_n_or_width():
    z = dr.standard_normals(5, seed=3)
    assert z.shape == (5, 10) and z.dtype == np.float64
    np.testing.assert_array_equal(dr.standard_normals(2, seed=3), z[:2])  # draw i from fold_in(key, i)
    wide = dr.standard_normals(5, seed=3, width=15)
    np.testing.assert_array_equal(wide[:, :10], z)
    assert not np.array_equal(dr.standard_normals(5, seed=4), z)
    for bad in (-1, 1.5, True):
        with pytest.raises(ValueError, match=f"seed must be a non-negative integer, got {bad!r}"):
            dr.standard_normals(5, seed=bad)
    with pytest.raises(ValueError, match="n must be a positive integer, got 0"):
        dr.standard_normals(0, seed=0)


def test_zero_normals_are_the_nominal_calibration():
    d = dr.calibrations_from_normals(CAMERA, HAND_EYE, np.zeros((3, 10)))
    np.testing.assert_array_equal(d.a_true, np.broadcast_to(A, (3, 3, 3)))
    np.testing.assert_array_equal(d.r_tilde, np.broadcast_to(np.eye(3), (3, 3, 3)))
    np.testing.assert_array_equal(d.t_tilde, np.zeros((3, 3)))
    np.testing.assert_array_equal(d.sigmas, np.zeros(3))
    assert d.distortion.shape == (3, 0)  # a pinhole: no coefficient drawn


def test_intrinsics_move_by_scale_times_the_covariance_root():
    z = np.array([[1.0, -2.0, 0.0, 0.5, 0, 0, 0, 0, 0, 0], [0.3, 0.1, -1.0, 2.0, 0, 0, 0, 0, 0, 0]])
    one = dr.calibrations_from_normals(CAMERA, HAND_EYE, z, scale=1.0)
    two = dr.calibrations_from_normals(CAMERA, HAND_EYE, z, scale=2.0)
    np.testing.assert_allclose(two.d_intrinsics, 2.0 * one.d_intrinsics)
    # the Mahalanobis radius of the intrinsics' error is s·|z[:4]|: distributed as N(0, s² Σ)
    m = np.einsum("ni,ij,nj->n", two.d_intrinsics, np.linalg.inv(CAMERA.cov), two.d_intrinsics)
    np.testing.assert_allclose(np.sqrt(m), 2.0 * np.linalg.norm(z[:, :4], axis=1))
    p = CAMERA.params + two.d_intrinsics
    np.testing.assert_allclose(two.a_true[:, 0, 0], p[:, 0])
    np.testing.assert_allclose(two.a_true[:, 1, 2], p[:, 3])
    np.testing.assert_array_equal(two.a_true[:, 0, 1], 0.0)
    np.testing.assert_array_equal(two.a_true[:, 2], np.broadcast_to([0.0, 0.0, 1.0], (2, 3)))
    assert two.scale == 2.0
    np.testing.assert_allclose(two.sigmas, np.linalg.norm(z, axis=1))


def test_hand_eye_errors_give_the_mount_error_of_eq_11():
    # δθ about the camera's x only: R̃ = exp(δθ)ᵀ, a rotation of -δθ about x
    d = dr.calibrations_from_normals(CAMERA, HAND_EYE, _z(z4=2.0))
    np.testing.assert_allclose(d.d_rot, [[0.02, 0.0, 0.0]])
    c, s = np.cos(0.02), np.sin(0.02)
    np.testing.assert_allclose(d.r_tilde[0], [[1, 0, 0], [0, c, s], [0, -s, c]], atol=1e-15)
    np.testing.assert_allclose(d.t_tilde, np.zeros((1, 3)))
    # δt along the tool's x: the true camera sits δt further; in the nominal camera frame that is
    # R_nomᵀ δt = (0, -δ, 0), and T̃ = -R̃ R_nomᵀ δt = (0, δ, 0) with R̃ = I
    d = dr.calibrations_from_normals(CAMERA, HAND_EYE, _z(z7=1.5))
    np.testing.assert_allclose(d.d_trans, [[3e-3, 0.0, 0.0]])
    np.testing.assert_allclose(d.t_tilde, [[0.0, 3e-3, 0.0]], atol=1e-15)
    np.testing.assert_array_equal(d.r_tilde[0], np.eye(3))


def test_draw_calibrations_is_the_normals_of_its_seed():
    d = dr.draw_calibrations(CAMERA, HAND_EYE, 6, seed=11, scale=0.5)
    e = dr.calibrations_from_normals(CAMERA, HAND_EYE, dr.standard_normals(6, 11), 0.5)
    np.testing.assert_array_equal(d.a_true, e.a_true)
    np.testing.assert_array_equal(d.t_tilde, e.t_tilde)
    for r in d.r_tilde:
        np.testing.assert_allclose(r.T @ r, np.eye(3), atol=1e-14)


def test_refusals():
    with pytest.raises(
        ValueError, match=r"z must be \(n, 10\) standard normals \(normals_width\(camera\)\), got shape \(2, 9\)"
    ):
        dr.calibrations_from_normals(CAMERA, HAND_EYE, np.zeros((2, 9)))
    with pytest.raises(ValueError, match="scale must be a finite number ≥ 0, got -1.0"):
        dr.calibrations_from_normals(CAMERA, HAND_EYE, np.zeros((1, 10)), -1.0)
    z = np.zeros((2, 10))
    z[0, :4], z[1, :4] = -1.0, 1.0  # one of the two moves fx by -2 px × 300
    with pytest.raises(ValueError, match=r"uncertainty scale 300.0: draw [01] has a focal length ≤ 0"):
        dr.calibrations_from_normals(CAMERA, HAND_EYE, z, 300.0)


def test_normals_width_counts_the_distortion_with_a_stated_sigma():
    assert dr.normals_width(CAMERA) == 10
    lens = CameraCalibration(640, 480, A, distortion=(0.1, 0, 0, 0, 0))
    assert dr.normals_width(lens) == 10  # coefficients without σ: nothing to draw
    assert (
        dr.normals_width(CameraCalibration(640, 480, A, distortion=(0.1, 0, 0, 0, 0), distortion_std=(0.01,) * 5)) == 15
    )


def test_describe():
    d = dr.describe(CAMERA, HAND_EYE)
    assert d["camera"]["std_px"] == dict(fx=2.0, fy=3.0, cx=1.0, cy=4.0)
    assert (d["camera"]["fx"], d["camera"]["cy"], d["camera"]["distortion_shift_px"]) == (500.0, 240.0, 0.0)
    assert d["hand_eye"]["translation_m"] == [0.03, 0.0, 0.05]
    np.testing.assert_allclose(d["hand_eye"]["rotation_std_deg"], np.rad2deg([0.01] * 3))
    np.testing.assert_allclose(d["hand_eye"]["translation_std_mm"], [2.0, 2.0, 2.0])
