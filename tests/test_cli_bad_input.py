"""Issue 17: bad input never crashes a run. Each case of the issue through the CLI: exit code 2
and one line on stderr (no traceback), or, in a batch, the item reported and the rest done.

Scenes are rendered small (320x240) so that the file runs in seconds.
"""

from __future__ import annotations

import json
import os
import shutil

import cv2
import numpy as np
import pytest

from fruitloc.cli import main
from fruitloc.errors import InputError
from scene_helpers import SIZE, small_scene


@pytest.fixture(scope="module")
def scene(tmp_path_factory):
    return small_scene(tmp_path_factory.mktemp("scene"), rectified=False)


def _error_line(capsys) -> str:
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("fruitloc: error: "), err
    assert "Traceback" not in err[0]
    return err[0]


def _locate(scene, tmp_path, left=None, right=None, rig=None, *extra):
    return main(["locate", "--left", str(left or scene / "left.png"),
                 "--right", str(right or scene / "right.png"),
                 "--rig", str(rig or scene / "rig.yaml"), "--json", str(tmp_path / "r.json"),
                 *extra])


def _rectified_rig(path, **values):
    fields = {"image_width": SIZE[0], "image_height": SIZE[1], "fx": 320.0, "cx": 160.0,
              "cy": 120.0, "baseline_m": 0.06, **values}
    path.write_text("%YAML:1.0\n" + "".join(f"{k}: {v}\n" for k, v in fields.items()))
    return path


def _edit_rig(scene, path, key, replacement):
    """The scene's rig with entry ``key`` (a matrix) replaced by ``replacement`` lines."""
    lines = (scene / "rig.yaml").read_text().splitlines()
    i = next(k for k, line in enumerate(lines) if line.startswith(f"{key}:"))
    j = next((k for k in range(i + 1, len(lines)) if not lines[k].startswith(" ")), len(lines))
    path.write_text("\n".join(lines[:i] + [replacement] + lines[j:]) + "\n")
    return path


# ----------------------------------------------------------------------------- images
def test_empty_image_file_in_locate_segment_and_data_show(scene, tmp_path, capsys):
    empty = tmp_path / "empty.png"
    empty.write_bytes(b"")
    assert _locate(scene, tmp_path, left=empty) == 2
    assert "empty file (0 bytes)" in _error_line(capsys)
    assert main(["segment", "--image", str(empty), "--out", str(tmp_path / "seg")]) == 2
    assert "empty file (0 bytes)" in _error_line(capsys)
    folder = tmp_path / "lm"
    folder.mkdir()
    (folder / "a.png").write_bytes(b"")
    (folder / "a.json").write_text(json.dumps({"imagePath": "a.png", "imageWidth": 320,
                                               "imageHeight": 240, "shapes": []}))
    assert main(["data", "show", "--format", "labelme", "--input", str(folder),
                 "--out", str(tmp_path / "show")]) == 1  # every image failed
    err = capsys.readouterr().err
    assert "empty file (0 bytes)" in err and "Traceback" not in err


def test_png_with_bytes_after_iend_is_read(scene, tmp_path, capsys):
    left = tmp_path / "left.png"
    left.write_bytes((scene / "left.png").read_bytes() + b"some camera's trailer")
    assert _locate(scene, tmp_path, left=left) == 0
    assert "truncated" not in capsys.readouterr().err


