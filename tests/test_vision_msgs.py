"""--format vision_msgs: the Detection3DArray form of a result, field by field."""

from __future__ import annotations

import json

import numpy as np
import pytest

from fruitloc.vision_msgs import POSE_VARIANCE_RAD2, UNKNOWN_VARIANCE, to_vision_msgs
from fruitloc.camera._transform import rotation_from_quaternion

COV = [[1e-6, 0, 0], [0, 2e-6, 0], [0, 0, 9e-6]]


def _doc(**extra):
    fruits = [{"id": 0, "position_m": [0.1, 0.2, 0.8], "diameter_m": 0.08, "score": 0.9,
               "position_cov_m2": COV, "pose": [0.0, 0.0, -1.0]},
              {"id": 1, "position_m": [-0.1, 0.0, 1.0], "diameter_m": 0.07, "score": 0.6,
               "position_cov_m2": COV}]
    return {"frame": "left_camera_optical", "stamp": 1766000000.25, "fruits": fruits, **extra}


def test_fields_map_onto_detection3darray():
    msg = to_vision_msgs(_doc())
    assert msg["header"] == {"stamp": {"sec": 1766000000, "nanosec": 250000000},
                             "frame_id": "left_camera_optical_frame"}
    d0, d1 = msg["detections"]
    assert d0["id"] == "0" and d0["header"] == msg["header"]
    hyp = d0["results"][0]
    assert hyp["hypothesis"] == {"class_id": "apple", "score": 0.9}
    assert hyp["pose"]["pose"]["position"] == {"x": 0.1, "y": 0.2, "z": 0.8}
    q = hyp["pose"]["pose"]["orientation"]
    R = rotation_from_quaternion([q["x"], q["y"], q["z"], q["w"]])
    assert np.allclose(R @ [1, 0, 0], [0, 0, -1])            # x onto the pose
    cov = np.array(hyp["pose"]["covariance"]).reshape(6, 6)
    assert np.allclose(cov[:3, :3], COV) and np.allclose(np.diag(cov)[3:], POSE_VARIANCE_RAD2)
    assert d0["bbox"]["size"] == {"x": 0.08, "y": 0.08, "z": 0.08}
    assert d0["bbox"]["center"] == hyp["pose"]["pose"]
    # no pose: identity orientation, the rotation not measured
    o1 = d1["results"][0]["pose"]["pose"]["orientation"]
    assert o1 == {"x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0}
    assert np.allclose(np.diag(np.array(d1["results"][0]["pose"]["covariance"]).reshape(6, 6))[3:],
                       UNKNOWN_VARIANCE)


def test_the_base_frame_wins_and_a_missing_covariance_is_flagged():
    doc = _doc(base_frame="base_link")
    for f in doc["fruits"]:
        f["position_base_m"] = [1.0, 2.0, 3.0]
        f["position_base_cov_m2"] = COV
    doc["fruits"][0]["pose_base"] = [-1.0, 0.0, 0.0]            # half a turn
    msg = to_vision_msgs(doc)
    assert msg["header"]["frame_id"] == "base_link"
    pose = msg["detections"][0]["results"][0]["pose"]["pose"]
    assert pose["position"] == {"x": 1.0, "y": 2.0, "z": 3.0}
    q = pose["orientation"]
    assert np.allclose(rotation_from_quaternion([q["x"], q["y"], q["z"], q["w"]]) @ [1, 0, 0],
                       [-1, 0, 0])
    rgbd = {"frame": "color_camera_optical", "stamp": 0.0,
            "fruits": [{"id": 0, "position_m": [0, 0, 1.0], "diameter_m": 0.07, "score": 0.5,
                        "pose": None}]}
    cov = np.array(to_vision_msgs(rgbd)["detections"][0]["results"][0]["pose"]["covariance"])
    assert np.allclose(np.diag(cov.reshape(6, 6))[:3], -1.0)


def test_locate_writes_it(tmp_path):
    from fruitloc.cli import main
    from fruitloc.synth import synth_stereo

    scene = synth_stereo(tmp_path / "s", 1, 11, image_wh=(320, 240), progress=False, n_apples=3,
                         rectified=True, occluders=False, lighting="overcast",
                         distance_range_m=(0.5, 0.7))[0]
    args = ["locate", "--left", str(scene / "left.png"), "--right", str(scene / "right.png"),
            "--rig", str(scene / "rig.yaml"), "--segmenter", "color", "--json"]
    assert main(args + [str(tmp_path / "a.json")]) == 0
    assert main(args + [str(tmp_path / "v.json"), "--format", "vision_msgs"]) == 0
    doc, msg = (json.loads((tmp_path / n).read_text()) for n in ("a.json", "v.json"))
    assert doc["fruitloc_version"] and doc["stamp"] > 1.7e9
    assert len(msg["detections"]) == len(doc["fruits"]) > 0
    assert msg["detections"][0]["results"][0]["pose"]["pose"]["position"]["z"] == pytest.approx(
        doc["fruits"][0]["position_m"][2])
