"""jvs.app.calibfiles.hand_eye: the camera in the tool frame from every spelling of the transform
(the same HandEye from each), its uncertainty, and refusals naming the key and the value."""

from __future__ import annotations

import numpy as np
import pytest

from jvs.app.calibfiles import formats
from jvs.app.calibfiles import hand_eye as he

#: a rotation of 90° about z (x → y) and a translation (m): the shipped test files' transform
ROT = np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])
TRANS = np.array([0.03, -0.01, 0.04])
S = float(np.sqrt(0.5))
HOMOGENEOUS = [[0.0, -1.0, 0.0, 0.03], [1.0, 0.0, 0.0, -0.01], [0.0, 0.0, 1.0, 0.04], [0.0, 0.0, 0.0, 1.0]]

FORMS = {
    "camera_in_tool": {"camera_in_tool": HOMOGENEOUS},
    "translation_quaternion": {"translation": TRANS.tolist(), "quaternion": {"x": 0.0, "y": 0.0, "z": S, "w": S}},
    "quaternion_xyzw": {"translation": TRANS.tolist(), "quaternion_xyzw": [0.0, 0.0, S, S]},
    "easy_handeye": {"transformation": {"x": 0.03, "y": -0.01, "z": 0.04, "qx": 0.0, "qy": 0.0, "qz": S, "qw": S}},
    "cam2gripper": {"R_cam2gripper": ROT.tolist(), "t_cam2gripper": [[0.03], [-0.01], [0.04]]},
}


@pytest.mark.parametrize("form", list(FORMS))
def test_every_form_gives_the_same_transform(form):
    h = he.hand_eye_from_mapping(FORMS[form], "he.yaml")
    np.testing.assert_allclose(h.rot, ROT, atol=1e-12)
    np.testing.assert_allclose(h.trans, TRANS, atol=1e-15)
    assert h.source == "he.yaml" and h.uncertainty == () and h.ignored == ()
    np.testing.assert_array_equal(h.rot_std_rad, np.zeros(3))  # nothing stated: known exactly
    np.testing.assert_allclose(h.matrix(), HOMOGENEOUS, atol=1e-12)


def test_quaternion_to_rotation_known_values():
    np.testing.assert_allclose(he.quaternion_to_rotation([0.0, 0.0, S, S], "q", "q"), ROT, atol=1e-12)
    np.testing.assert_allclose(he.quaternion_to_rotation([0.0, 0.0, 0.0, 1.0], "q", "q"), np.eye(3))
    # 180° about x: y → -y, z → -z
    np.testing.assert_allclose(he.quaternion_to_rotation([1.0, 0.0, 0.0, 0.0], "q", "q"), np.diag([1.0, -1.0, -1.0]))
    # q and -q are the same rotation; a norm within 1e-3 of 1 is normalised
    q = np.array([0.1, -0.2, 0.3, 0.9])
    q /= np.linalg.norm(q)
    r = he.quaternion_to_rotation(q, "q", "q")
    np.testing.assert_allclose(he.quaternion_to_rotation(-q, "q", "q"), r)
    np.testing.assert_allclose(he.quaternion_to_rotation(1.0005 * q, "q", "q"), r, atol=1e-12)
    np.testing.assert_allclose(r.T @ r, np.eye(3), atol=1e-12)
    assert np.linalg.det(r) == pytest.approx(1.0)
    with pytest.raises(
        formats.CalibFileError, match=r"he.yaml: quaternion: expected a unit quaternion \(x, y, z, w\), got norm 2"
    ):
        he.quaternion_to_rotation([0.0, 0.0, 0.0, 2.0], "he.yaml", "quaternion")


def test_a_rotation_with_few_digits_is_projected_onto_so3():
    rounded = np.round(he.quaternion_to_rotation([0.1, -0.2, 0.3, 0.927], "q", "q"), 6)
    h = he.hand_eye_from_mapping({"R_cam2gripper": rounded.tolist(), "t_cam2gripper": [0, 0, 0]}, "he")
    np.testing.assert_allclose(h.rot.T @ h.rot, np.eye(3), atol=1e-14)
    np.testing.assert_allclose(h.rot, rounded, atol=1e-5)


def test_uncertainty_from_the_mapping_and_with_uncertainty():
    h = he.hand_eye_from_mapping(
        dict(FORMS["camera_in_tool"], rotation_std_deg=0.5, translation_std_mm=[1, 2, 3]), "he"
    )
    np.testing.assert_allclose(h.rot_std_rad, np.deg2rad([0.5, 0.5, 0.5]))
    np.testing.assert_allclose(h.trans_std_m, [1e-3, 2e-3, 3e-3])
    assert h.uncertainty == ("rotation_std_deg", "translation_std_mm")
    again = h.with_uncertainty(rotation_std_deg=[0.0, 1.0, 2.0])  # replaces; translation kept
    np.testing.assert_allclose(again.rot_std_rad, np.deg2rad([0.0, 1.0, 2.0]))
    np.testing.assert_allclose(again.trans_std_m, h.trans_std_m)
    assert again.uncertainty == h.uncertainty  # each name once
    assert he.HandEye.identity().with_uncertainty(None, None).uncertainty == ()
    np.testing.assert_array_equal(he.HandEye.identity().matrix(), np.eye(4))


