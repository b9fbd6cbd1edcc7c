"""``fruitloc synth rgbd`` -> ``fruitloc pose`` -> ``fruitloc eval pose``: the round trip through
the command line, against the rendered frames' exact truth, and its bad-input paths."""

from __future__ import annotations

import json

import numpy as np
import pytest

from fruitloc.cli import main
from fruitloc.rgbd import angle_error_deg


@pytest.fixture(scope="module")
def frames(tmp_path_factory):
    out = tmp_path_factory.mktemp("rgbd") / "frames"
    assert main(["synth", "rgbd", "--out", str(out), "--count", "3", "--seed", "3"]) == 0
    return out


def test_pose_round_trip_against_truth(frames, tmp_path):
    frame = frames / "frame_0000"
    out = tmp_path / "pose.json"
    assert main(["pose", "--color", str(frame / "color.png"), "--depth", str(frame / "depth.png"),
                 "--intrinsics", str(frame / "intrinsics.yaml"), "--json", str(out),
                 "--annotate", str(tmp_path / "pose.png"), "--clouds", str(tmp_path / "clouds"),
                 "--segmenter", "yolo+refine"]) == 0
    doc = json.loads(out.read_text())
    truth = json.loads((frame / "truth.json").read_text())["apples"]
    assert doc["schema_version"] == "1.0" and doc["frame"] == "color_camera_optical"
    assert doc["fruits"] and (tmp_path / "pose.png").is_file()
    assert len(list((tmp_path / "clouds").glob("apple_*.ply"))) == len(doc["fruits"])
    centres = np.array([t["center_m"] for t in truth])
    errors, angles = [], []
    for f in doc["fruits"]:
        d = np.linalg.norm(centres - f["position_m"], axis=1)
        j = int(np.argmin(d))
        if d[j] < 0.03:
            errors.append(d[j])
            if f["pose"] is not None and truth[j]["calyx_visibility"] == "full":
                angles.append(angle_error_deg(f["pose"], truth[j]["pose_axis"]))
    assert len(errors) >= 2 and np.median(errors) < 0.003, errors
    assert all(a < 20 for a in angles), angles


def test_pose_batch_skips_and_counts_a_bad_frame(frames, tmp_path):
    batch = tmp_path / "batch"
    batch.mkdir()
    for k in (0, 1):
        src = frames / f"frame_{k:04d}"
        (batch / f"f{k}_color.png").write_bytes((src / "color.png").read_bytes())
        (batch / f"f{k}_depth.png").write_bytes((src / "depth.png").read_bytes())
    (batch / "intrinsics.yaml").write_bytes((frames / "frame_0000" / "intrinsics.yaml").read_bytes())
    (batch / "f2_color.png").write_bytes((frames / "frame_0002" / "color.png").read_bytes())
    out = tmp_path / "out"
    assert main(["pose", "--frames", str(batch), "--out", str(out)]) == 0
    summary = json.loads((out / "summary.json").read_text())
    outcomes = {r["frame"]: r["outcome"] for r in summary["items"]}
    assert outcomes == {"f0": "posed", "f1": "posed", "f2": "failed"}, summary
    assert summary["frames"] == 3 and summary["posed"] == 2 and summary["failed"] == 1
    assert (out / "f0.json").is_file() and not (out / "f2.json").exists()


def test_eval_pose_reports_paper_004_figures(frames, tmp_path):
    assert main(["eval", "pose", "--data", str(frames), "--report", str(tmp_path / "ev"),
                 "--segmenter", "oracle"]) == 0
    r = json.loads((tmp_path / "ev.json").read_text())
    assert r["n_frames"] == 3 and r["recall"] >= 0.9
    assert r["centre_error_mm"]["median"] < 3.0
    assert set(r["by_calyx_visibility"]) == {"full", "partial", "none"}
    assert sum(r["angle_error_deg"]["histogram"].values()) == r["angle_error_deg"]["n"]
    assert (tmp_path / "ev.md").is_file() and (tmp_path / "ev.png").is_file()


@pytest.mark.parametrize("case, message", [
    ("colour as depth", "colour image given as depth"),
    ("sizes differ", "aligned to the colour image"),
    ("missing options", "expected --depth"),
    ("json as annotate", "to differ"),
    ("frames with clouds", "got --frames with --clouds"),
])
def test_pose_bad_input_exits_2(frames, tmp_path, capsys, case, message):
    frame = frames / "frame_0000"
    color, depth, intr = frame / "color.png", frame / "depth.png", frame / "intrinsics.yaml"
    args = ["pose", "--color", str(color), "--depth", str(depth), "--intrinsics", str(intr),
            "--json", str(tmp_path / "o.json")]
    if case == "colour as depth":
        args[4] = str(color)
    elif case == "sizes differ":
        import cv2

        small = tmp_path / "small_depth.png"
        cv2.imwrite(str(small), cv2.imread(str(depth), cv2.IMREAD_UNCHANGED)[:100, :100])
        args[4] = str(small)
    elif case == "frames with clouds":
        args = ["pose", "--frames", str(frames), "--out", str(tmp_path / "o"), "--clouds",
                str(tmp_path / "c")]
    elif case == "json as annotate":
        args[8] = str(tmp_path / "o.png")           # --json and --annotate one file
        args += ["--annotate", str(tmp_path / "o.png")]
    else:
        args = args[:3] + args[5:]
    assert main(args) == 2
    assert message in capsys.readouterr().err


def test_pose_diameter_mm_reaches_the_pose_config():
    from fruitloc.cli import _pose, build_parser
    from fruitloc.rgbd import CameraIntrinsics

    args = build_parser().parse_args(["pose", "--color", "c.png", "--depth", "d.png",
                                      "--intrinsics", "i.yaml", "--diameter-mm", "55,95"])
    locator = _pose._locator(args, CameraIntrinsics(320, 240, 300.0, 300.0, 160.0, 120.0),
                             segmenter=lambda image: None)
    assert locator.config.diameter_range_m == (0.055, 0.095)
