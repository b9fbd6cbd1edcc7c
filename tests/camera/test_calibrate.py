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


# --- rendered boards from a known rig: recovery, outliers, sanity checks, camera_info ---------
import cv2  # noqa: E402
import numpy as np  # noqa: E402

from fruitloc.camera import StereoRig  # noqa: E402
from fruitloc.camera import _calibrate as C  # noqa: E402
from fruitloc.camera._camera_info import write_camera_info  # noqa: E402
from fruitloc.synth._handeye import render_checkerboard  # noqa: E402

K_TRUE = np.array([[700.0, 0, 330], [0, 700, 235], [0, 0, 1]])
R_TRUE = cv2.Rodrigues(np.array([0.01, -0.03, 0.004]))[0]
T_TRUE = np.array([-0.08, 0.002, 0.001])
BOARD, SQUARE = (9, 6), 0.03


def _render(camera_from_board: np.ndarray):
    return render_checkerboard(K_TRUE, camera_from_board, BOARD, SQUARE)


def _board_pairs(tmp_path, n=10, seed=3, shift_right_px=None):
    """n rendered pairs of the board seen by the rig (K_TRUE both, R_TRUE, T_TRUE); pair
    ``shift_right_px[0]``'s right view is moved sideways by ``shift_right_px[1]`` px."""
    rng = np.random.default_rng(seed)
    centre = np.array([(BOARD[0] - 1) * SQUARE / 2, (BOARD[1] - 1) * SQUARE / 2, 0])
    lefts, rights = [], []
    for k in range(n):
        R = cv2.Rodrigues(rng.uniform(-0.45, 0.45, 3) * [1, 1, 0.3])[0]
        t = -R @ centre + [rng.uniform(-0.05, 0.05), rng.uniform(-0.04, 0.04), rng.uniform(0.55, 0.8)]
        left = np.eye(4)
        left[:3, :3], left[:3, 3] = R, t
        right = np.eye(4)
        right[:3, :3], right[:3, 3] = R_TRUE @ R, R_TRUE @ t + T_TRUE
        img_r = _render(right)
        if shift_right_px and k == shift_right_px[0]:
            img_r = cv2.warpAffine(img_r, np.float32([[1, 0, shift_right_px[1]], [0, 1, 0]]),
                                   (640, 480), borderValue=128)
        for side, view, images in (("left", _render(left), lefts), ("right", img_r, rights)):
            images.append(tmp_path / f"{side}{k:02d}.png")
            cv2.imwrite(str(images[-1]), view)
    return lefts, rights


def test_rendered_boards_give_back_the_rig(tmp_path):
    lefts, rights = _board_pairs(tmp_path)
    rig, report = C.calibrate_stereo(lefts, rights, board_inner=BOARD, square_m=SQUARE)
    assert report.rms_px < 0.3 and not report.dropped and not report.problems
    assert np.abs(rig.K1[:2, :3] - K_TRUE[:2, :3]).max() < 3.0      # pixels
    assert rig.T.ravel() == pytest.approx(T_TRUE, abs=0.002)         # metres
    assert report.vertical_offset_px < 0.1
    assert len(report.pair_errors_px) == len(lefts) == len(report.used_index)


def test_an_outlier_pair_is_dropped_and_the_rig_fitted_again(tmp_path):
    lefts, rights = _board_pairs(tmp_path, shift_right_px=(4, 6.0))
    rig, report = C.calibrate_stereo(lefts, rights, board_inner=BOARD, square_m=SQUARE)
    assert len(report.dropped) == 1 and "right04" in report.dropped[0]
    assert min(report.dropped_errors_px[0]) > report.outlier_threshold_px / 2
    assert 4 not in report.used_index and report.rms_px < 0.3
    assert rig.T.ravel() == pytest.approx(T_TRUE, abs=0.002)


def test_an_unreadable_image_loses_its_pair_not_the_calibration(tmp_path, capsys):
    lefts, rights = _board_pairs(tmp_path, n=7)
    rights[3].write_bytes(b"")
    rig, report = C.calibrate_stereo(lefts, rights, board_inner=BOARD, square_m=SQUARE)
    assert [p for p, _ in report.unreadable] == [f"{lefts[3]} + {rights[3]}"]
    assert "empty file" in report.unreadable[0][1] and 3 not in report.used_index
    assert len(report.used) == 6 and rig.T.ravel() == pytest.approx(T_TRUE, abs=0.002)
    assert report.to_dict()["unreadable"][0]["pair"] == report.unreadable[0][0]
    args = ["calibrate", "--left", str(tmp_path / "left*.png"), "--right",
            str(tmp_path / "right*.png"), "--square-m", str(SQUARE), "--out",
            str(tmp_path / "rig.yaml")]
    assert main(args) == 0 and "skipped (unreadable)" in capsys.readouterr().err
    # a report "folder" that is a file is refused before anything is written
    (tmp_path / "taken").write_text("")
    (tmp_path / "rig.yaml").unlink()
    assert main(args + ["--report", str(tmp_path / "taken")]) == 2
    assert "expected --report to be a folder" in capsys.readouterr().err
    assert not (tmp_path / "rig.yaml").exists()


