"""base_from_camera (RigidTransform): the file forms, known answers, bad files; the base-frame
fields of the locate and pose JSON."""

from __future__ import annotations

import json

import numpy as np
import pytest

from fruitloc.camera import RigidTransform
from fruitloc.errors import CalibrationError

# The camera 1.2 m above the base, 0.3 m forward, looking forward (REP-103 optical -> REP-105
# base_link: z forward -> x, x right -> -y, y down -> -z).
R_OPTICAL = np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])
T_M = np.array([0.3, 0.0, 1.2])
Q_XYZW = [-0.5, 0.5, -0.5, 0.5]         # the same rotation as a quaternion


def test_the_three_forms_give_the_same_transform(tmp_path):
    forms = {
        "quaternion.yaml": "frame_id: base_link\ntranslation: [0.3, 0.0, 1.2]\n"
                           "rotation: [-0.5, 0.5, -0.5, 0.5]\n",
        "matrix.json": json.dumps({"matrix": np.vstack([np.c_[R_OPTICAL, T_M],
                                                        [0, 0, 0, 1]]).tolist()}),
        "tf.yaml": "header:\n  frame_id: base_link\nchild_frame_id: camera_optical\ntransform:\n"
                   "  translation: {x: 0.3, y: 0.0, z: 1.2}\n"
                   "  rotation: {x: -0.5, y: 0.5, z: -0.5, w: 0.5}\n",
    }
    for name, text in forms.items():
        (tmp_path / name).write_text(text)
        t = RigidTransform.from_file(tmp_path / name)
        assert np.allclose(t.rotation, R_OPTICAL, atol=1e-12), name
        assert np.allclose(t.translation_m, T_M) and t.parent_frame == "base_link"
    # a point 1 m in front of the camera is 1.3 m forward of the base, at the camera's height
    assert np.allclose(t.apply([0.0, 0.0, 1.0]), [1.3, 0.0, 1.2])
    # a pose pointing down in the image (optical +y) points down in the base (-z)
    assert np.allclose(t.rotate([0.0, 1.0, 0.0]), [0.0, 0.0, -1.0])
    cov = np.diag([1e-6, 4e-6, 9e-6])                       # x, y, z sigma 1, 2, 3 mm
    assert np.allclose(np.diag(t.rotate_covariance(cov)), [9e-6, 1e-6, 4e-6])


def test_a_round_trip_through_the_matrix():
    rng = np.random.default_rng(4)
    q = rng.normal(size=4)
    q /= np.linalg.norm(q)
    t = RigidTransform.from_dict({"translation": [1, 2, 3], "rotation": q.tolist()})
    back = RigidTransform.from_dict({"matrix": t.matrix.tolist()})
    p = rng.normal(size=(5, 3))
    assert np.allclose(back.apply(p), t.apply(p))
    assert np.allclose(t.rotation @ t.rotation.T, np.eye(3), atol=1e-12)


@pytest.mark.parametrize(("doc", "words"), [
    ({"translation": [0, 0, 0]}, "translation and rotation"),
    ({"translation": [0, 0], "rotation": [0, 0, 0, 1]}, "3 finite numbers"),
    ({"translation": [0, 0, 0], "rotation": [0, 0, 0, 2]}, "unit quaternion"),
    ({"translation": [0, 0, "x"], "rotation": [0, 0, 0, 1]}, "3 numbers"),
    ({"translation": {"x": 0, "y": 0}, "rotation": [0, 0, 0, 1]}, "keys x, y, z"),
    ({"matrix": np.diag([1.0, 1.0, -1.0, 1.0]).tolist()}, "determinant"),
    ({"matrix": (2 * np.eye(4)).tolist()}, "last row"),
    ({"matrix": [[1, 0], [0, 1]]}, "4x4"),
    ([1, 2, 3], "mapping"),
    ({"translation": [True, False, 0.3], "rotation": [0, 0, 0, 1]}, "3 numbers"),
])
def test_bad_transforms_are_refused(doc, words):
    with pytest.raises(CalibrationError, match=words):
        RigidTransform.from_dict(doc)


def test_bad_files_are_refused(tmp_path):
    (tmp_path / "bad.yaml").write_text("translation: [0, 0\n")
    with pytest.raises(CalibrationError, match="parse error"):
        RigidTransform.from_file(tmp_path / "bad.yaml")


def test_locate_and_pose_json_carry_the_base_frame(tmp_path, capsys):
    from fruitloc.cli import main
    from fruitloc.synth import synth_rgbd, synth_stereo

    (tmp_path / "base.yaml").write_text("frame_id: robot_base\ntranslation: [0.3, 0.0, 1.2]\n"
                                        "rotation: [-0.5, 0.5, -0.5, 0.5]\n")
    scene = synth_stereo(tmp_path / "s", 1, 11, image_wh=(320, 240), progress=False, n_apples=3,
                         rectified=True, occluders=False, lighting="overcast",
                         distance_range_m=(0.5, 0.7))[0]
    assert main(["locate", "--left", str(scene / "left.png"), "--right", str(scene / "right.png"),
                 "--rig", str(scene / "rig.yaml"), "--segmenter", "color", "--json",
                 str(tmp_path / "r.json"), "--base-from-camera", str(tmp_path / "base.yaml")]) == 0
    doc = json.loads((tmp_path / "r.json").read_text())
    assert doc["base_frame"] == "robot_base" and doc["frame"] == "left_camera_optical"
    assert doc["fruits"]
    for f in doc["fruits"]:
        x, y, z = f["position_m"]
        assert f["position_base_m"] == pytest.approx([0.3 + z, -x, 1.2 - y], abs=2e-6)
    frame = synth_rgbd(tmp_path / "f", 1, 3, image_wh=(160, 120), progress=False, n_apples=2)[0]
    assert main(["pose", "--color", str(frame / "color.png"), "--depth", str(frame / "depth.png"),
                 "--intrinsics", str(frame / "intrinsics.yaml"), "--segmenter", "color", "--json",
                 str(tmp_path / "p.json"), "--base-from-camera", str(tmp_path / "base.yaml")]) == 0
    pose = json.loads((tmp_path / "p.json").read_text())
    assert pose["base_frame"] == "robot_base"
    assert all("position_base_m" in f for f in pose["fruits"])
    (tmp_path / "broken.yaml").write_text("rotation: [0, 0, 0, 1]\n")
    capsys.readouterr()
    assert main(["locate", "--left", str(scene / "left.png"), "--right", str(scene / "right.png"),
                 "--rig", str(scene / "rig.yaml"), "--json", str(tmp_path / "x.json"),
                 "--base-from-camera", str(tmp_path / "broken.yaml")]) == 2
    assert "translation and rotation" in capsys.readouterr().err


def test_a_translation_tens_of_metres_long_is_warned_as_millimetres():
    from fruitloc.errors import FruitlocWarning

    with pytest.warns(FruitlocWarning, match="374.2 m from base_link: a translation in "
                      "millimetres"):
        t = RigidTransform.from_dict({"translation": [100, 200, 300], "rotation": [0, 0, 0, 1]})
    assert t.translation_m.tolist() == [100, 200, 300]     # a warning, not a refusal


def test_a_pose_csv_without_its_header_shows_its_first_line(tmp_path):
    from fruitloc.camera._handeye import read_robot_poses

    (tmp_path / "p.csv").write_text("-0.2,0,1,0,0,0,1\n0.2,0,1,0,0,0,1\n")
    with pytest.raises(CalibrationError, match="got '-0.2,0,1,0,0,0,1' as the first line"):
        read_robot_poses(tmp_path / "p.csv")
