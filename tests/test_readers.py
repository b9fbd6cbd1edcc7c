"""The reading layer (:mod:`fruitloc._readers`), the atomic writer (:mod:`fruitloc._io`) and
the rig's plausibility bounds, function by function (issue 17)."""

from __future__ import annotations

import os
import warnings

import cv2
import numpy as np
import pytest

from fruitloc._io import (TEMP_MARK, check_image_suffix, file_mode, remove_stale_temp_files,
                          write_atomic, write_json)
from fruitloc._readers import (MAX_IMAGE_SIDE_PX, check_image_size, decode_image, image_size_wh,
                               read_image)
from fruitloc.camera import StereoRig, check_baseline, check_intrinsics, load_rig
from fruitloc.datasets import rle_decode, rle_encode
from fruitloc.errors import CalibrationError, FruitlocError, FruitlocWarning, InputError

IMAGE = np.dstack([np.tile(np.arange(40, dtype=np.uint8) * 6, (30, 1))] * 3)
IMAGE[..., 2] = 200


def _png() -> bytes:
    return cv2.imencode(".png", IMAGE)[1].tobytes()


def test_read_image_errors_name_the_file(tmp_path):
    (tmp_path / "d.png").mkdir()
    (tmp_path / "e.png").write_bytes(b"")
    (tmp_path / "n.png").write_bytes(b"\x89PNG\r\n\x1a\n" + b"\0" * 30)
    cases = {"d.png": "a folder", "e.png": "empty file", "missing.png": "no file",
             "n.png": "truncated"}
    for name, words in cases.items():
        with pytest.raises(InputError, match=words) as info:
            read_image(tmp_path / name)
        assert name in str(info.value)


