"""jvs.app.calibfiles.targets: a study's target from its spec (known corner positions), and
refusals naming the key."""

from __future__ import annotations

import numpy as np
import pytest

from jvs.app.calibfiles import targets as tg
from jvs.app.calibfiles.formats import CalibFileError


def test_chessboard_points_known_values():
    p = tg.chessboard_points(3, 2, 0.1)
    expected = [
        [-0.1, -0.05, 0.0],
        [0.0, -0.05, 0.0],
        [0.1, -0.05, 0.0],
        [-0.1, 0.05, 0.0],
        [0.0, 0.05, 0.0],
        [0.1, 0.05, 0.0],
    ]
    np.testing.assert_allclose(p, expected, atol=1e-15)  # centred, in z = 0, row-major


def test_every_kind():
    board = tg.target_from_spec({"kind": "chessboard", "cols": 4, "rows": 3, "square_m": 0.02})
    np.testing.assert_allclose(np.asarray(board.corners), tg.chessboard_points(4, 3, 0.02), atol=1e-7)
    square = np.asarray(tg.target_from_spec({"kind": "square", "side_m": 0.2}).corners)
    assert square.shape == (4, 3)
    np.testing.assert_allclose(np.abs(square[:, :2]), 0.1, atol=1e-7)
    np.testing.assert_allclose(square[:, 2], 0.0)
    four = tg.target_from_spec({"kind": "paper", "n_directions": 4})
    six = tg.target_from_spec({})  # the paper's target with 6 directions by default
    assert np.asarray(four.directions).shape[0] == 4 and np.asarray(six.directions).shape[0] == 6
    big = tg.target_from_spec({"kind": "paper", "scale": 2.0, "distance_m": 0.5})  # distance_m: the study's key
    np.testing.assert_allclose(np.asarray(big.corners), 2.0 * np.asarray(six.corners), rtol=1e-6)
    pts = [[0.0, 0.0, 0.0], [0.1, 0.0, 0.0], [0.0, 0.1, 0.02]]
    np.testing.assert_allclose(
        np.asarray(tg.target_from_spec({"kind": "points", "points": pts}).corners), pts, atol=1e-7
    )


def test_points_from_a_file(tmp_path):
    f = tmp_path / "pts.yml"
    f.write_text(
        "%YAML:1.0\npoints: !!opencv-matrix\n  rows: 3\n  cols: 3\n  dt: d\n  data: [0, 0, 0, 0.1, 0, 0, 0, 0.1, 0]\n"
    )
    t = tg.target_from_spec({"kind": "points", "file": str(f)})
    np.testing.assert_allclose(np.asarray(t.corners), [[0, 0, 0], [0.1, 0, 0], [0, 0.1, 0]], atol=1e-7)
    f.write_text("corners: [[0, 0, 0]]\n")
    with pytest.raises(CalibFileError, match=f"{f}: points: missing: expected an N×3 matrix"):
        tg.target_from_spec({"kind": "points", "file": str(f)})


@pytest.mark.parametrize(
    "spec, message",
    [
        ([1, 2], "kind: expected a mapping with a kind, got [1, 2]"),
        ({"kind": "tag36h11"}, "kind: expected one of ['paper', 'points', 'chessboard', 'square'], got 'tag36h11'"),
        ({"kind": "square", "side": 0.1}, "side: not a key of a 'square' target (its keys: side_m)"),
        ({"kind": "paper", "n_directions": 5}, "n_directions: expected 4 or 6, got 5"),
        ({"kind": "paper", "scale": 0}, "scale: expected a number > 0, got 0"),
        ({"kind": "chessboard", "cols": 1}, "cols: expected an integer ≥ 2, got 1"),
        ({"kind": "chessboard", "square_m": float("inf")}, "square_m: expected a number > 0, got inf"),
        ({"kind": "points"}, "points: a 'points' target needs exactly one of points (an N×3 list) or file"),
        (
            {"kind": "points", "points": [[0, 0, 0]], "file": "x.yml"},
            "points: a 'points' target needs exactly one of points (an N×3 list) or file",
        ),
        (
            {"kind": "points", "points": [[0, 0], [1, 1], [2, 2]]},
            "points: expected an N×3 matrix with N ≥ 3, got shape (3, 2)",
        ),
    ],
)
def test_target_refusals_name_the_key(spec, message):
    with pytest.raises(CalibFileError) as e:
        tg.target_from_spec(spec, "study.yaml: target")
    assert str(e.value) == f"study.yaml: target: {message}"
