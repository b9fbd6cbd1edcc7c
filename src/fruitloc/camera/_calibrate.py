"""Stereo calibration from checkerboard pairs (OpenCV's stereo_calib recipe), to a rig file.

>>> rig, report = calibrate_stereo(lefts, rights, board_inner=(9, 6), square_m=0.025)  # doctest: +SKIP
>>> rig.save("rig.yaml")                                                                 # doctest: +SKIP
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from dataclasses import dataclass

import cv2
import numpy as np

from fruitloc._readers import read_image
from fruitloc.camera._rig import StereoRig
from fruitloc.errors import CalibrationError, InputError

# Corner refinement window and stop rule, as in OpenCV's samples/cpp/stereo_calib.cpp.
_SUBPIX_WINDOW_PX = (11, 11)
_SUBPIX_CRITERIA = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_MAX_ITER, 30, 0.01)
MIN_PAIRS = 3  # fewer views cannot constrain 5 distortion terms and the extrinsics
MIN_BOARD_CORNERS = 3  # inner corners a side: OpenCV's checkerboard finder needs more than 2
#: Checkerboard square sides accepted, metres: a side in millimetres (25 for 2.5 cm) falls out.
MIN_SQUARE_M, MAX_SQUARE_M = 1e-3, 1.0


@dataclass(frozen=True)
class CalibrationReport:
    """How well the calibration fits: RMS reprojection error and which pairs were used."""

    rms_px: float
    used: tuple[str, ...]
    skipped: tuple[str, ...]  # pairs where the board was not found in both views


def _grey(path: str | os.PathLike) -> np.ndarray:
    return read_image(path, as_grey=True)


def _corners(image: np.ndarray, board_inner: tuple[int, int]) -> np.ndarray | None:
    found, corners = cv2.findChessboardCorners(
        image, board_inner, flags=cv2.CALIB_CB_ADAPTIVE_THRESH | cv2.CALIB_CB_NORMALIZE_IMAGE)
    if not found:
        return None
    return cv2.cornerSubPix(image, corners, _SUBPIX_WINDOW_PX, (-1, -1), _SUBPIX_CRITERIA)


def calibrate_stereo(left_paths: Sequence[str | os.PathLike],
                     right_paths: Sequence[str | os.PathLike], *,
                     board_inner: tuple[int, int] = (9, 6), square_m: float = 0.025
                     ) -> tuple[StereoRig, CalibrationReport]:
    """Calibrate both cameras and their extrinsics from checkerboard pairs.

    Parameters
    ----------
    left_paths, right_paths : image files, paired by position.
    board_inner : inner corners (columns, rows) of the checkerboard.
    square_m : the side of one square in metres, so the rig's ``T`` is in metres.

    Returns
    -------
    (StereoRig, CalibrationReport). Raises :class:`CalibrationError` when fewer than
    :data:`MIN_PAIRS` pairs show the whole board in both views.
    """
    if len(left_paths) != len(right_paths) or not left_paths:
        raise InputError(f"expected as many left as right images (at least one), got "
                         f"{len(left_paths)} and {len(right_paths)}")
    if not square_m > 0:
        raise InputError(f"expected square_m > 0 (metres), got {square_m}")
    if not MIN_SQUARE_M <= square_m <= MAX_SQUARE_M:
        hint = " - in millimetres?" if MIN_SQUARE_M <= square_m * 1e-3 <= MAX_SQUARE_M else ""
        raise InputError(f"expected square_m in metres between {MIN_SQUARE_M:g} and "
                         f"{MAX_SQUARE_M:g}, got {square_m:g}{hint}")
    try:
        cols, rows = (int(v) for v in board_inner)
    except (TypeError, ValueError):
        raise InputError(f"expected board_inner as (columns, rows) of inner corners, got "
                         f"{board_inner!r}") from None
    if min(cols, rows) < MIN_BOARD_CORNERS:
        raise InputError(f"expected a checkerboard of at least {MIN_BOARD_CORNERS}x"
                         f"{MIN_BOARD_CORNERS} inner corners (COLSxROWS counts the corners "
                         f"where four squares meet, not the squares), got {cols}x{rows}")
    board_inner = (cols, rows)
    board_m = np.zeros((rows * cols, 3), np.float32)
    board_m[:, :2] = np.mgrid[0:cols, 0:rows].T.reshape(-1, 2) * square_m
    size_wh = None
    object_points, left_corners, right_corners, used, skipped = [], [], [], [], []
    for lp, rp in zip(left_paths, right_paths):
        left, right = _grey(lp), _grey(rp)
        if left.shape != right.shape or (size_wh and left.shape[::-1] != size_wh):
            raise InputError(f"expected every image of the same size, got {lp} and {rp} at "
                             f"{left.shape[::-1]} and {right.shape[::-1]}")
        size_wh = left.shape[::-1]
        cl, cr = _corners(left, board_inner), _corners(right, board_inner)
        if cl is None or cr is None:
            skipped.append(f"{lp} + {rp}")
            continue
        object_points.append(board_m)
        left_corners.append(cl)
        right_corners.append(cr)
        used.append(f"{lp} + {rp}")
    if len(used) < MIN_PAIRS:
        raise CalibrationError(f"expected the {cols}x{rows} board in both views of at least "
                               f"{MIN_PAIRS} pairs, got {len(used)}")
    try:
        _, K1, D1, _, _ = cv2.calibrateCamera(object_points, left_corners, size_wh, None, None)
        _, K2, D2, _, _ = cv2.calibrateCamera(object_points, right_corners, size_wh, None, None)
        rms, K1, D1, K2, D2, R, T, _, _ = cv2.stereoCalibrate(
            object_points, left_corners, right_corners, K1, D1, K2, D2, size_wh,
            flags=cv2.CALIB_USE_INTRINSIC_GUESS,
            criteria=(cv2.TERM_CRITERIA_COUNT + cv2.TERM_CRITERIA_EPS, 100, 1e-6))
    except cv2.error as exc:
        reason = str(exc).strip().splitlines()[-1] if str(exc).strip() else type(exc).__name__
        raise CalibrationError(f"expected views of the board OpenCV can calibrate from, got "
                               f"an OpenCV failure ({reason})") from None
    rig = StereoRig(tuple(int(v) for v in size_wh), K1, D1, K2, D2, R, T)
    return rig, CalibrationReport(float(rms), tuple(used), tuple(skipped))