def test_sanity_checks_name_the_mistake_and_force_writes_anyway(tmp_path, capsys):
    lefts, rights = _board_pairs(tmp_path, n=4)
    with pytest.raises(CalibrationError, match="square size in metres\\? you gave 30"):
        C.calibrate_stereo(lefts, rights, board_inner=BOARD, square_m=30)
    with pytest.raises(CalibrationError, match="at least 6 pairs, got 4"):
        C.calibrate_stereo(lefts, rights, board_inner=BOARD, square_m=SQUARE)
    _, report = C.calibrate_stereo(lefts, rights, board_inner=BOARD, square_m=SQUARE, force=True)
    assert report.problems == (report.problems[0],) and "6 pairs" in report.problems[0]
    problems = C._problems(rms_px=1.7, baseline_m=80.0, n_pairs=12, square_m=25)
    assert "you gave 25" in problems[0] and "1.700 px" in problems[1]
    assert not C._problems(rms_px=0.3, baseline_m=0.06, n_pairs=12, square_m=0.025)
    args = ["calibrate", "--left", str(tmp_path / "left*.png"), "--right",
            str(tmp_path / "right*.png"), "--board", "9x6", "--square-m", "0.03", "--out",
            str(tmp_path / "rig.yaml")]
    assert main(args) == 2 and "at least 6 pairs" in capsys.readouterr().err
    assert not (tmp_path / "rig.yaml").exists()
    assert main(args + ["--force"]) == 0 and "warning (--force)" in capsys.readouterr().err
    assert load_rig(tmp_path / "rig.yaml").image_wh == (640, 480)


def test_report_and_camera_info_from_the_command(tmp_path, capsys):
    import json

    lefts, rights = _board_pairs(tmp_path, n=6, shift_right_px=(2, 6.0))
    out = tmp_path / "out"
    assert main(["calibrate", "--left", str(tmp_path / "left*.png"), "--right",
                 str(tmp_path / "right*.png"), "--square-m", str(SQUARE), "--out",
                 str(out / "rig.yaml"), "--report", str(out / "report"), "--camera-info",
                 str(out / "ci"), "--force"]) == 0
    printed = capsys.readouterr()
    assert "rectified vertical offset" in printed.out and "dropped as an outlier" in printed.err
    doc = json.loads((out / "report" / "report.json").read_text())
    assert len(doc["pairs"]) == 5 and len(doc["dropped"]) == 1 and doc["vertical_offset_px"] < 0.1
    assert cv2.imread(str(out / "report" / "pair_errors.png")) is not None
    pair = cv2.imread(str(out / "report" / "rectified_00.jpg"))
    assert pair.shape == (480, 1280, 3)
    # numbered by input position: the dropped pair 2 leaves a gap
    assert sorted(p.name for p in (out / "report").glob("rectified_*.jpg")) == [
        f"rectified_{k:02d}.jpg" for k in (0, 1, 3, 4, 5)]
    from_files, from_info = load_rig(out / "rig.yaml"), load_rig(out / "ci")
    np.testing.assert_allclose(from_info.R, from_files.R, atol=1e-9)
    np.testing.assert_allclose(from_info.T, from_files.T, atol=1e-9)
    np.testing.assert_allclose(from_info.K2, from_files.K2, atol=1e-9)


def test_camera_info_round_trip_and_ros2_field_names(tmp_path):
    D = np.array([0.1, -0.05, 0.001, 0.0, 0.01])
    rig = StereoRig((640, 480), K_TRUE, D, K_TRUE * [[1.01], [1.01], [1]], np.zeros(5),
                    R_TRUE, T_TRUE)
    left, right = write_camera_info(rig, tmp_path / "info")
    back = load_rig(tmp_path / "info")
    np.testing.assert_allclose(back.R, rig.R, atol=1e-12)
    np.testing.assert_allclose(back.T.ravel(), rig.T.ravel(), atol=1e-12)
    np.testing.assert_allclose(back.D1.ravel(), D)
    assert back.rectification.baseline_m == pytest.approx(rig.rectification.baseline_m)
    # sensor_msgs/CameraInfo's own names, flat lists (ros2 topic echo --once /camera_info)
    import yaml

    for path in (left, right):
        doc = yaml.safe_load(path.read_text())
        ros2 = {"width": doc["image_width"], "height": doc["image_height"],
                "distortion_model": doc["distortion_model"]}
        for old, new in (("camera_matrix", "k"), ("distortion_coefficients", "d"),
                         ("rectification_matrix", "r"), ("projection_matrix", "p")):
            ros2[new] = doc[old]["data"]
        (tmp_path / "ros2").mkdir(exist_ok=True)
        (tmp_path / "ros2" / path.name).write_text(yaml.safe_dump(ros2))
    np.testing.assert_allclose(load_rig(tmp_path / "ros2").T.ravel(), rig.T.ravel(), atol=1e-12)
    # broken files: named, one line
    (tmp_path / "ros2" / "right.yaml").write_text("width: 640\nheight: 480\nk: [1, 2]\n")
    with pytest.raises(CalibrationError, match="right.yaml"):
        load_rig(tmp_path / "ros2")
    (tmp_path / "ros2" / "right.yaml").write_text("distortion_model: equidistant\n")
    with pytest.raises(CalibrationError, match="plumb_bob"):
        load_rig(tmp_path / "ros2")


