"""jvs.app.calibfiles.camera: a camera file read into intrinsics, image size, lens and the
uncertainty of each; known values, and refusals naming the file, the key and the value."""

from __future__ import annotations

import numpy as np
import pytest

from jvs.app.calibfiles import camera as cc
from jvs.app.calibfiles.formats import CalibFileError

ROS = """image_width: 640
image_height: 480
camera_name: wrist_camera
camera_matrix: {rows: 3, cols: 3, data: [612.3, 0.5, 318.1, 0.0, 611.8, 241.7, 0.0, 0.0, 1.0]}
distortion_model: plumb_bob
distortion_coefficients: {rows: 1, cols: 5, data: [0.091, -0.213, 0.0012, -0.0008, 0.071]}
"""


def _write(tmp_path, text: str, name: str = "cam.yaml") -> str:
    p = tmp_path / name
    p.write_text(text)
    return str(p)


def test_read_camera_values(tmp_path):
    path = _write(tmp_path, ROS)
    c = cc.read_camera(path)
    np.testing.assert_array_equal(c.a, [[612.3, 0.5, 318.1], [0.0, 611.8, 241.7], [0.0, 0.0, 1.0]])
    assert (c.width, c.height, c.fmt, c.source) == (640, 480, "yaml", path)
    assert c.distortion == (0.091, -0.213, 0.0012, -0.0008, 0.071) and c.distortion_model == "plumb_bob"
    np.testing.assert_array_equal(c.params, [612.3, 611.8, 318.1, 241.7])
    np.testing.assert_array_equal(c.cov, np.zeros((4, 4)))
    assert c.uncertainty == () and c.ignored == ("camera_name",)
    assert c.lens_names() == cc.LENS_COEFFICIENTS["plumb_bob"]
    lens = c.lens()
    assert lens is not None and float(lens.k1) == pytest.approx(0.091) and float(lens.k3) == pytest.approx(0.071)


def test_image_size_as_a_pair_and_four_coefficients(tmp_path):
    c = cc.read_camera(
        _write(
            tmp_path, "K: [[500, 0, 320], [0, 500, 240], [0, 0, 1]]\ncameraResolution: [640, 480]\nD: [0.1, 0, 0, 0]\n"
        )
    )
    assert (c.width, c.height) == (640, 480)
    np.testing.assert_array_equal(c.lens_nominal, [0.1, 0.0, 0.0, 0.0, 0.0])  # k3 = 0 where the file gives 4


def test_eight_opencv_coefficients_are_the_rational_model(tmp_path):
    c = cc.read_camera(
        _write(
            tmp_path,
            "K: [[500, 0, 320], [0, 500, 240], [0, 0, 1]]\nimage_size: [640, 480]\ndist_coeffs: [0.1, 0, 0, 0, 0, 0.01, 0, 0]\n",
        )
    )
    assert c.distortion_model == "rational_polynomial" and len(c.lens_names()) == 8


def test_a_pinhole_has_no_lens(tmp_path):
    c = cc.read_camera(
        _write(tmp_path, "K: [[500, 0, 320], [0, 500, 240], [0, 0, 1]]\nimage_size: [640, 480]\nD: [0, 0, 0, 0, 0]\n")
    )
    assert c.lens_names() == () and c.lens() is None and c.lens_nominal.size == 0
    text = "K: [[500, 0, 320], [0, 500, 240], [0, 0, 1]]\nimage_size: [640, 480]\ndistortion_model: none\n"
    assert cc.read_camera(_write(tmp_path, text, "n.yaml")).lens_names() == ()
    path = _write(tmp_path, ROS.replace("distortion_model: plumb_bob", "distortion_model: none"), "bad.yaml")
    with pytest.raises(
        CalibFileError, match="distortion_coefficients: distortion_model 'none' with non-zero coefficients"
    ):
        cc.read_camera(path)