def test_png_scan_allows_a_tail_and_finds_truncation(tmp_path):
    data = _png()
    assert decode_image(data + b"\0\0tail").shape == (30, 40, 3)
    for cut in (20, len(data) // 2, len(data) - 3):
        with pytest.raises(InputError, match="truncated"):
            decode_image(data[:cut])
    (tmp_path / "a.png").write_bytes(data)
    assert image_size_wh(tmp_path / "a.png") == (40, 30)


def test_oversized_image_header_is_refused_before_decoding():
    data = bytearray(_png())
    data[16:20] = (MAX_IMAGE_SIDE_PX + 1).to_bytes(4, "big")  # IHDR width
    with pytest.raises(InputError, match="at most"):
        decode_image(bytes(data))


def test_damaged_jpeg_is_a_warning_or_an_error_and_nothing_leaks_to_stderr(capfd):
    data = bytearray(cv2.imencode(".jpg", IMAGE)[1].tobytes())
    data[len(data) // 2:len(data) // 2 + 40] = os.urandom(40)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        try:
            decode_image(bytes(data), "x.jpg")
        except InputError as exc:
            assert "x.jpg" in str(exc)
    assert all(issubclass(w.category, FruitlocWarning) for w in caught)
    assert capfd.readouterr().err == ""


def test_greyscale_reads_as_colour_with_a_warning_and_as_grey_without(tmp_path):
    cv2.imwrite(str(tmp_path / "g.png"), IMAGE[..., 0])
    with pytest.warns(FruitlocWarning, match="greyscale"):
        assert read_image(tmp_path / "g.png").shape == (30, 40, 3)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert read_image(tmp_path / "g.png", as_grey=True).shape == (30, 40)
        assert read_image_colour(tmp_path) is not None


def read_image_colour(tmp_path):
    cv2.imwrite(str(tmp_path / "c.png"), IMAGE)
    return read_image(tmp_path / "c.png")  # a colour image: no warning


def test_check_image_size():
    assert check_image_size(640.0, 480, "x") == (640, 480)
    for w, h in ((0, 10), (10.5, 10), (float("nan"), 1), ("a", 1), (MAX_IMAGE_SIDE_PX + 1, 1),
                 (30000, 30000)):
        with pytest.raises(InputError):
            check_image_size(w, h, "x")


# ----------------------------------------------------------------------------- writer
def test_written_files_get_the_umask_and_temp_files_are_cleaned(tmp_path):
    old = os.umask(0o077)
    try:
        assert file_mode() == 0o600
        write_json(tmp_path / "a.json", {"a": 1})
        assert (tmp_path / "a.json").stat().st_mode & 0o777 == 0o600
    finally:
        os.umask(old)
    os.umask(0o022)
    try:
        write_json(tmp_path / "b.json", {})
        assert (tmp_path / "b.json").stat().st_mode & 0o777 == 0o644
    finally:
        os.umask(old)

    def fails(tmp):
        open(tmp, "w").write("half")
        raise RuntimeError("disk on fire")

    with pytest.raises(RuntimeError):
        write_atomic(tmp_path / "c.json", fails)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.json", "b.json"]


def test_remove_stale_temp_files_only_removes_the_writers_own(tmp_path):
    stale = [f".a.json{TEMP_MARK}abcd1234.json", ".b.png.x1y2z3w4.png", ".c.yaml.abcdefgh.yaml"]
    kept = [".hidden", ".bashrc", "a.json", ".d.json.abcd.json", ".e.json.abcdefgh.png"]
    for name in stale + kept:
        (tmp_path / name).write_text("")
    removed = remove_stale_temp_files(tmp_path)
    assert sorted(p.name for p in removed) == sorted(stale)
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted(kept)


def test_check_image_suffix():
    assert check_image_suffix("a/b.PNG").name == "b.PNG"
    for bad in ("out.xyz", "out", "out.json"):
        with pytest.raises(InputError, match="image format"):
            check_image_suffix(bad)


# ----------------------------------------------------------------------------- rig bounds
def test_intrinsics_bounds_name_the_likely_mistake():
    K = np.array([[800.0, 0, 640], [0, 800, 480], [0, 0, 1]])
    check_intrinsics(K, (1280, 960))
    with pytest.raises(CalibrationError, match="millimetres"):
        check_intrinsics(np.diag([4.0, 4.0, 1.0]) + [[0, 0, 640], [0, 0, 480], [0, 0, 0]],
                         (1280, 960))
    with pytest.raises(CalibrationError, match="another unit"):
        check_intrinsics(np.array([[1e9, 0, 640], [0, 1e9, 480], [0, 0, 1]]), (1280, 960))
    with pytest.raises(CalibrationError, match="transposed"):
        check_intrinsics(K.T, (1280, 960))
    with pytest.raises(CalibrationError, match="fy / fx"):
        check_intrinsics(np.array([[800.0, 0, 640], [0, 100, 480], [0, 0, 1]]), (1280, 960))


def test_baseline_bounds():
    for ok in (0.001, 0.06, 10.0):
        check_baseline(ok)
    with pytest.raises(CalibrationError, match=r"in millimetres \(0.06 m\) or centimetres"):
        check_baseline(60.0)
    with pytest.raises(CalibrationError, match=r"in millimetres \(2 m\)\?"):
        check_baseline(2000.0)
    with pytest.raises(CalibrationError, match="between"):
        check_baseline(1e-300)


def test_programmatic_rigs_are_checked_too():
    K = np.array([[300.0, 0, 160], [0, 300, 120], [0, 0, 1]])
    with pytest.raises(CalibrationError, match="coefficients"):
        StereoRig((320, 240), K, np.zeros(3), K, np.zeros(5), np.eye(3), [-0.06, 0, 0])
    shear = np.eye(3)
    shear[0, 1] = 0.1
    with pytest.raises(CalibrationError, match="rotation"):
        StereoRig((320, 240), K, np.zeros(5), K, np.zeros(5), shear, [-0.06, 0, 0])
    with pytest.raises(CalibrationError, match="baseline"):
        StereoRig.rectified((320, 240), 300.0, 160.0, 120.0, 1e6)


def test_saved_rig_round_trips_with_the_umask(tmp_path):
    rig = StereoRig.rectified((320, 240), 300.0, 160.0, 120.0, 0.06)
    old = os.umask(0o027)
    try:
        rig.save(tmp_path / "rig.yaml")
    finally:
        os.umask(old)
    assert (tmp_path / "rig.yaml").stat().st_mode & 0o777 == 0o640
    assert load_rig(tmp_path / "rig.yaml").baseline_m == pytest.approx(0.06)
    assert [p.name for p in tmp_path.iterdir()] == ["rig.yaml"]


# ----------------------------------------------------------------------------- RLE
def test_rle_string_checks_agree_with_pycocotools():
    rng = np.random.default_rng(0)
    for _ in range(50):
        h, w = (int(v) for v in rng.integers(1, 50, 2))
        mask = rng.random((h, w)) < rng.random()
        assert np.array_equal(rle_decode(rle_encode(mask)), mask)
    rle = rle_encode(np.ones((4, 4), bool))
    for bad in (rle["counts"] + "1", rle["counts"][:-1], "\x00", "~~~", "é"):
        with pytest.raises(FruitlocError):
            rle_decode({"size": [4, 4], "counts": bad})
    with pytest.raises(FruitlocError, match="size"):
        rle_decode({"size": [4], "counts": "0"})
