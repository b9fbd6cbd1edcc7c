"""``fruitloc eval stereo`` on tiny rendered scenes (every point method); bad --data folders."""

from __future__ import annotations

import json
import shutil

import pytest

from fruitloc.cli import main
from fruitloc.synth import synth_stereo

REPORT_FIELDS = ("report_version", "config", "n_scenes", "n_failed", "failures", "n_true",
                 "n_localizable", "n_reported", "recall", "precision", "error_3d_mm",
                 "abs_depth_error_pct", "depth_error_pct", "by_distance", "by_occlusion",
                 "dropped", "spread", "timing_ms", "scenes", "apples", "definitions")


@pytest.fixture(scope="module")
def scenes(tmp_path_factory):
    out = tmp_path_factory.mktemp("eval_scenes")
    synth_stereo(out, 2, 5, image_wh=(320, 240), n_apples=3, progress=False)
    return out


def test_eval_stereo_writes_report(scenes, tmp_path, capsys):
    rc = main(["eval", "stereo", "--data", str(scenes), "--report", str(tmp_path / "rep.json"),
               "--segmenter", "color"])
    out = capsys.readouterr().out
    assert rc == 0
    for suffix in (".json", ".md", ".png"):
        assert (tmp_path / f"rep{suffix}").is_file()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["rep.json", "rep.md", "rep.png"]
    report = json.loads((tmp_path / "rep.json").read_text())
    for field in REPORT_FIELDS:
        assert field in report, field
    assert report["n_scenes"] == 2 and report["n_failed"] == 0
    assert report["config"]["segmenter"] == "color" and report["config"]["points"] == "sphere"
    assert report["n_true"] == len(report["apples"]) >= 2
    assert {a["scene"] for a in report["apples"]} == {"scene_0000", "scene_0001"}
    assert set(report["by_distance"]) == {"0.5-0.8", "0.8-1.1", "1.1-1.5"}
    assert set(report["by_occlusion"]) == {"slight", "moderate", "severe", "complete"}
    assert {"segment", "match", "localize", "total"} <= set(report["timing_ms"])
    assert "| recall |" in out and "rep.md" in out
    assert (tmp_path / "rep.md").read_text().startswith("# Stereo localization")


def test_eval_stereo_other_options_and_bad_scene(scenes, tmp_path, capsys):
    from fruitloc.stereo import POINT_METHODS
    data = tmp_path / "data"
    shutil.copytree(scenes / "scene_0000", data / "scene_0000")
    (data / "scene_0001").mkdir()                       # no truth.json: reported, skipped
    points = POINT_METHODS[0]
    rc = main(["eval", "stereo", "--data", str(data), "--points", points, "--report",
               str(tmp_path / "out" / "r")])
    captured = capsys.readouterr()
    assert rc == 0
    report = json.loads((tmp_path / "out" / "r.json").read_text())
    assert report["n_scenes"] == 1 and report["n_failed"] == 1
    assert report["failures"][0]["scene"] == "scene_0001"
    assert report["config"]["points"] == points
    assert "skipped scene_0001" in captured.err


@pytest.mark.parametrize("make", ["missing", "empty", "file"])
def test_eval_stereo_bad_data_exits_2(tmp_path, capsys, make):
    data = tmp_path / "data"
    if make == "empty":
        data.mkdir()
    elif make == "file":
        data.write_text("not a folder")
    rc = main(["eval", "stereo", "--data", str(data), "--report", str(tmp_path / "r")])
    err = capsys.readouterr().err
    assert rc == 2
    assert len(err.strip().splitlines()) == 1 and err.startswith("fruitloc: error: expected")
    assert not (tmp_path / "r.json").exists()


def test_eval_stereo_every_scene_bad_exits_1(tmp_path, capsys):
    (tmp_path / "data" / "scene_0000").mkdir(parents=True)
    rc = main(["eval", "stereo", "--data", str(tmp_path / "data"), "--report", str(tmp_path / "r")])
    captured = capsys.readouterr()
    assert rc == 1
    assert json.loads((tmp_path / "r.json").read_text())["n_failed"] == 1
    assert "skipped scene_0000" in captured.err and "Failed scenes" in captured.out


def test_every_point_method_runs_the_whole_pipeline(scenes):
    from fruitloc.evaluation import evaluate_stereo
    from fruitloc.pipeline import StereoConfig
    from fruitloc.stereo import POINT_METHODS

    dirs = sorted(scenes.glob("scene_*"))
    for points in POINT_METHODS:
        report = evaluate_stereo(dirs, StereoConfig(points=points))
        assert report["n_failed"] == 0, (points, report["failures"])
