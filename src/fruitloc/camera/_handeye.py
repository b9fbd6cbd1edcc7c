"""Hand-eye calibration (``fruitloc handeye``): where the camera sits on the robot, from robot
poses and checkerboard images (OpenCV's ``calibrateHandEye``).

Two set-ups:

- **eye-in-hand** (the camera on the arm): the board stays still while the arm moves; the
  answer is ``flange_from_camera``, fixed; a result's ``base_from_camera`` is then
  ``base_from_flange @ flange_from_camera`` at the arm pose the image was taken at;
- **eye-to-hand** (the camera fixed, the board held by the arm): the answer is
  ``base_from_camera`` itself (OpenCV's recipe: the inverse flange poses go in).

Inputs per view: the flange's pose in the base (``base_from_flange``, from the arm's
controller: translation in metres, rotation as a quaternion) and the board's pose in the
camera (``camera_from_target``, from :func:`board_pose` on an image). Residuals: what should
be constant is not quite: eye-in-hand the board's pose in the base, eye-to-hand its pose in
the flange; their spread, in millimetres and degrees, says how good the answer is.

Robot pose files: YAML/JSON ``poses: [{translation: [x, y, z], rotation: [x, y, z, w]}, ...]``
(or ``matrix``), or CSV with a header ``x,y,z,qx,qy,qz,qw`` (extra columns such as ``image``
ignored), one row per image in the same (sorted) order.
"""

from __future__ import annotations

import csv
import os
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from fruitloc.camera._transform import RigidTransform, read_document
from fruitloc.errors import CalibrationError, InputError

#: OpenCV's hand-eye methods by name; Park's is the default (a closed form, robust to noise
#: in OpenCV's own comparison).
METHODS = {"park": cv2.CALIB_HAND_EYE_PARK, "tsai": cv2.CALIB_HAND_EYE_TSAI,
           "horaud": cv2.CALIB_HAND_EYE_HORAUD, "andreff": cv2.CALIB_HAND_EYE_ANDREFF,
           "daniilidis": cv2.CALIB_HAND_EYE_DANIILIDIS}
MODES = ("eye-in-hand", "eye-to-hand")
#: Fewer views than this cannot fix the rotation (two motions with distinct axes).
MIN_VIEWS = 3


def _matrix(rotation: np.ndarray, translation: np.ndarray) -> np.ndarray:
    m = np.eye(4)
    m[:3, :3], m[:3, 3] = rotation, np.ravel(translation)
    return m


def _inverse(m: np.ndarray) -> np.ndarray:
    return _matrix(m[:3, :3].T, -m[:3, :3].T @ m[:3, 3])


@dataclass(frozen=True)
class HandEyeResult:
    """``transform``: ``flange_from_camera`` (eye-in-hand) or ``base_from_camera``
    (eye-to-hand), 4x4; ``residual_mm`` / ``residual_deg``: the RMS spread of what should be
    constant (see the module docstring); ``n_views``; ``mode``; ``method``."""

    transform: np.ndarray
    residual_mm: float
    residual_deg: float
    n_views: int
    mode: str
    method: str


def _spread(poses: list[np.ndarray]) -> tuple[float, float]:
    """RMS distance (mm) of the poses' translations from their mean, and RMS angle (degrees)
    of their rotations from their mean rotation (the chordal L2 mean)."""
    t = np.array([p[:3, 3] for p in poses])
    mm = float(np.sqrt(((t - t.mean(axis=0)) ** 2).sum(axis=1).mean()) * 1e3)
    u, _, vt = np.linalg.svd(sum(p[:3, :3] for p in poses))
    mean = u @ np.diag([1, 1, np.linalg.det(u @ vt)]) @ vt
    angles = [np.degrees(np.arccos(np.clip((np.trace(mean.T @ p[:3, :3]) - 1) / 2, -1, 1)))
              for p in poses]
    return mm, float(np.sqrt(np.mean(np.square(angles))))


