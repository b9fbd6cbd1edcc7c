"""StereoRig: loading (YAML, XML, M1/M2 names, rectified form), errors, rectification."""

from __future__ import annotations

import numpy as np
import pytest

from fruitloc.camera import StereoRig, load_rig
from fruitloc.errors import CalibrationError, InputError

K = np.array([[1000.0, 0, 640], [0, 1000, 480], [0, 0, 1]])


def _rot(rx: float, ry: float, rz: float) -> np.ndarray:
    import cv2
    return cv2.Rodrigues(np.array([rx, ry, rz]))[0]


def _write(path, text: str):
    path.write_text("%YAML:1.0\n" + text)
    return path


def _mat(name, rows, cols, data):
    return (f"{name}: !!opencv-matrix\n   rows: {rows}\n   cols: {cols}\n   dt: d\n"
            f"   data: [{', '.join(str(float(v)) for v in data)}]\n")


def _full_rig_text(k1="K1", k2="K2", t=(-0.1, 0, 0), size=(1280, 960)):
    return (f"image_width: {size[0]}\nimage_height: {size[1]}\n" + _mat(k1, 3, 3, K.ravel())
            + _mat("D1", 1, 5, [0] * 5) + _mat(k2, 3, 3, K.ravel()) + _mat("D2", 1, 5, [0] * 5)
            + _mat("R", 3, 3, np.eye(3).ravel()) + _mat("T", 3, 1, t))


def test_save_load_round_trip_yaml_and_xml(tmp_path):
    rig = StereoRig((1280, 960), K, np.array([-0.1, 0.01, 0.001, 0, 0]), K,
                    np.array([-0.12, 0.02, 0, 0.001, 0]), _rot(0.01, -0.02, 0.003),
                    np.array([-0.08, 0.001, 0.002]))
    for name in ("rig.yaml", "rig.xml"):
        rig.save(tmp_path / name)
        back = load_rig(tmp_path / name)
        assert back.image_wh == rig.image_wh
        for attr in ("K1", "D1", "K2", "D2", "R", "T"):
            np.testing.assert_allclose(getattr(back, attr), getattr(rig, attr), atol=1e-12)


def test_opencv_sample_names_m1_m2(tmp_path):
    rig = load_rig(_write(tmp_path / "r.yaml", _full_rig_text("M1", "M2")))
    np.testing.assert_allclose(rig.K1, K)
    assert rig.is_rectified
    assert rig.rectification.baseline_m == pytest.approx(0.1)


def test_rectified_form(tmp_path):
    path = _write(tmp_path / "r.yaml", "image_width: 640\nimage_height: 480\nfx: 500.0\n"
                  "cx: 320.0\ncy: 240.0\nbaseline_m: 0.12\n")
    rect = load_rig(path).rectification
    assert (rect.fx_px, rect.fy_px, rect.cx_px, rect.cy_px, rect.baseline_m) == (500, 500, 320, 240, 0.12)
    np.testing.assert_allclose(rect.left_from_rect, np.eye(3))


@pytest.mark.parametrize("text, needle", [
    (_full_rig_text().replace("D2", "X2"), "D2"),
    (_full_rig_text().replace("image_height: 960\n", ""), "image_height"),
    (_full_rig_text(t=(0.1, 0, 0)), "swapped"),
    (_full_rig_text(t=(0, 0, 0)), "baseline"),
    ("image_width: 640\nimage_height: 480\nfx: 500.0\ncx: 320.0\ncy: 240.0\nbaseline_m: 0.0\n", "baseline_m > 0"),
    ("image_width: 640\nimage_height: 480\nfx: 500.0\ncy: 240.0\nbaseline_m: 0.1\n", "cx"),
    ("image_width: 640\nimage_height: 480\nfx: .nan\ncx: 320.0\ncy: 240.0\nbaseline_m: 0.1\n", "finite"),
])
def test_bad_rigs_are_refused_with_the_key_named(tmp_path, text, needle):
    with pytest.raises(CalibrationError, match=needle):
        load_rig(_write(tmp_path / "bad.yaml", text))


def test_nan_in_a_matrix(tmp_path):
    text = _full_rig_text().replace("data: [1000.0", "data: [.nan", 1)
    with pytest.raises(CalibrationError, match="finite numbers in K1"):
        load_rig(_write(tmp_path / "nan.yaml", text))


def test_missing_and_unparsable_files(tmp_path):
    with pytest.raises(InputError, match="no file"):
        load_rig(tmp_path / "absent.yaml")
    (tmp_path / "junk.yaml").write_text("this: [is not: opencv\n")
    with pytest.raises(CalibrationError):
        load_rig(tmp_path / "junk.yaml")


def test_image_size_checks():
    rig = StereoRig.rectified((64, 48), 50, 32, 24, 0.1)
    ok = np.zeros((48, 64, 3), np.uint8)
    rig.rectify(ok, ok)
    with pytest.raises(CalibrationError, match="rig's size 64x48"):
        rig.rectify(np.zeros((40, 64, 3), np.uint8), np.zeros((40, 64, 3), np.uint8))
    with pytest.raises(InputError, match="same size"):
        rig.rectify(ok, np.zeros((48, 60, 3), np.uint8))


def test_rectification_aligns_rows_and_maps_back_to_left_frame():
    """A 3D point seen by a rotated, distorted rig lands on one row after rectification, and
    triangulating in the rectified frame then rotating by left_from_rect gives it back."""
    import cv2
    D = np.array([-0.1, 0.02, 0.001, -0.001, 0])
    R = _rot(0.01, 0.015, -0.004)
    T = R @ np.array([-0.09, 0.0, 0.0])
    rig = StereoRig((1280, 960), K, D, K, D, R, T)
    rect = rig.rectification
    point_in_left = np.array([0.12, -0.05, 0.9])
    uv_left = cv2.projectPoints(point_in_left[None], np.zeros(3), np.zeros(3), K, D)[0].reshape(2)
    rvec = cv2.Rodrigues(R)[0]
    uv_right = cv2.projectPoints(point_in_left[None], rvec, T, K, D)[0].reshape(2)
    R1, R2 = rect.left_from_rect.T, None
    # rectified pixel coordinates through OpenCV's own undistortPoints with R1/P1 and R2/P2
    _, R2, P1, P2, *_ = cv2.stereoRectify(K, D, K, D, (1280, 960), R, T.reshape(3, 1),
                                          flags=cv2.CALIB_ZERO_DISPARITY, alpha=0.0)
    ul = cv2.undistortPoints(uv_left[None, None], K, D, R=R1, P=P1).reshape(2)
    ur = cv2.undistortPoints(uv_right[None, None], K, D, R=R2, P=P2).reshape(2)
    assert abs(ul[1] - ur[1]) < 1e-6
    z = rect.fx_px * rect.baseline_m / (ul[0] - ur[0])
    point_in_rect = np.array([(ul[0] - rect.cx_px) * z / rect.fx_px, (ul[1] - rect.cy_px) * z / rect.fy_px, z])
    np.testing.assert_allclose(rect.left_from_rect @ point_in_rect, point_in_left, atol=1e-6)