def test_standard_deviations_of_opencv_extended(tmp_path):
    text = ROS + "std_deviations_intrinsics: [1.0, 2.0, 3.0, 4.0, 0.01, 0.02, 0.001, 0.002, 0.03]\n"
    c = cc.read_camera(_write(tmp_path, text))
    np.testing.assert_allclose(c.std, [1.0, 2.0, 3.0, 4.0])
    np.testing.assert_allclose(c.cov, np.diag([1.0, 4.0, 9.0, 16.0]))
    assert c.distortion_std == (0.01, 0.02, 0.001, 0.002, 0.03)
    np.testing.assert_allclose(np.sqrt(np.diag(c.lens_cov)), [0.01, 0.02, 0.001, 0.002, 0.03])
    assert c.uncertainty == ("std_deviations_intrinsics",)


def test_joint_covariance_over_intrinsics_and_distortion(tmp_path):
    rng = np.random.default_rng(0)
    g = rng.normal(size=(9, 9))
    joint = g @ g.T
    text = ROS + f"intrinsics_covariance: {joint.tolist()}\n"
    c = cc.read_camera(_write(tmp_path, text))
    np.testing.assert_allclose(c.cov, joint[:4, :4])
    np.testing.assert_allclose(c.lens_cov, joint[4:, 4:])
    np.testing.assert_allclose(c.distortion_std, np.sqrt(np.diag(joint)[4:]))
    # a new intrinsics uncertainty replaces the joint one; the distortion keeps its σ
    d = c.with_uncertainty(std=[1.0, 1.0, 2.0, 2.0])
    assert d.joint_cov is None and d.uncertainty == ("std_px",)
    np.testing.assert_allclose(d.cov, np.diag([1.0, 1.0, 4.0, 4.0]))
    np.testing.assert_allclose(np.diag(d.lens_cov), np.diag(joint)[4:])


def test_with_uncertainty():
    c = cc.CameraCalibration(640, 480, np.array([[500.0, 0, 320], [0, 500.0, 240], [0, 0, 1]]))
    np.testing.assert_allclose(c.with_uncertainty(std=2.0).cov, 4.0 * np.eye(4))  # one σ for all four
    cov = np.array([[4.0, 1.0, 0, 0], [1.0, 4.0, 0, 0], [0, 0, 1.0, 0], [0, 0, 0, 1.0]])
    d = c.with_uncertainty(cov=cov.tolist())
    np.testing.assert_array_equal(d.cov, cov)
    assert d.uncertainty == ("covariance_px2",) and c.with_uncertainty() is c
    with pytest.raises(CalibFileError, match="camera: std_px: give either std_px or covariance_px2, not both"):
        c.with_uncertainty(std=1.0, cov=cov)
    with pytest.raises(
        CalibFileError, match=r"camera: std_px: standard deviations must be ≥ 0, got \[1.0, -1.0, 1.0, 1.0\]"
    ):
        c.with_uncertainty(std=[1.0, -1.0, 1.0, 1.0])


def test_check_covariance():
    sym = cc.check_covariance(np.array([[2.0, 1.0 + 1e-12], [1.0, 2.0]]), "f", "cov", 2)
    np.testing.assert_array_equal(sym, sym.T)  # within rounding: symmetrised
    with pytest.raises(CalibFileError, match=r"f: cov: expected a 4×4 covariance, got shape \(2, 2\)"):
        cc.check_covariance(np.eye(2), "f", "cov")
    with pytest.raises(CalibFileError, match="f: cov: a covariance must be symmetric"):
        cc.check_covariance(np.array([[1.0, 0.5], [0.0, 1.0]]), "f", "cov", 2)
    with pytest.raises(
        CalibFileError, match="f: cov: a covariance must be positive semidefinite, smallest eigenvalue -1"
    ):
        cc.check_covariance(np.array([[1.0, 2.0], [2.0, 1.0]]), "f", "cov", 2)
    cc.check_covariance(np.zeros((4, 4)), "f", "cov")  # known exactly: accepted