def hand_eye(base_from_flange: list[np.ndarray], camera_from_target: list[np.ndarray], *,
             mode: str = "eye-in-hand", method: str = "park") -> HandEyeResult:
    """Solve the hand-eye problem (see the module docstring) from paired 4x4 poses."""
    if mode not in MODES:
        raise InputError(f"expected mode among {', '.join(MODES)}, got {mode!r}")
    if method not in METHODS:
        raise InputError(f"expected method among {', '.join(METHODS)}, got {method!r}")
    n = len(base_from_flange)
    if n != len(camera_from_target):
        raise InputError(f"expected one robot pose per board view, got {n} poses and "
                         f"{len(camera_from_target)} views")
    if n < MIN_VIEWS:
        raise CalibrationError(f"expected at least {MIN_VIEWS} views (robot poses with the "
                               f"board found), got {n}")
    gripper = [np.asarray(m, float) for m in base_from_flange]
    if mode == "eye-to-hand":
        gripper = [_inverse(m) for m in gripper]         # flange_from_base
    target = [np.asarray(m, float) for m in camera_from_target]
    rot, trans = cv2.calibrateHandEye([g[:3, :3] for g in gripper], [g[:3, 3] for g in gripper],
                                      [c[:3, :3] for c in target], [c[:3, 3] for c in target],
                                      method=METHODS[method])
    x = _matrix(rot, trans)
    if not np.isfinite(x).all():
        raise CalibrationError("expected robot motions with rotations about at least two "
                               "different axes, got a degenerate set (no unique answer)")
    # eye-in-hand: base_from_target = base_from_flange X camera_from_target is constant;
    # eye-to-hand: flange_from_target = flange_from_base X camera_from_target is
    constant = [g @ x @ c for g, c in zip(gripper, target)]
    mm, deg = _spread(constant)
    return HandEyeResult(x, mm, deg, n, mode, method)


def board_pose(image_grey: np.ndarray, K: np.ndarray, dist, board_inner: tuple[int, int],
               square_m: float) -> np.ndarray | None:
    """``camera_from_target`` (4x4) of a checkerboard found in the image (inner corners
    ``board_inner`` = columns x rows, squares ``square_m``), or None where it is not found.
    The target frame is the board's: origin at the first inner corner, z into the board."""
    from fruitloc.camera._calibrate import _corners

    corners = _corners(image_grey, board_inner)
    if corners is None:
        return None
    cols, rows = board_inner
    obj = np.zeros((cols * rows, 3), np.float32)
    obj[:, :2] = np.mgrid[0:cols, 0:rows].T.reshape(-1, 2) * square_m
    ok, rvec, tvec = cv2.solvePnP(obj, corners, K, np.asarray(dist, float))
    if not ok:
        return None
    return _matrix(cv2.Rodrigues(rvec)[0], tvec)


def read_robot_poses(path: str | os.PathLike) -> list[np.ndarray]:
    """The flange poses (4x4 ``base_from_flange``) of a robot pose file (see the module
    docstring), in file order."""
    path = Path(path)
    if not path.is_file():
        raise InputError(f"expected a robot pose file, got no file at {path}")
    if path.suffix.lower() == ".csv":
        with path.open(newline="", encoding="utf-8-sig") as f:
            reader = csv.DictReader(f)
            rows = list(reader)
        need = ("x", "y", "z", "qx", "qy", "qz", "qw")
        if not rows or any(k not in rows[0] for k in need):
            header = ",".join(reader.fieldnames or [])
            raise CalibrationError(f"expected a CSV header with {','.join(need)}, got "
                                   f"{header!r} as the first line" + (
                                       "" if rows else " and no rows") + f": {path}")
        docs = [{"translation": [r["x"], r["y"], r["z"]],
                 "rotation": [r["qx"], r["qy"], r["qz"], r["qw"]]} for r in rows]
    else:
        doc = read_document(path, "a robot pose file")
        docs = doc.get("poses") if isinstance(doc, dict) else doc
        if not isinstance(docs, list) or not docs:
            raise CalibrationError(f"expected a list of poses (poses: [...]), got "
                                   f"{type(docs).__name__}: {path}")
    return [RigidTransform.from_dict(d, f"{path}, pose {k}").matrix for k, d in enumerate(docs)]


__all__ = ["HandEyeResult", "METHODS", "MODES", "board_pose", "hand_eye", "read_robot_poses"]