def test_truncated_png_is_still_refused(scene, tmp_path, capsys):
    data = (scene / "left.png").read_bytes()
    left = tmp_path / "left.png"
    left.write_bytes(data[: len(data) // 2])
    assert _locate(scene, tmp_path, left=left) == 2
    assert "truncated" in _error_line(capsys)


def test_corrupt_png_is_one_line_even_when_libpng_prints(scene, tmp_path, capfd):
    data = bytearray((scene / "left.png").read_bytes())
    for i in range(2000, 2100, 7):  # inside the compressed pixels: libpng complains on fd 2
        data[i] ^= 0xFF
    left = tmp_path / "left.png"
    left.write_bytes(bytes(data))
    assert _locate(scene, tmp_path, left=left) == 2
    err = capfd.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("fruitloc: error: ") and "left.png" in err[0], err


def test_greyscale_pair_is_read_with_a_warning(scene, tmp_path, capsys):
    grey = {}
    for side in ("left", "right"):
        grey[side] = tmp_path / f"{side}.png"
        cv2.imwrite(str(grey[side]), cv2.imread(str(scene / f"{side}.png"), cv2.IMREAD_GRAYSCALE))
    assert _locate(scene, tmp_path, grey["left"], grey["right"]) == 0
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 2 and all(e.startswith("fruitloc: warning: ") and "greyscale" in e
                                 for e in err), err


# ----------------------------------------------------------------------------- rigs
@pytest.mark.parametrize("key, replacement, words", [
    ("K1", "K1: [1, 2, 3]", ["!!opencv-matrix", "'K1'", "a list of 3"]),
    ("D1", "D1: none", ["!!opencv-matrix", "'D1'", "the text 'none'"]),
    ("R", "R: {a: 1}", ["!!opencv-matrix", "'R'"]),
    ("T", "T: !!opencv-matrix\n   rows: 100000\n   cols: 100000\n   dt: d\n   data: [1]",
     ["rows and cols from 1 to 16"]),
])
def test_rig_entry_that_is_not_a_matrix(scene, tmp_path, capsys, key, replacement, words):
    rig = _edit_rig(scene, tmp_path / "rig.yaml", key, replacement)
    assert _locate(scene, tmp_path, rig=rig) == 2
    line = _error_line(capsys)
    assert all(w in line for w in words), line


@pytest.mark.parametrize("values, words", [
    ({"baseline_m": "1e-300"}, ["baseline", "between 0.001 and 10 m"]),
    ({"baseline_m": "1e6"}, ["baseline", "1e+06 m"]),
    ({"baseline_m": "60"}, ["in millimetres (0.06 m) or centimetres (0.6 m)?"]),
    ({"image_width": "4000000000"}, ["at most 32768 px", "4000000000x240"]),
    ({"image_width": "320.5"}, ["whole image size"]),
    ({"fx": "1e9"}, ["fx", "between 16 and 32000", "1e+09"]),
    ({"fx": "4.0"}, ["fx", "millimetres?"]),
    ({"cx": "5000"}, ["principal point"]),
    ({"fx": "1000", "baseline_m": "9"}, ["overlap within 10 m"]),
    ({"fx": ".nan"}, ["finite"]),
])
def test_implausible_rectified_rig(scene, tmp_path, capsys, values, words):
    rig = _rectified_rig(tmp_path / "rig.yaml", **values)
    assert _locate(scene, tmp_path, rig=rig) == 2
    line = _error_line(capsys)
    assert all(w in line for w in words), line


def test_implausible_full_rig(scene, tmp_path, capsys):
    # T in millimetres (what a checkerboard measured in mm gives)
    text = (scene / "rig.yaml").read_text()
    mm = _edit_rig(scene, tmp_path / "mm.yaml", "T", "T: !!opencv-matrix\n   rows: 3\n"
                   "   cols: 1\n   dt: d\n   data: [ -68.2, -1.6, -1.1 ]")
    assert _locate(scene, tmp_path, rig=mm) == 2
    assert "in millimetres (0.068" in _error_line(capsys)
    (tmp_path / "wide.yaml").write_text(text.replace("image_width: 320",
                                                     "image_width: 4000000000"))
    assert _locate(scene, tmp_path, rig=tmp_path / "wide.yaml") == 2
    assert "at most 32768 px" in _error_line(capsys)
    # a transposed camera matrix (cx, cy in the last row)
    K = _edit_rig(scene, tmp_path / "kt.yaml", "K1",
                  "K1: !!opencv-matrix\n   rows: 3\n   cols: 3\n   dt: d\n"
                  "   data: [ 320., 0., 0., 0., 320., 0., 160., 120., 1. ]")
    assert _locate(scene, tmp_path, rig=K) == 2
    assert "transposed" in _error_line(capsys)


@pytest.mark.parametrize("content", [b"", b"\x00\x01garbage\xff", b"%YAML:1.0\n- 1\n- 2\n",
                                     b"%YAML:1.0\nimage_width: \x80\x81\n"])
def test_unparsable_rig_files(scene, tmp_path, capsys, content):
    (tmp_path / "rig.yaml").write_bytes(content)
    assert _locate(scene, tmp_path, rig=tmp_path / "rig.yaml") == 2
    assert "rig.yaml" in _error_line(capsys)


# ----------------------------------------------------------------------------- options
def test_annotate_suffix_is_checked_before_anything_is_written(scene, tmp_path, capsys):
    assert _locate(scene, tmp_path, None, None, None, "--annotate", str(tmp_path / "out.xyz")) == 2
    assert "--annotate" in _error_line(capsys)
    assert not (tmp_path / "r.json").exists()


def test_outputs_never_overwrite_inputs(scene, tmp_path, capsys):
    copy = tmp_path / "left.png"
    shutil.copy(scene / "left.png", copy)
    assert main(["locate", "--left", str(copy), "--right", str(scene / "right.png"), "--rig",
                 str(scene / "rig.yaml"), "--json", str(copy)]) == 2
    assert "overwrite" in _error_line(capsys)
    assert copy.read_bytes() == (scene / "left.png").read_bytes()
    assert main(["segment", "--image", str(copy), "--out", str(tmp_path), "--annotate"]) == 2
    assert "overwrite" in _error_line(capsys)


def test_resume_needs_a_batch(scene, tmp_path, capsys):
    assert _locate(scene, tmp_path, None, None, None, "--resume") == 2
    assert "--resume" in _error_line(capsys)


def test_calibrate_board_too_small(scene, tmp_path, capsys):
    rc = main(["calibrate", "--left", str(scene / "left.png"), "--right",
               str(scene / "right.png"), "--board", "1x1", "--square-m", "0.025", "--out",
               str(tmp_path / "rig.yaml")])
    assert rc == 2 and "at least 3x3 inner corners" in _error_line(capsys)
    rc = main(["calibrate", "--left", str(scene / "left.png"), "--right",
               str(scene / "right.png"), "--square-m", "25", "--out", str(tmp_path / "rig.yaml")])
    assert rc == 2 and "square size in metres? you gave 25" in _error_line(capsys)


def test_coco_rle_with_negative_counts_skips_the_image(tmp_path, capsys):
    cv2.imwrite(str(tmp_path / "a.png"), np.zeros((24, 32, 3), np.uint8))
    doc = {"images": [{"id": 1, "file_name": "a.png", "width": 32, "height": 24}],
           "categories": [{"id": 1, "name": "apple"}],
           "annotations": [{"id": 1, "image_id": 1, "category_id": 1, "bbox": [1, 1, 10, 10],
                            "segmentation": {"size": [24, 32], "counts": [-5, 20]}}]}
    (tmp_path / "c.json").write_text(json.dumps(doc))
    rc = main(["data", "convert", "--from", "coco", "--to", "yolo", "--input",
               str(tmp_path / "c.json"), "--output", str(tmp_path / "y")])
    err = capsys.readouterr().err
    assert rc == 1 and "Traceback" not in err
    assert "RLE counts from 0 to" in err and "got -5" in err


# ----------------------------------------------------------------------------- files written
def test_outputs_get_the_users_umask(scene, tmp_path):
    old = os.umask(0o027)
    try:
        assert _locate(scene, tmp_path, None, None, None, "--annotate",
                       str(tmp_path / "a.png")) == 0
    finally:
        os.umask(old)
    assert (tmp_path / "r.json").stat().st_mode & 0o777 == 0o640
    assert (tmp_path / "a.png").stat().st_mode & 0o777 == 0o640
    old = os.umask(0o002)
    try:
        assert _locate(scene, tmp_path) == 0
    finally:
        os.umask(old)
    assert (tmp_path / "r.json").stat().st_mode & 0o777 == 0o664


def test_write_errors_name_the_target_not_the_temporary_file(scene, tmp_path, capsys):
    from fruitloc._io import write_json

    target = tmp_path / "taken"
    target.mkdir()  # a folder where the file should go: refused before anything is written
    with pytest.raises(InputError, match="got a folder at .*taken"):
        write_json(target, {"a": 1})
    assert [p.name for p in tmp_path.iterdir()] == ["taken"]  # no temporary file left
    (tmp_path / "file").write_text("")
    rc = main(["locate", "--left", str(scene / "left.png"), "--right", str(scene / "right.png"),
               "--rig", str(scene / "rig.yaml"), "--json", str(tmp_path / "file" / "r.json")])
    line = _error_line(capsys)
    assert rc == 2 and "file/r.json" in line and "fruitloc-tmp" not in line, line


def test_data_show_refuses_two_images_drawn_into_one_file(tmp_path, capsys):
    for sub in ("x", "y", "z"):
        (tmp_path / sub).mkdir()
        cv2.imwrite(str(tmp_path / sub / ("b.png" if sub == "z" else "a.png")),
                    np.zeros((24, 32, 3), np.uint8))
    doc = {"images": [{"id": k + 1, "file_name": name, "width": 32, "height": 24}
                      for k, name in enumerate(("x/a.png", "y/a.png", "z/b.png"))],
           "categories": [{"id": 1, "name": "apple"}], "annotations": []}
    (tmp_path / "c.json").write_text(json.dumps(doc))
    rc = main(["data", "show", "--format", "coco", "--input", str(tmp_path / "c.json"),
               "--out", str(tmp_path / "show")])
    captured = capsys.readouterr()
    assert rc == 0 and "one image per output name" in captured.err
    assert "drew 1 of 3 images (2 failed" in captured.out
    assert sorted(p.name for p in (tmp_path / "show").iterdir()) == ["b.png"]


def test_a_file_where_an_output_folder_must_be_is_named(tmp_path, capsys):
    from fruitloc.cli import main

    (tmp_path / "taken").write_text("")
    assert main(["synth", "stereo", "--out", str(tmp_path / "taken" / "sub"), "--count", "1",
                 "--size", "64x48"]) == 2
    err = capsys.readouterr().err.strip()
    assert err == (f"fruitloc: error: expected a folder (for the outputs) at or above "
                   f"{tmp_path / 'taken' / 'sub'}, got a file there")
