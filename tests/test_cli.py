"""The command line: locate (single and batch), synth, demo, and every bad-input path.

Scenes are rendered small (320x240) so the whole file runs in seconds.
"""

from __future__ import annotations

import json
import os
import shutil
from pathlib import Path

import numpy as np
import pytest

from fruitloc.cli import find_pairs, main
from fruitloc.synth import load_scene, synth_stereo

SIZE = (320, 240)


@pytest.fixture(scope="module")
def scenes(tmp_path_factory):
    """Two rendered scenes with clearly visible apples, one rectified, one rotated+distorted."""
    out = tmp_path_factory.mktemp("scenes")
    paths = synth_stereo(out / "a", 1, 11, image_wh=SIZE, progress=False, n_apples=3,
                         rectified=True, occluders=False, lighting="overcast",
                         distance_range_m=(0.5, 0.7))
    paths += synth_stereo(out / "b", 1, 12, image_wh=SIZE, progress=False, n_apples=3,
                          rectified=False, occluders=False, lighting="day",
                          distance_range_m=(0.5, 0.7))
    return paths


def _locate(scene_dir, tmp_path, *extra):
    out = tmp_path / "result.json"
    code = main(["locate", "--left", str(scene_dir / "left.png"), "--right",
                 str(scene_dir / "right.png"), "--rig", str(scene_dir / "rig.yaml"), "--json",
                 str(out), *extra])
    return code, out


def _error_line(capsys) -> str:
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("fruitloc: error: "), err
    assert "Traceback" not in err[0]
    return err[0]


@pytest.mark.parametrize("points", ["four", "two", "sphere", "sphere+texture"])
def test_locate_round_trip_within_a_few_centimetres(scenes, tmp_path, points):
    for scene_dir in scenes:
        # the colour rule: the papers' point methods need its exact outlines (the default is
        # tested in test_regression_default.py)
        code, out = _locate(scene_dir, tmp_path, "--points", points, "--annotate",
                            str(tmp_path / "a.png"), "--segmenter", "color")
        assert code == 0
        doc = json.loads(out.read_text())
        assert doc["schema_version"] == "1.0" and doc["frame"] == "left_camera_optical"
        assert doc["units"] == "m" and set(doc["rejected"]) == {"left_only", "right_only", "unmatched", "unlocalized", "duplicates", "off_size"}
        assert doc["fruits"], "no apple located"
        truth = np.array([a["center_m"] for a in load_scene(scene_dir).truth["apples"]])
        for fruit in doc["fruits"]:
            assert set(fruit) >= {"id", "position_m", "diameter_m", "score", "box_left",
                                  "box_right", "points_left", "points_right", "depths_m", "sd_m",
                                  "lp", "cov", "pa", "match_cost", "method"}
            err_m = np.linalg.norm(truth - fruit["position_m"], axis=1).min()
            assert err_m < 0.03, f"{points}: {err_m * 1e3:.1f} mm from the nearest true apple"
        assert (tmp_path / "a.png").stat().st_size > 1000
        assert {"rectify", "segment", "match", "localize", "total"} <= set(doc["timing_ms"])


def test_a_bare_annotate_puts_the_picture_beside_the_json(scenes, tmp_path, capsys):
    code, out = _locate(scenes[0], tmp_path, "--annotate", "--segmenter", "color")
    assert code == 0 and out.with_suffix(".png").stat().st_size > 1000
    assert main(["locate", "--left", str(scenes[0] / "left.png"), "--right",
                 str(scenes[0] / "right.png"), "--rig", str(scenes[0] / "rig.yaml"), "--json",
                 "-", "--annotate", "--segmenter", "color"]) == 2
    assert "expected --annotate PNG with --json -" in _error_line(capsys)


def test_locate_with_paper_003s_route(scenes, tmp_path):
    """`--segmenter kmeans --points dense` through the CLI: apples located near true ones."""
    code, out = _locate(scenes[0], tmp_path, "--segmenter", "kmeans", "--points", "dense")
    assert code == 0
    doc = json.loads(out.read_text())
    truth = np.array([a["center_m"] for a in load_scene(scenes[0]).truth["apples"]])
    assert doc["fruits"], "no apple located"
    errors_m = [np.linalg.norm(truth - f["position_m"], axis=1).min() for f in doc["fruits"]]
    assert np.median(errors_m) < 0.03 and {f["method"] for f in doc["fruits"]} == {"dense"}