def test_distortion_shift_px_known_value():
    a = np.array([[500.0, 0, 320], [0, 500.0, 240], [0, 0, 1]])
    c = cc.CameraCalibration(640, 480, a)
    assert cc.distortion_shift_px(c) == 0.0
    # k1 alone moves a point at normalised radius r by k1 r³ (× f px); largest at the corners, r = 400/500
    r = np.hypot(320.0, 240.0) / 500.0
    assert cc.distortion_shift_px(c, [0.1, 0, 0, 0, 0]) == pytest.approx(500.0 * 0.1 * r**3)
    assert cc.distortion_shift_px(c, [0.1]) == pytest.approx(500.0 * 0.1 * r**3)  # missing coefficients: 0
    # tangential p1 at the corner (x, y) = (0.64, 0.48): shift (2 p1 x y, p1 (r² + 2 y²))
    x, y = 0.64, 0.48
    expected = 500.0 * 0.01 * np.hypot(2 * x * y, r**2 + 2 * y * y)
    assert cc.distortion_shift_px(c, [0, 0, 0.01, 0, 0]) == pytest.approx(expected)


@pytest.mark.parametrize(
    "old, new, message",
    [
        (
            "camera_matrix: {rows: 3, cols: 3, data: [612.3, 0.5, 318.1, 0.0, 611.8, 241.7, 0.0, 0.0, 1.0]}\n",
            "",
            "camera_matrix: missing: expected the 3×3 intrinsics",
        ),
        ("image_height: 480\n", "", "image_height: missing: expected the image size in pixels"),
        ("image_width: 640\nimage_height: 480\n", "", "image_width: missing: expected image_width and image_height"),
        ("image_height: 480", "image_height: 8", "image_height: expected an integer ≥ 16, got 8"),
        ("318.1, 0.0, 611.8", "318.1, 1.0, 611.8", "camera_matrix: expected [[fx, s, cx], [0, fy, cy], [0, 0, 1]]"),
        ("612.3, 0.5", "-612.3, 0.5", "camera_matrix: focal lengths must be > 0, got fx=-612.3, fy=611.8"),
        (
            "318.1, 0.0",
            "918.1, 0.0",
            "camera_matrix: the principal point (cx, cy) = (918.1, 241.7) px lies outside the 640×480 image",
        ),
        (
            "distortion_model: plumb_bob",
            "distortion_model: equidistant",
            "distortion_model: 'equidistant' is not simulated",
        ),
    ],
)
def test_read_camera_refusals(tmp_path, old, new, message):
    assert old in ROS
    path = _write(tmp_path, ROS.replace(old, new))
    with pytest.raises(CalibFileError) as e:
        cc.read_camera(path)
    assert str(e.value).startswith(f"{path}: {message}"), str(e.value)


def test_uncertainty_given_twice_and_bad_std(tmp_path):
    path = _write(tmp_path, ROS + "camera_matrix_std_dev: [1, 1, 1, 1]\nstd_deviations_intrinsics: [1, 1, 1, 1]\n")
    with pytest.raises(CalibFileError, match="std_deviations_intrinsics: the intrinsics' uncertainty is given twice"):
        cc.read_camera(path)
    path = _write(tmp_path, ROS + "std_deviations_intrinsics: [1, 1, 1]\n", "s.yaml")
    with pytest.raises(CalibFileError, match=r"std_deviations_intrinsics: expected ≥ 4 numbers .*, got 3"):
        cc.read_camera(path)
    path = _write(tmp_path, ROS + "camera_matrix_std_dev: [1, -1, 1, 1]\n", "n.yaml")
    with pytest.raises(
        CalibFileError, match=r"camera_matrix_std_dev: standard deviations must be ≥ 0, got \[1.0, -1.0, 1.0, 1.0\]"
    ):
        cc.read_camera(path)