@needs_data
def test_real_pairs_report_meets_the_targets(tmp_path):
    """OpenCV's sample pairs: RMS < 0.5 px and a rectified vertical offset < 0.3 px (issue
    20); pair 02, whose error is four times the median, is the one dropped."""
    lefts, rights = sorted(DATA.glob("left*.jpg")), sorted(DATA.glob("right*.jpg"))
    rig, report = calibrate_stereo(lefts, rights, board_inner=(9, 6), square_m=0.025)
    assert report.rms_px < 0.5 and report.vertical_offset_px < 0.3
    assert [Path(p.split(" + ")[0]).name for p in report.dropped] == ["left02.jpg"]
    files = C.write_calibration_report(tmp_path, rig, report, lefts, rights)
    assert len(files) == 2 + len(report.used)


def _charuco_pairs(tmp_path, n=8, seed=4):
    """n pairs of a 7x5-square ChArUco board (40 mm squares) seen by the known rig, the board
    partly outside the right view in some of them."""
    from fruitloc.camera._calibrate import CharucoBoard

    spec = CharucoBoard((7, 5), 0.04, 0.03)
    px, margin = 60, 30
    tex = spec.opencv().generateImage((7 * px + 2 * margin, 5 * px + 2 * margin),
                                      marginSize=margin)
    s = spec.square_m / px
    A = np.array([[s, 0, -(margin - 0.5) * s], [0, s, -(margin - 0.5) * s], [0, 0, 1]])
    rng = np.random.default_rng(seed)
    centre = np.array([3.5 * spec.square_m, 2.5 * spec.square_m, 0])
    lefts, rights = [], []
    for k in range(n):
        R = cv2.Rodrigues(rng.uniform(-0.45, 0.45, 3) * [1, 1, 0.3])[0]
        t = -R @ centre + [rng.uniform(-0.02, 0.1), rng.uniform(-0.04, 0.04), rng.uniform(0.5, 0.7)]
        for side, (Rv, tv), images in (("left", (R, t), lefts),
                                       ("right", (R_TRUE @ R, R_TRUE @ t + T_TRUE), rights)):
            H = K_TRUE @ np.column_stack([Rv[:, 0], Rv[:, 1], tv]) @ A
            images.append(tmp_path / f"c_{side}{k:02d}.png")
            cv2.imwrite(str(images[-1]), cv2.warpPerspective(tex, H, (640, 480), borderValue=128))
    return spec, lefts, rights


def test_charuco_boards_calibrate_from_partial_views(tmp_path, capsys):
    spec, lefts, rights = _charuco_pairs(tmp_path)
    rig, report = C.calibrate_stereo(lefts, rights, charuco=spec)
    assert report.rms_px < 0.5 and len(report.used) >= 6
    assert np.abs(rig.K1[:2, :3] - K_TRUE[:2, :3]).max() < 4.0
    assert rig.T.ravel() == pytest.approx(T_TRUE, abs=0.003)
    assert main(["calibrate", "--left", str(tmp_path / "c_left*.png"), "--right",
                 str(tmp_path / "c_right*.png"), "--charuco", "--board", "7x5", "--square-m",
                 "0.04", "--marker-m", "0.03", "--out", str(tmp_path / "rig.yaml")]) == 0
    capsys.readouterr()
    base = ["calibrate", "--left", str(tmp_path / "c_left*.png"), "--right",
            str(tmp_path / "c_right*.png"), "--charuco", "--board", "7x5", "--square-m", "0.04",
            "--out", str(tmp_path / "rig2.yaml")]
    assert main(base) == 2 and "--marker-m" in capsys.readouterr().err
    assert main(base + ["--marker-m", "0.05"]) == 2 and "between 0 and" in capsys.readouterr().err
    assert main(base + ["--marker-m", "0.03", "--dictionary", "DICT_9"]) == 2
    assert "dictionary" in capsys.readouterr().err


def test_a_malformed_board_size_names_the_board_form(capsys):
    with pytest.raises(SystemExit):
        main(["calibrate", "--left", "l*.png", "--right", "r*.png", "--square-m", "0.025",
              "--board", "9by6", "--out", "rig.yaml"])
    assert "expected COLSxROWS such as 9x6, got '9by6'" in capsys.readouterr().err