def test_locate_pose_and_its_method_reach_the_json(scenes, tmp_path, capsys):
    from fruitloc.segmentation import DEFAULT_CALYX_MODEL

    if not DEFAULT_CALYX_MODEL.is_file():
        pytest.skip("the shipped calyx model is not in this source tree")
    poses = {}
    for method in ("robust", "paper004"):
        code, out = _locate(scenes[0], tmp_path, "--segmenter", "color", "--pose",
                            "--pose-method", method)
        assert code == 0
        poses[method] = [f.get("pose") for f in json.loads(out.read_text())["fruits"]]
    # the same apples get a pose (the calyx found in both views), by different rules
    assert [p is None for p in poses["robust"]] == [p is None for p in poses["paper004"]]
    assert all(abs(np.linalg.norm(p) - 1) < 1e-6 for p in poses["robust"] if p is not None)
    with pytest.raises(SystemExit) as exc:  # argparse's usage error, exit 2, one line
        main(["locate", "--pose-method", "guess"])
    err = capsys.readouterr().err.strip().splitlines()
    assert exc.value.code == 2 and len(err) == 1 and "--pose-method" in err[0]
    assert err[0].startswith("fruitloc locate: error: ") and "--help` lists" in err[0]


def test_json_dash_is_stdout_and_links_devices_folders_are_refused(scenes, tmp_path, capsys):
    scene = scenes[0]
    args = ["locate", "--left", str(scene / "left.png"), "--right", str(scene / "right.png"),
            "--rig", str(scene / "rig.yaml"), "--segmenter", "color", "--json"]
    assert main(args + ["-"]) == 0
    out, err = capsys.readouterr()
    assert json.loads(out)["schema_version"] == "1.0"        # stdout holds the JSON alone
    assert "apples located" in err and not (Path.cwd() / "-").exists()
    target = tmp_path / "real.json"
    target.write_text("keep")
    (tmp_path / "link.json").symlink_to(target)
    os.mkfifo(tmp_path / "fifo.json")                          # a special file, as a device is
    for name, kind in (("link.json", "symbolic link"), ("fifo.json", "special file"),
                       ("folder.json", "folder")):
        if name == "folder.json":
            (tmp_path / name).mkdir()
        assert main(args + [str(tmp_path / name)]) == 2
        assert kind in _error_line(capsys)
    assert target.read_text() == "keep" and (tmp_path / "link.json").is_symlink()


def test_min_depth_bounds_the_band_and_is_checked(scenes, tmp_path, capsys):
    # Apples at 0.5-0.7 m: a nearest depth of 0.3 m (the default) or none finds them; a
    # nearest depth of 2 m puts every apple out of the band (no match).
    for depth in ("0", "0.3"):
        code, out = _locate(scenes[0], tmp_path, "--min-depth", depth)
        assert code == 0 and json.loads(out.read_text())["fruits"]
    code, out = _locate(scenes[0], tmp_path, "--min-depth", "2")
    assert code == 0 and not json.loads(out.read_text())["fruits"]
    capsys.readouterr()
    with pytest.raises(SystemExit) as exc:
        _locate(scenes[0], tmp_path, "--min-depth", "-1")
    assert exc.value.code == 2 and "expected metres >= 0" in capsys.readouterr().err
    with pytest.raises(SystemExit) as exc:            # 300 mm given as metres
        _locate(scenes[0], tmp_path, "--min-depth", "300")
    assert exc.value.code == 2 and "millimetres?" in capsys.readouterr().err


def test_scene_with_no_apples_is_an_empty_result(tmp_path):
    scene_dir = synth_stereo(tmp_path, 1, 5, image_wh=SIZE, progress=False, n_apples=0)[0]
    code, out = _locate(scene_dir, tmp_path)
    assert code == 0
    doc = json.loads(out.read_text())
    assert doc["fruits"] == [] and doc["rejected"] == {"left_only": 0, "right_only": 0, "unmatched": 0, "unlocalized": 0, "duplicates": 0, "off_size": 0}


