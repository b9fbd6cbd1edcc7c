"""Stereo calibration on OpenCV's real checkerboard pairs (skipped where ../shared is absent)."""

from __future__ import annotations

from pathlib import Path

import pytest

from fruitloc.camera import load_rig
from fruitloc.camera._calibrate import calibrate_stereo
from fruitloc.cli import main
from fruitloc.errors import CalibrationError, InputError

DATA = Path(__file__).resolve().parents[3] / "shared" / "data" / "opencv-stereo-calib"
needs_data = pytest.mark.skipif(not DATA.is_dir(), reason=f"real stereo pairs not found at {DATA}")


@needs_data
def test_calibration_matches_opencvs_reference(tmp_path):
    out = tmp_path / "rig.yaml"
    code = main(["calibrate", "--left", str(DATA / "left*.jpg"), "--right", str(DATA / "right*.jpg"),
                 "--board", "9x6", "--square-m", "0.025", "--out", str(out)])
    assert code == 0
    rig = load_rig(out)
    # left_intrinsics.yml (OpenCV's reference): fx = fy ~ 535.9 px, cx ~ 342.3, cy ~ 235.6
    assert rig.K1[0, 0] == pytest.approx(535.9, abs=3)
    assert rig.K1[0, 2] == pytest.approx(342.3, abs=3)
    assert rig.K1[1, 2] == pytest.approx(235.6, abs=3)
    assert rig.image_wh == (640, 480)
    assert 0.05 < rig.rectification.baseline_m < 0.15  # a desktop stereo rig, metres


@needs_data
def test_too_few_boards_is_refused():
    lefts = [DATA / "left01.jpg"] * 2
    with pytest.raises(CalibrationError, match="at least 3"):
        calibrate_stereo(lefts, [DATA / "right01.jpg"] * 2, board_inner=(9, 6))
    with pytest.raises(CalibrationError, match="got 0"):
        calibrate_stereo(lefts * 2, [DATA / "right01.jpg"] * 4, board_inner=(7, 5))


def test_bad_arguments(tmp_path):
    with pytest.raises(InputError, match="as many left as right"):
        calibrate_stereo([], [])
    with pytest.raises(InputError, match="square_m > 0"):
        calibrate_stereo(["a.png"], ["b.png"], square_m=0)
    with pytest.raises(InputError, match="no file at"):  # the one image reader's message
        calibrate_stereo([tmp_path / "a.png"], [tmp_path / "b.png"])


@needs_data
def test_real_pair_rectifies_and_triangulates_the_board_to_scale():
    """Known answer on real images: after rectification the board's corners share rows, and
    triangulated neighbours are one 25 mm square apart in the left camera's frame."""
    import cv2
    import numpy as np

    from fruitloc.stereo import rect_to_left, triangulate

    lefts, rights = sorted(DATA.glob("left*.jpg")), sorted(DATA.glob("right*.jpg"))
    rig, _ = calibrate_stereo(lefts, rights, board_inner=(9, 6), square_m=0.025)
    rect = rig.rectification
    left = cv2.imread(str(lefts[0]))
    right = cv2.imread(str(rights[0]))
    left_r, right_r = rig.rectify(left, right)
    found = []
    for image in (left_r, right_r):
        grey = cv2.cvtColor(image, cv2.COLOR_BGR2GRAY)
        ok, corners = cv2.findChessboardCorners(grey, (9, 6))
        assert ok
        corners = cv2.cornerSubPix(grey, corners, (11, 11), (-1, -1),
                                   (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_MAX_ITER, 30, 0.01))
        found.append(corners.reshape(-1, 2))
    row_error_px = np.abs(found[0][:, 1] - found[1][:, 1])
    assert np.median(row_error_px) < 0.5
    points_in_left = rect_to_left(triangulate(found[0], found[1], rect).points_in_rect,
                                  rect.left_from_rect)
    grid = points_in_left.reshape(6, 9, 3)
    neighbours_m = np.linalg.norm(np.diff(grid, axis=1), axis=2)
    assert np.median(neighbours_m) == pytest.approx(0.025, rel=0.02)
