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
    with pytest.raises(InputError, match="readable image"):
        calibrate_stereo([tmp_path / "a.png"], [tmp_path / "b.png"])
