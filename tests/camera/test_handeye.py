"""Hand-eye calibration: known answers from synthetic robot poses (exact, then noisy), both
set-ups, bad input, and ``fruitloc handeye`` end to end on rendered checkerboard images
(``fruitloc synth handeye``'s among them)."""

from __future__ import annotations

import cv2
import numpy as np
import pytest
import yaml

from fruitloc.camera import RigidTransform
from fruitloc.camera._handeye import hand_eye
from fruitloc.camera._transform import rotation_from_quaternion
from fruitloc.errors import CalibrationError, InputError
from fruitloc.synth._handeye import board_views, render_checkerboard
from fruitloc.synth._handeye import random_pose as _pose

K = np.array([[600.0, 0, 320], [0, 600, 240], [0, 0, 1]])
BOARD, SQUARE_M = (9, 6), 0.025


def _board_views(rng, n):
    """camera_from_target poses looking at the board (tilted up to 35 degrees, 0.5-0.7 m: hand-eye
    needs rotation between the views; docs/guide.md)."""
    return board_views(rng, n, BOARD, SQUARE_M)


def _angle_deg(a, b):
    return np.degrees(np.arccos(np.clip((np.trace(a[:3, :3].T @ b[:3, :3]) - 1) / 2, -1, 1)))


def _eye_in_hand(rng, n=12):
    X = _pose(rng, 60, [0.05, -0.02, 0.1])                 # flange_from_camera
    base_from_target = _pose(rng, 10, [0.8, 0.1, 0.2])
    targets = _board_views(rng, n)
    flanges = [base_from_target @ np.linalg.inv(c) @ np.linalg.inv(X) for c in targets]
    return X, flanges, targets


@pytest.mark.parametrize("method", ["park", "tsai", "daniilidis"])
def test_eye_in_hand_recovers_the_camera_on_the_flange(method):
    X, flanges, targets = _eye_in_hand(np.random.default_rng(1))
    r = hand_eye(flanges, targets, mode="eye-in-hand", method=method)
    assert np.abs(r.transform[:3, 3] - X[:3, 3]).max() < 1e-6
    assert _angle_deg(r.transform, X) < 1e-4
    assert r.residual_mm < 1e-3 and r.residual_deg < 1e-4 and r.n_views == 12


def test_eye_to_hand_recovers_the_fixed_camera():
    rng = np.random.default_rng(2)
    Y = _pose(rng, 60, [0.4, 0.0, 1.2])                   # base_from_camera
    F = _pose(rng, 10, [0.0, 0.0, 0.05])                  # flange_from_target
    targets = _board_views(rng, 10)
    flanges = [Y @ c @ np.linalg.inv(F) for c in targets]
    r = hand_eye(flanges, targets, mode="eye-to-hand")
    assert np.abs(r.transform[:3, 3] - Y[:3, 3]).max() < 1e-6 and _angle_deg(r.transform, Y) < 1e-4


def test_noise_gives_an_answer_within_bounds_and_says_so():
    rng = np.random.default_rng(3)
    X, flanges, targets = _eye_in_hand(rng, 15)
    noisy = []
    for c in targets:                    # 0.5 mm and 0.1 degrees of board-pose noise
        n = _pose(rng, 0.1, rng.normal(0, 0.0005, 3))
        noisy.append(c @ n)
    r = hand_eye(flanges, noisy)
    assert np.abs(r.transform[:3, 3] - X[:3, 3]).max() < 0.003 and _angle_deg(r.transform, X) < 0.5
    assert 0.1 < r.residual_mm < 5 and r.residual_deg > 0.01


def test_bad_input_is_refused():
    X, flanges, targets = _eye_in_hand(np.random.default_rng(4), 5)
    with pytest.raises(CalibrationError, match="at least 3"):
        hand_eye(flanges[:2], targets[:2])
    with pytest.raises(InputError, match="one robot pose per board view"):
        hand_eye(flanges, targets[:4])
    with pytest.raises(InputError, match="mode"):
        hand_eye(flanges, targets, mode="eye-on-hand")
    with pytest.raises(InputError, match="method"):
        hand_eye(flanges, targets, method="magic")