@pytest.mark.parametrize(
    "rot, trans, message",
    [
        (-1.0, None, "rotation_std_deg: expected numbers in [0, 90) degrees, got [-1.0, -1.0, -1.0]"),
        (90.0, None, "rotation_std_deg: expected numbers in [0, 90) degrees, got [90.0, 90.0, 90.0]"),
        (None, [1.0, -2.0, 0.0], "translation_std_mm: expected numbers ≥ 0 (mm), got [1.0, -2.0, 0.0]"),
        ([1.0, 2.0], None, "rotation_std_deg: expected 3 numbers (or one), got 2"),
    ],
)
def test_with_uncertainty_refusals(rot, trans, message):
    with pytest.raises(formats.CalibFileError) as e:
        he.HandEye.identity().with_uncertainty(rot, trans, "study.yaml: hand_eye")
    assert str(e.value) == f"study.yaml: hand_eye: {message}"


@pytest.mark.parametrize(
    "mapping, message",
    [
        ({}, "camera_in_tool: missing: expected the camera in the tool frame"),
        (
            dict(FORMS["camera_in_tool"], **FORMS["easy_handeye"]),
            "transformation: the transform is given twice (camera_in_tool, transformation): keep one",
        ),
        (
            {"camera_in_tool": [row for row in HOMOGENEOUS[:3]] + [[0.0, 0.0, 1.0, 1.0]]},
            "camera_in_tool: the last row of a homogeneous transform must be [0, 0, 0, 1], got [0.0, 0.0, 1.0, 1.0]",
        ),
        (
            {"camera_in_tool": [[-1.0, 0, 0, 0], [0, 1.0, 0, 0], [0, 0, 1.0, 0], [0, 0, 0, 1.0]]},
            "camera_in_tool: expected a rotation (RᵀR = I, det R = +1)",
        ),
        ({"transformation": [0.0] * 7}, "transformation: expected a mapping {x, y, z, qx, qy, qz, qw}, got"),
        (
            {"transformation": {"x": 0.0, "y": 0.0, "z": 0.0}},
            "transformation: expected {x, y, z, qx, qy, qz, qw}, missing qx, qy, qz, qw",
        ),
        (
            {"transformation": {"x": "a", "y": 0, "z": 0, "qx": 0, "qy": 0, "qz": 0, "qw": 1}},
            "transformation: expected numbers, got",
        ),
        (
            {"translation": [0, 0, 0]},
            "quaternion: missing: translation needs a quaternion {x, y, z, w} (or quaternion_xyzw)",
        ),
        (
            {"translation": [0, 0, 0], "quaternion": {"x": 0, "y": 0, "w": 1}},
            "quaternion: expected {x, y, z, w}, missing z",
        ),
        (
            {"translation": [0, 0, 0], "quaternion": {"x": 0, "y": 0, "z": True, "w": 1}},
            "quaternion: expected numbers x, y, z, w",
        ),
        ({"R_cam2gripper": ROT.tolist()}, "t_cam2gripper: missing: R_cam2gripper needs t_cam2gripper (3 numbers, m)"),
        (
            {"translation": [30.0, -10.0, 40.0], "quaternion_xyzw": [0, 0, 0, 1]},
            "translation: the camera is 51 m from the flange: translation is in metres",
        ),
    ],
)
def test_hand_eye_from_mapping_refusals(mapping, message):
    with pytest.raises(formats.CalibFileError) as e:
        he.hand_eye_from_mapping(mapping, "he.yaml")
    assert str(e.value).startswith(f"he.yaml: {message}"), str(e.value)


def test_read_hand_eye_keeps_the_metadata_it_reads_past(tmp_path):
    p = tmp_path / "he.yaml"
    p.write_text(
        "eye_on_hand: true\nrobot_effector_frame: tool0\n"
        "transformation: {x: 0.03, y: -0.01, z: 0.04, qx: 0.0, qy: 0.0, qz: 0.7071067811865476, qw: 0.7071067811865476}\n"
        "rotation_std_deg: 0.2\n"
    )
    h = he.read_hand_eye(str(p))
    np.testing.assert_allclose(h.rot, ROT, atol=1e-12)
    assert h.source == str(p) and h.ignored == ("eye_on_hand", "robot_effector_frame")
    assert h.uncertainty == ("rotation_std_deg",)
    np.testing.assert_array_equal(h.trans_std_m, np.zeros(3))
