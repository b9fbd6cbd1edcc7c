"""Rendered sequences (fruitloc synth sequence) and fruitloc track on them: a round trip
render -> locate -> track -> compare with the base-frame truth."""

from __future__ import annotations

import json

import numpy as np
import pytest
import yaml

from fruitloc.cli import main
from fruitloc.synth import load_scene, synth_sequence


@pytest.fixture(scope="module")
def sequence(tmp_path_factory):
    out = tmp_path_factory.mktemp("seq") / "seq"
    synth_sequence(out, 5, 7, path_m=0.3, image_wh=(640, 480), n_apples=8, lighting="overcast",
                   rectified=True, occluders=False)
    return out


def test_the_sequence_moves_the_camera_not_the_apples(sequence):
    poses = yaml.safe_load((sequence / "poses.yaml").read_text())["poses"]
    truth = json.loads((sequence / "truth_base.json").read_text())["apples"]
    assert [p["translation"][0] for p in poses] == pytest.approx(np.linspace(-0.15, 0.15, 5))
    for k, p in enumerate(poses):
        frame = load_scene(sequence / f"frame_{k:04d}").truth["apples"]
        for a, t in zip(frame, truth):   # camera frame = base frame less the camera's x
            assert np.allclose(np.array(a["center_m"]) + [p["translation"][0], 0, 0],
                               t["center_m"])


def test_track_keeps_one_id_per_apple(sequence, tmp_path, capsys):
    # the default segmenter: with `color` one apple's outline spans 57 mm of its 68 and its
    # centre is 22 mm off in one frame, which the gate rightly refuses
    assert main(["track", "--frames", str(sequence), "--out", str(tmp_path / "t.json")]) == 0
    doc = json.loads((tmp_path / "t.json").read_text())
    e = doc["evaluation"]
    assert e["true_apples_seen"] >= 4 and e["id_switches"] == 0
    assert e["fragmentations"] <= 1 and e["tracks"] <= e["true_apples_seen"] + 1
    assert e["false_tracks"] <= 1
    assert e["single_frame_error_mm"]["median"] < 5
    assert all(f["track_id"] is not None for fr in doc["frames"] for f in fr["fruits"])
    assert "apples tracked over 5 frames" in capsys.readouterr().out


def test_track_refuses_poses_that_do_not_match(sequence, tmp_path, capsys):
    (tmp_path / "poses.yaml").write_text(yaml.safe_dump({"poses": [
        {"translation": [0, 0, 0], "rotation": [0, 0, 0, 1]}]}))
    assert main(["track", "--frames", str(sequence), "--poses", str(tmp_path / "poses.yaml"),
                 "--out", str(tmp_path / "t.json")]) == 2
    assert "one pose per frame" in capsys.readouterr().err


def test_track_skips_an_unreadable_frame_and_tracks_the_others(sequence, tmp_path, capsys):
    import shutil

    bad = tmp_path / "seq"
    shutil.copytree(sequence, bad)
    (bad / "frame_0001" / "left.png").write_bytes(b"")
    assert main(["track", "--frames", str(bad), "--out", str(tmp_path / "t.json"),
                 "--segmenter", "color"]) == 0
    doc = json.loads((tmp_path / "t.json").read_text())
    assert [f["name"] for f in doc["frames"]] == ["frame_0000", "frame_0002", "frame_0003",
                                                  "frame_0004"]
    assert doc["skipped"][0]["name"] == "frame_0001" and "empty" in doc["skipped"][0]["error"]
    out = capsys.readouterr()
    assert "skipped frame frame_0001" in out.err and "1 frames skipped" in out.out


def test_sequence_metrics_count_a_track_far_from_every_apple_as_false():
    from fruitloc.cli._track import sequence_metrics

    truth = [{"center_m": [0.0, 0.0, 1.0]}, {"center_m": [0.2, 0.0, 1.0]}]
    frames = [{"fruits": [{"track_id": 1, "position_base_m": [0.001, 0.0, 1.0]},
                          {"track_id": 2, "position_base_m": [0.5, 0.5, 1.0]}]},
              {"fruits": [{"track_id": 1, "position_base_m": [0.0, 0.002, 1.0]},
                          {"track_id": 3, "position_base_m": [0.201, 0.0, 1.0]}]}]
    tracks = [{"id": k, "n_views": 1, "position_base_m": p}
              for k, p in ((1, [0.0, 0.0, 1.0]), (2, [0.5, 0.5, 1.0]), (3, [0.2, 0.0, 1.0]))]
    e = sequence_metrics(frames, tracks, truth)
    assert (e["true_apples_seen"], e["tracks"], e["false_tracks"]) == (2, 3, 1)
    assert (e["id_switches"], e["fragmentations"]) == (0, 0)
