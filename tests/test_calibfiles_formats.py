"""jvs.app.calibfiles.formats: the three file formats parsed to one mapping, matrices and vectors
read from any of their spellings, and every refusal naming the file and the key."""

from __future__ import annotations

import numpy as np
import pytest

from jvs.app.calibfiles import formats as fm

WHERE = "cam.yaml"


def _write(tmp_path, name: str, text: str) -> str:
    p = tmp_path / name
    p.write_text(text)
    return str(p)


# --------------------------------------------------------------------------- load_mapping


def test_plain_yaml_is_yaml(tmp_path):
    data, fmt = fm.load_mapping(_write(tmp_path, "a.yaml", "image_width: 640\nK: [1, 2, 3]\n"))
    assert (data, fmt) == ({"image_width": 640, "K": [1, 2, 3]}, "yaml")


@pytest.mark.parametrize("header", ["%YAML:1.0", "%YAML 1.2"])
def test_opencv_yaml_headers_and_matrix_tag(tmp_path, header):
    text = f"{header}\n---\nK: !!opencv-matrix\n   rows: 2\n   cols: 2\n   dt: d\n   data: [1., 2., 3., 4.]\nn: 3\n"
    data, fmt = fm.load_mapping(_write(tmp_path, "a.yml", text))
    assert fmt == "opencv-yaml" and data["n"] == 3
    assert data["K"] == {"__opencv_matrix__": True, "rows": 2, "cols": 2, "dt": "d", "data": [1.0, 2.0, 3.0, 4.0]}
    np.testing.assert_array_equal(fm.matrix(data["K"], WHERE, "K"), [[1.0, 2.0], [3.0, 4.0]])


def test_a_matrix_tag_without_header_is_opencv_yaml(tmp_path):
    _, fmt = fm.load_mapping(_write(tmp_path, "a.yml", "K: !!opencv-matrix {rows: 1, cols: 1, dt: d, data: [1.]}\n"))
    assert fmt == "opencv-yaml"


def test_opencv_xml_values(tmp_path):
    text = (
        '<?xml version="1.0"?>\n<opencv_storage>\n'
        '<K type_id="opencv-matrix"><rows>2</rows><cols>3</cols><dt>d</dt>\n<data>1 2 3\n 4 5 6.5</data></K>\n'
        '<size>640 480</size>\n<name>"cam 1"</name>\n<count>7</count>\n<scale>0.25</scale>\n'
        "<views><_>1</_><_>2</_></views>\n<words>a b</words>\n<empty></empty>\n"
        "<nested><a>1</a><b>x</b></nested>\n</opencv_storage>\n"
    )
    data, fmt = fm.load_mapping(_write(tmp_path, "a.xml", text))
    assert fmt == "opencv-xml"
    np.testing.assert_array_equal(fm.matrix(data["K"], WHERE, "K"), [[1, 2, 3], [4, 5, 6.5]])
    assert data["K"]["dt"] == "d"
    assert data["size"] == [640, 480] and isinstance(data["size"][0], int)
    assert data["name"] == "cam 1"  # quotes removed
    assert (data["count"], data["scale"]) == (7, 0.25)
    assert data["views"] == [1, 2]  # a sequence of <_> elements is a list
    assert data["words"] == "a b"  # words stay text
    assert data["empty"] is None
    assert data["nested"] == {"a": 1, "b": "x"}


@pytest.mark.parametrize(
    "name, text, message",
    [
        ("bad.yaml", "a: [1, 2\n", "not valid YAML"),
        ("bad.xml", "<opencv_storage><a>1</b></opencv_storage>", "not valid XML"),
        (
            "root.xml",
            "<storage><a>1</a></storage>",
            "XML root must be <opencv_storage> (an OpenCV FileStorage), got <storage>",
        ),
        ("list.yaml", "- 1\n- 2\n", "top level must be a mapping of keys, got list"),
        ("scalar.yaml", "42\n", "top level must be a mapping of keys, got int"),
    ],
)
def test_load_mapping_refusals_name_the_file(tmp_path, name, text, message):
    path = _write(tmp_path, name, text)
    with pytest.raises(fm.CalibFileError) as e:
        fm.load_mapping(path)
    assert str(e.value).startswith(f"{path}: ") and message in str(e.value)


def test_load_mapping_missing_file_and_folder(tmp_path):
    with pytest.raises(fm.CalibFileError, match="nope.yaml: file not found"):
        fm.load_mapping(str(tmp_path / "nope.yaml"))
    with pytest.raises(fm.CalibFileError, match="is a folder, not a calibration file"):
        fm.load_mapping(str(tmp_path))
    p = tmp_path / "latin1.yaml"
    p.write_bytes(b"name: caf\xe9\n")
    with pytest.raises(fm.CalibFileError, match="cannot read"):
        fm.load_mapping(str(p))