def test_unreadable_and_truncated_images(scenes, tmp_path, capsys):
    bad = tmp_path / "bad"
    shutil.copytree(scenes[0], bad)
    (bad / "left.png").write_bytes(b"not an image at all")
    assert _locate(bad, tmp_path)[0] == 2
    assert "unreadable" in _error_line(capsys)
    data = (scenes[0] / "left.png").read_bytes()
    (bad / "left.png").write_bytes(data[: len(data) // 2])
    assert _locate(bad, tmp_path)[0] == 2
    assert "truncated" in _error_line(capsys)
    (bad / "left.png").unlink()
    assert _locate(bad, tmp_path)[0] == 2
    assert "no file" in _error_line(capsys)


def test_size_mismatch_and_rig_for_another_size(scenes, tmp_path, capsys):
    import cv2

    bad = tmp_path / "bad"
    shutil.copytree(scenes[0], bad)
    right = cv2.imread(str(bad / "right.png"))
    cv2.imwrite(str(bad / "right.png"), right[:200])
    assert _locate(bad, tmp_path)[0] == 2
    assert "same size" in _error_line(capsys)
    shutil.copy(scenes[0] / "right.png", bad / "right.png")
    text = (bad / "rig.yaml").read_text().replace("image_width: 320", "image_width: 640")
    (bad / "rig.yaml").write_text(text)
    assert _locate(bad, tmp_path)[0] == 2
    assert "rig's size 640x240" in _error_line(capsys)


def test_nan_in_rig(scenes, tmp_path, capsys):
    bad = tmp_path / "bad"
    shutil.copytree(scenes[0], bad)
    lines = (bad / "rig.yaml").read_text().splitlines()
    i = next(k for k, line in enumerate(lines) if line.startswith("T:"))
    lines[i + 4] = "   data: [ .nan, 0., 0. ]"
    (bad / "rig.yaml").write_text("\n".join(lines) + "\n")
    assert _locate(bad, tmp_path)[0] == 2
    assert "finite" in _error_line(capsys)


def test_missing_arguments_and_unknown_names(tmp_path, capsys):
    assert main(["locate", "--left", "l.png"]) == 2
    assert "--right" in _error_line(capsys)
    with pytest.raises(SystemExit) as exc:  # argparse's own usage error, also exit 2
        main(["locate", "--segmenter", "nope"])
    assert exc.value.code == 2


def test_batch_skips_and_counts_bad_pairs(scenes, tmp_path, capsys):
    pairs = tmp_path / "pairs"
    for k, scene_dir in enumerate(scenes):
        shutil.copytree(scene_dir, pairs / f"p{k}")
    (pairs / "p9").mkdir()
    (pairs / "p9" / "left.png").write_bytes(b"broken")
    shutil.copy(scenes[0] / "right.png", pairs / "p9" / "right.png")
    shutil.copy(scenes[0] / "rig.yaml", pairs / "p9" / "rig.yaml")
    out = tmp_path / "out"
    assert main(["locate", "--pairs", str(pairs), "--out", str(out), "--annotate"]) == 0
    captured = capsys.readouterr()
    assert "skipped p9" in captured.err
    summary = json.loads((out / "summary.json").read_text())
    assert (summary["pairs"], summary["located"], summary["failed"]) == (3, 2, 1)
    assert summary["failures"][0]["pair"] == "p9"
    assert (out / "p0.json").is_file() and (out / "p1.png").is_file() and not (out / "p9.json").exists()


def test_find_pairs_flat_naming(tmp_path):
    for name in ("a_left.png", "a_right.png", "b_left.jpg", "b_right.jpg", "notes.txt"):
        (tmp_path / name).write_bytes(b"")
    names = [(n, left.name, right.name, rig) for n, left, right, rig in find_pairs(tmp_path)]
    assert names == [("a", "a_left.png", "a_right.png", None), ("b", "b_left.jpg", "b_right.jpg", None)]


def test_synth_command_is_reproducible(tmp_path):
    args = ["synth", "stereo", "--count", "1", "--seed", "4", "--size", "160x120", "--out"]
    assert main(args + [str(tmp_path / "x")]) == 0
    assert main(args + [str(tmp_path / "y")]) == 0
    for name in ("left.png", "right.png", "truth.json", "rig.yaml"):
        assert (tmp_path / "x/scene_0000" / name).read_bytes() == (tmp_path / "y/scene_0000" / name).read_bytes()


def test_synth_command_renders_a_variety_and_light(tmp_path):
    args = ["synth", "stereo", "--count", "1", "--seed", "4", "--size", "160x120", "--variety",
            "green", "--lighting", "backlight", "--camera-effects", "--out", str(tmp_path)]
    assert main(args) == 0
    truth = json.loads((tmp_path / "scene_0000" / "truth.json").read_text())
    assert (truth["variety"], truth["lighting"]) == ("green", "backlight")
    with pytest.raises(SystemExit):
        main(["synth", "stereo", "--variety", "purple", "--out", str(tmp_path)])


def test_demo_prints_the_table_and_writes_the_picture(tmp_path, capsys):
    assert main(["demo", "--out", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    assert "err_mm" in out and "time per stage" in out
    assert (tmp_path / "annotated.png").is_file()
    assert json.loads((tmp_path / "result.json").read_text())["schema_version"] == "1.0"