def _render_board(camera_from_target):
    return render_checkerboard(K, camera_from_target, BOARD, SQUARE_M)


def test_handeye_command_on_rendered_boards(tmp_path, capsys):
    from fruitloc.cli import main

    X, flanges, targets = _eye_in_hand(np.random.default_rng(5), 12)
    for k, c in enumerate(targets):
        cv2.imwrite(str(tmp_path / f"view_{k:02d}.png"), _render_board(c))
    poses = [RigidTransform(f[:3, :3], f[:3, 3]).to_dict() for f in flanges]
    (tmp_path / "poses.yaml").write_text(yaml.safe_dump({"poses": poses}))
    (tmp_path / "cam.yaml").write_text("width: 640\nheight: 480\nfx: 600\nfy: 600\ncx: 320\n"
                                       "cy: 240\n")
    args = ["handeye", "--mode", "eye-in-hand", "--robot-poses", str(tmp_path / "poses.yaml"),
            "--images", str(tmp_path / "view_*.png"), "--intrinsics", str(tmp_path / "cam.yaml"),
            "--square-m", str(SQUARE_M), "--out", str(tmp_path / "flange_from_camera.yaml")]
    assert main(args) == 0
    out = RigidTransform.from_file(tmp_path / "flange_from_camera.yaml")
    assert np.abs(out.translation_m - X[:3, 3]).max() < 0.002
    assert _angle_deg(out.matrix, X) < 0.3
    assert "residuals" in capsys.readouterr().out
    # the CSV form of the same poses, and a count that does not match
    rows = ["x,y,z,qx,qy,qz,qw"] + [",".join(str(v) for v in p["translation"] + p["rotation"])
                                   for p in poses]
    (tmp_path / "poses.csv").write_text("\n".join(rows) + "\n")
    args[4] = str(tmp_path / "poses.csv")
    assert main(args) == 0
    (tmp_path / "short.csv").write_text("\n".join(rows[:-1]) + "\n")
    args[4] = str(tmp_path / "short.csv")
    assert main(args) == 2
    assert "one robot pose per image" in capsys.readouterr().err


def test_quaternion_round_trip_through_the_file_form():
    rng = np.random.default_rng(6)
    for _ in range(50):
        q = rng.normal(size=4)
        q /= np.linalg.norm(q)
        t = RigidTransform(rotation_from_quaternion(q), rng.normal(size=3))
        back = RigidTransform.from_dict(t.to_dict())
        assert np.allclose(back.matrix, t.matrix, atol=1e-12)


@pytest.mark.parametrize("mode", ["eye-in-hand", "eye-to-hand"])
def test_synth_handeye_views_give_back_their_truth(tmp_path, capsys, mode):
    from fruitloc.cli import main

    out = tmp_path / "he"
    assert main(["synth", "handeye", "--out", str(out), "--mode", mode, "--seed", "3"]) == 0
    assert "wrote 12 views" in capsys.readouterr().out
    assert len(list(out.glob("view_*.png"))) == 12
    assert main(["handeye", "--mode", mode, "--robot-poses", str(out / "poses.yaml"),
                 "--images", str(out / "view_*.png"), "--intrinsics",
                 str(out / "intrinsics.yaml"), "--square-m", "0.025", "--out",
                 str(tmp_path / "found.yaml")]) == 0
    found = RigidTransform.from_file(tmp_path / "found.yaml")
    truth = RigidTransform.from_file(out / "truth.yaml")
    assert found.parent_frame == truth.parent_frame
    # the board poses' error from rendered corners: as the noisy known answer's bounds
    assert np.abs(found.translation_m - truth.translation_m).max() < 0.003      # metres
    assert _angle_deg(found.matrix, truth.matrix) < 0.5
    # the same seed writes the same files
    again = tmp_path / "again"
    assert main(["synth", "handeye", "--out", str(again), "--mode", mode, "--seed", "3"]) == 0
    for name in ("view_04.png", "poses.yaml", "truth.yaml"):
        assert (again / name).read_bytes() == (out / name).read_bytes()
    assert main(["synth", "handeye", "--out", str(again), "--count", "2"]) == 2
    assert "count >= 3" in capsys.readouterr().err