def test_empty_xml_storage_is_an_empty_mapping(tmp_path):
    assert fm.load_mapping(_write(tmp_path, "e.xml", "<opencv_storage></opencv_storage>")) == ({}, "opencv-xml")


# --------------------------------------------------------------------------- matrix, vector


@pytest.mark.parametrize(
    "value",
    [
        {"rows": 2, "cols": 2, "data": [1, 2, 3, 4]},  # ROS
        [[1, 2], [3, 4]],  # nested list
        [1, 2, 3, 4],  # flat list, reshaped to the shape asked for
        {"rows": 1, "cols": 4, "data": [1, 2, 3, 4]},  # a 1 × n matrix reshaped
    ],
)
def test_matrix_spellings_agree(value):
    np.testing.assert_array_equal(fm.matrix(value, WHERE, "K", (2, 2)), [[1.0, 2.0], [3.0, 4.0]])


@pytest.mark.parametrize(
    "value, shape, message",
    [
        ({"rows": 2, "data": [1, 2]}, None, "K: expected a matrix as {rows, cols, data}, missing cols"),
        ({"rows": 0, "cols": 2, "data": []}, None, "K: rows and cols must be positive integers, got rows=0, cols=2"),
        ({"rows": 2, "cols": 2, "data": [1, 2, 3]}, None, "K.data: expected rows × cols = 4 numbers, got 3"),
        ({"rows": 1, "cols": 2, "data": ["a", "b"]}, None, "K.data: expected 2 numbers"),
        ([[1, 2], [3]], None, "K: expected a matrix of numbers"),
        ([1.0, float("nan")], None, "K: expected finite numbers, got [1.0, nan]"),
        ([[[1.0]]], None, "K: expected a matrix of numbers"),
        ([[1, 2, 3], [4, 5, 6]], (3, 2), "K: expected a 3×2 matrix, got shape 2×3"),
        (5.0, (3, 3), "K: expected a 3×3 matrix, got shape scalar"),
    ],
)
def test_matrix_refusals_name_file_and_key(value, shape, message):
    with pytest.raises(fm.CalibFileError) as e:
        fm.matrix(value, WHERE, "K", shape)
    assert str(e.value).startswith(f"{WHERE}: {message}"), str(e.value)


def test_vector():
    np.testing.assert_array_equal(fm.vector([[1], [2], [3]], WHERE, "t", 3), [1.0, 2.0, 3.0])  # a 3 × 1 matrix
    np.testing.assert_array_equal(fm.vector(0.5, WHERE, "s", 3, allow_scalar=True), [0.5, 0.5, 0.5])
    with pytest.raises(fm.CalibFileError, match=r"cam.yaml: t: expected 3 numbers, got 2"):
        fm.vector([1, 2], WHERE, "t", 3)
    with pytest.raises(fm.CalibFileError, match=r"s: expected 3 numbers \(or one\), got 2"):
        fm.vector([1, 2], WHERE, "s", 3, allow_scalar=True)
    with pytest.raises(fm.CalibFileError, match="s: expected 3 numbers, got 1"):
        fm.vector(2.0, WHERE, "s", 3)  # one number is broadcast only with allow_scalar


# --------------------------------------------------------------------------- keys


def test_check_keys_ignores_metadata_and_unrelated_keys():
    m = {"camera_matrix": 1, "camera_name": "x", "avg_reprojection_error": 0.2, "my_note": "y"}
    assert fm.check_keys(m, WHERE, fm.CAMERA_KEYS, "a camera file") == (
        "camera_name",
        "avg_reprojection_error",
        "my_note",
    )


def test_check_keys_refuses_a_near_miss_with_the_suggestion():
    with pytest.raises(fm.CalibFileError) as e:
        fm.check_keys({"camera_matrx": 1}, WHERE, fm.CAMERA_KEYS, "a camera file")
    assert str(e.value) == "cam.yaml: camera_matrx: not a key of a camera file (did you mean 'camera_matrix'?)"
    # a near miss of a metadata key is metadata's business, not a refusal
    assert fm.check_keys({"camera_nam": 1}, WHERE, fm.CAMERA_KEYS, "a camera file") == ("camera_nam",)


def test_key_lists_are_disjoint():
    assert not set(fm.METADATA_KEYS) & (set(fm.CAMERA_KEYS) | set(fm.HAND_EYE_KEYS))
    assert not set(fm.CAMERA_KEYS) & set(fm.HAND_EYE_KEYS)
