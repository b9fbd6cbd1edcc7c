"""StereoLocator.stream and ``fruitloc locate --source``: folders of pairs, side-by-side
stereo videos, cameras (only their error path: this machine has none)."""

from __future__ import annotations

import json
import shutil
import warnings

import cv2
import numpy as np
import pytest

from fruitloc.camera import load_rig
from fruitloc.errors import FruitlocWarning, InputError
from fruitloc.pipeline import StereoConfig, StereoLocator
from fruitloc.pipeline._sources import describe, stereo_frames
from fruitloc.synth import synth_stereo

SIZE = (320, 240)


@pytest.fixture(scope="module")
def pairs(tmp_path_factory):
    root = tmp_path_factory.mktemp("sources") / "pairs"
    synth_stereo(root, 2, 11, image_wh=SIZE, progress=False, n_apples=3, rectified=True,
                 occluders=False, lighting="overcast", distance_range_m=(0.5, 0.7))
    return root


@pytest.fixture(scope="module")
def locator(pairs):
    rig = load_rig(pairs / "scene_0000" / "rig.yaml")
    return StereoLocator(rig, StereoConfig(segmenter="color", parallel_views=False))


def _video(path, frames, fps=10):
    h, w = frames[0].shape[:2]
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), fps, (w, h))
    assert writer.isOpened()
    for f in frames:
        writer.write(f)
    writer.release()
    return path


def test_a_folder_streams_its_pairs_and_skips_a_broken_one(pairs, locator, tmp_path):
    folder = tmp_path / "pairs"
    shutil.copytree(pairs, folder)
    broken = folder / "scene_0002"
    shutil.copytree(folder / "scene_0001", broken)
    data = (broken / "left.png").read_bytes()
    (broken / "left.png").write_bytes(data[: len(data) // 2])         # truncated
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        items = list(locator.stream(folder))
    assert [name for name, _ in items] == ["scene_0000", "scene_0001"]
    assert all(r.fruits for _, r in items)
    assert any(issubclass(w.category, FruitlocWarning) and "scene_0002" in str(w.message)
               for w in caught)
    assert [n for n, _ in locator.stream(folder, max_frames=1)] == ["scene_0000"]


def test_a_side_by_side_video_gives_the_pairs(pairs, locator, tmp_path):
    views = [(cv2.imread(str(pairs / s / "left.png")), cv2.imread(str(pairs / s / "right.png")))
             for s in ("scene_0000", "scene_0001")]
    video = _video(tmp_path / "zed.avi", [np.hstack(v) for v in views])
    frames = list(stereo_frames(video, SIZE))
    assert [f[0] for f in frames] == ["frame_000000", "frame_000001"]
    assert frames[0][1].shape == (240, 320, 3) and frames[0][2].shape == (240, 320, 3)
    # MJPEG is lossy: the views come back close, not equal
    assert np.abs(frames[0][1].astype(int) - views[0][0]).mean() < 4
    results = list(locator.stream(video))
    direct = locator.locate(views[0][0], views[0][1])
    assert len(results) == 2 and len(results[0][1].fruits) == len(direct.fruits)
    got = np.array([f.position_m for f in results[0][1].fruits])
    want = np.array([f.position_m for f in direct.fruits])
    assert np.abs(got - want).max() < 0.01                 # within 1 cm despite the JPEG


def test_bad_sources_are_refused(pairs, tmp_path):
    narrow = _video(tmp_path / "narrow.avi", [np.zeros((240, 500, 3), np.uint8)])
    with pytest.raises(InputError, match="side-by-side frames of 640x240"):
        list(stereo_frames(narrow, SIZE))
    (tmp_path / "empty").mkdir()
    for source, words in ((tmp_path / "nothing.txt", "expected a source"),
                          (tmp_path / "missing.mp4", "no file"),
                          (tmp_path / "empty", "got none")):
        with pytest.raises(InputError, match=words):
            list(stereo_frames(source, SIZE))
    (tmp_path / "fake.mp4").write_bytes(b"not a video")
    with pytest.raises(InputError, match="cannot"):
        list(stereo_frames(tmp_path / "fake.mp4", SIZE))
    assert describe(0) == describe("3") == describe("/dev/video1") == "camera"
    assert describe(pairs) == "pairs"


def test_locate_source_writes_json_lines(pairs, tmp_path, capsys):
    from fruitloc.cli import main

    args = ["locate", "--source", str(pairs), "--rig", str(pairs / "scene_0000" / "rig.yaml"),
            "--segmenter", "color"]
    assert main(args + ["--json", "-"]) == 0
    out, err = capsys.readouterr()
    docs = [json.loads(line) for line in out.splitlines()]
    assert [d["name"] for d in docs] == ["scene_0000", "scene_0001"]
    assert all(d["schema_version"] == "1.0" and d["fruits"] for d in docs)
    assert "located 2 pairs" in err
    # the scenes' own rig.yaml files are not read by a stream, and it says so
    assert "the rig.yaml of 2 pair folders" in err and "--pairs DIR --out DIR" in err
    assert main(args + ["--json", str(tmp_path / "r.jsonl"), "--max-frames", "1"]) == 0
    assert len((tmp_path / "r.jsonl").read_text().splitlines()) == 1
    capsys.readouterr()
    for extra, words in ((["--json", "-", "--left", "x.png"], "--source with --rig and --json"),
                         ([], "--json"), (["--json", "-", "--max-frames", "-1"], ">= 0")):
        assert main(args + extra) == 2
        assert words in capsys.readouterr().err
    assert main(["locate", "--left", "l.png", "--max-frames", "2"]) == 2
    assert "--max-frames with --source" in capsys.readouterr().err
