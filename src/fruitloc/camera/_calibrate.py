"""Stereo calibration from checkerboard pairs (OpenCV's stereo_calib recipe), to a rig file.

>>> rig, report = calibrate_stereo(lefts, rights, board_inner=(9, 6), square_m=0.025)  # doctest: +SKIP
>>> rig.save("rig.yaml")                                                                 # doctest: +SKIP
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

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
# Sanity bounds: a calibration outside them is refused (exit 2 in the CLI) unless forced, with
# a message naming the likely mistake. A square side in millimetres (25 for 2.5 cm) falls out.
MIN_SQUARE_M, MAX_SQUARE_M = 2e-3, 0.5
#: Stereo baselines a fruit-picking rig has (hand-held to boom-mounted), metres.
MIN_RIG_BASELINE_M, MAX_RIG_BASELINE_M = 0.01, 2.0
#: An RMS reprojection error above this says the corners or the model are wrong.
MAX_RMS_PX = 1.0
#: Fewer pairs than this rarely pin down the distortion terms (OpenCV's tutorial asks for 10).
MIN_GOOD_PAIRS = 6
#: A pair whose worse view's RMS reprojection error is above OUTLIER_FACTOR x the median of
#: all pairs' (and above OUTLIER_MIN_PX) is dropped and the calibration redone without it: a
#: blurred or misdetected board. On OpenCV's 13 sample pairs it drops pair 02 (1.23 px, the
#: threshold 0.89 px: RMS 0.444 -> 0.296 px); no other pair is above 0.64 px (docs/guide.md).
OUTLIER_FACTOR = 3.0
OUTLIER_MIN_PX = 0.3


@dataclass(frozen=True)
class CalibrationReport:
    """How well the calibration fits.

    ``rms_px``: RMS reprojection error of the final fit; ``used`` the pairs it used, with
    ``pair_errors_px`` (left, right) RMS error per used pair; ``skipped`` the pairs where the
    board was not found in both views, ``unreadable`` those with an image that cannot be read
    (and why); ``dropped`` the outlier pairs removed before the final
    fit (:data:`OUTLIER_FACTOR`); ``vertical_offset_px`` the median ``|v_left - v_right|`` of
    the used corners after rectification (0 for a perfect rig); ``problems`` the sanity checks
    that failed (a calibration is only returned with problems when forced).
    """

    rms_px: float
    used: tuple[str, ...]
    skipped: tuple[str, ...]
    pair_errors_px: tuple[tuple[float, float], ...] = ()
    dropped: tuple[str, ...] = ()
    vertical_offset_px: float = float("nan")
    problems: tuple[str, ...] = ()
    used_index: tuple[int, ...] = ()  # positions of the used pairs in the input lists
    dropped_errors_px: tuple[tuple[float, float], ...] = ()  # from the fit before dropping
    outlier_threshold_px: float = float("nan")  # the first fit's: OUTLIER_FACTOR x median
    unreadable: tuple[tuple[str, str], ...] = ()  # (pair, why) of pairs with an unreadable image

    def to_dict(self) -> dict:
        """JSON-ready form (``calibrate --report DIR`` writes it as report.json)."""
        return {"rms_px": self.rms_px, "vertical_offset_px": self.vertical_offset_px,
                "pairs": [{"pair": p, "left_px": e[0], "right_px": e[1]}
                          for p, e in zip(self.used, self.pair_errors_px)],
                "dropped": [{"pair": p, "left_px": e[0], "right_px": e[1]}
                            for p, e in zip(self.dropped, self.dropped_errors_px)],
                "outlier_threshold_px": self.outlier_threshold_px,
                "skipped": list(self.skipped), "problems": list(self.problems),
                "unreadable": [{"pair": p, "error": e} for p, e in self.unreadable]}


def _grey(path: str | os.PathLike) -> np.ndarray:
    return read_image(path, as_grey=True)


def _corners(image: np.ndarray, board_inner: tuple[int, int]) -> np.ndarray | None:
    found, corners = cv2.findChessboardCorners(
        image, board_inner, flags=cv2.CALIB_CB_ADAPTIVE_THRESH | cv2.CALIB_CB_NORMALIZE_IMAGE)
    if not found:
        return None
    return cv2.cornerSubPix(image, corners, _SUBPIX_WINDOW_PX, (-1, -1), _SUBPIX_CRITERIA)


#: ChArUco corners a pair must share (seen in both views) to be used.
MIN_CHARUCO_CORNERS = 6


@dataclass(frozen=True)
class CharucoBoard:
    """A ChArUco board (OpenCV's ``cv2.aruco.CharucoBoard``): ``squares`` (columns, rows) of
    squares, their side and the markers' side in metres, the ArUco dictionary by OpenCV's
    name. Partial views still calibrate: a pair uses the corners both views found."""

    squares: tuple[int, int]
    square_m: float
    marker_m: float
    dictionary: str = "DICT_4X4_50"

    def __post_init__(self) -> None:
        if not (len(self.squares) == 2 and min(self.squares) >= 2):
            raise InputError(f"expected a ChArUco board of at least 2x2 squares, got "
                             f"{self.squares}")
        if not 0 < self.marker_m < self.square_m:
            raise InputError(f"expected the ChArUco marker side (--marker-m) between 0 and the "
                             f"square side {self.square_m:g} m, got {self.marker_m:g}")
        if not hasattr(cv2.aruco, self.dictionary) or not self.dictionary.startswith("DICT_"):
            raise InputError(f"expected an ArUco dictionary name such as DICT_4X4_50 or "
                             f"DICT_5X5_100, got {self.dictionary!r}")

    def opencv(self):
        """The ``cv2.aruco.CharucoBoard``."""
        d = cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, self.dictionary))
        return cv2.aruco.CharucoBoard(tuple(int(v) for v in self.squares), self.square_m,
                                      self.marker_m, d)


def _charuco_pair(detector, board, left: np.ndarray, right: np.ndarray):
    """(object points, left corners, right corners) of the ChArUco corners both views found,
    or None where they share fewer than :data:`MIN_CHARUCO_CORNERS`."""
    found = []
    for image in (left, right):
        corners, ids, _, _ = detector.detectBoard(image)
        found.append({} if ids is None else dict(zip(ids.ravel().tolist(),
                                                     corners.reshape(-1, 2))))
    common = sorted(set(found[0]) & set(found[1]))
    if len(common) < MIN_CHARUCO_CORNERS:
        return None
    grid = board.getChessboardCorners()
    return (grid[common].astype(np.float32),
            *(np.array([f[i] for i in common], np.float32).reshape(-1, 1, 2) for f in found))


def calibrate_stereo(left_paths: Sequence[str | os.PathLike],
                     right_paths: Sequence[str | os.PathLike], *,
                     board_inner: tuple[int, int] = (9, 6), square_m: float = 0.025,
                     force: bool = False, charuco: CharucoBoard | None = None
                     ) -> tuple[StereoRig, CalibrationReport]:
    """Calibrate both cameras and their extrinsics from checkerboard (or ChArUco) pairs.

    Parameters
    ----------
    left_paths, right_paths : image files, paired by position.
    board_inner : inner corners (columns, rows) of the checkerboard.
    square_m : the side of one square in metres, so the rig's ``T`` is in metres.
    charuco : a :class:`CharucoBoard` instead of the checkerboard (``board_inner`` and
        ``square_m`` are then ignored; its own square side is checked as ``square_m`` is).

    Returns
    -------
    (StereoRig, CalibrationReport). Pairs whose error is an outlier are dropped and the
    calibration redone (``report.dropped``). Raises :class:`CalibrationError` when fewer than
    :data:`MIN_PAIRS` pairs show the whole board in both views, and, unless ``force``, when a
    sanity check fails (a square side or baseline outside :data:`MIN_SQUARE_M` -
    :data:`MAX_SQUARE_M` and :data:`MIN_RIG_BASELINE_M` - :data:`MAX_RIG_BASELINE_M`, an RMS
    error above :data:`MAX_RMS_PX`, fewer than :data:`MIN_GOOD_PAIRS` pairs); with ``force``
    those are listed in ``report.problems``.
    """
    if len(left_paths) != len(right_paths) or not left_paths:
        raise InputError(f"expected as many left as right images (at least one), got "
                         f"{len(left_paths)} and {len(right_paths)}")
    if charuco is not None:
        square_m, board_inner = charuco.square_m, tuple(v - 1 for v in charuco.squares)
    if not square_m > 0:
        raise InputError(f"expected square_m > 0 (metres), got {square_m}")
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
    problems = [] if MIN_SQUARE_M <= square_m <= MAX_SQUARE_M else [
        f"expected the square side in metres, between {MIN_SQUARE_M:g} and {MAX_SQUARE_M:g}, "
        f"got {square_m:g} (square size in metres? you gave {square_m:g})"]
    if problems and not force:  # before the fit, whose rig would fail on its baseline
        raise CalibrationError(problems[0] + " (--force writes the rig anyway)")
    board_m = np.zeros((rows * cols, 3), np.float32)
    board_m[:, :2] = np.mgrid[0:cols, 0:rows].T.reshape(-1, 2) * square_m
    if charuco is not None:
        board = charuco.opencv()
        detector = cv2.aruco.CharucoDetector(board)
    size_wh = None
    objects, left_corners, right_corners, used, skipped, index = [], [], [], [], [], []
    unreadable = []
    for k, (lp, rp) in enumerate(zip(left_paths, right_paths)):
        try:
            left, right = _grey(lp), _grey(rp)
        except InputError as exc:   # one bad file loses its pair, not the calibration
            unreadable.append((f"{lp} + {rp}", str(exc)))
            continue
        if left.shape != right.shape or (size_wh and left.shape[::-1] != size_wh):
            raise InputError(f"expected every image of the same size, got {lp} and {rp} at "
                             f"{left.shape[::-1]} and {right.shape[::-1]}")
        size_wh = left.shape[::-1]
        if charuco is not None:
            found = _charuco_pair(detector, board, left, right)
            obj, cl, cr = found if found is not None else (None, None, None)
        else:
            obj, cl, cr = board_m, _corners(left, board_inner), _corners(right, board_inner)
        if cl is None or cr is None:
            skipped.append(f"{lp} + {rp}")
            continue
        objects.append(obj)
        left_corners.append(cl)
        right_corners.append(cr)
        used.append(f"{lp} + {rp}")
        index.append(k)
    if len(unreadable) == len(left_paths):
        raise InputError(unreadable[0][1] + (f" (and the {len(unreadable) - 1} other pairs "
                                             "unreadable too)" if len(unreadable) > 1 else ""))
    if len(used) < MIN_PAIRS:
        what = (f"{charuco.squares[0]}x{charuco.squares[1]} ChArUco board ({MIN_CHARUCO_CORNERS}"
                " corners or more)" if charuco is not None else f"{cols}x{rows} board")
        raise CalibrationError(f"expected the {what} in both views of at least "
                               f"{MIN_PAIRS} pairs, got {len(used)}" + (
                                   f" ({len(unreadable)} pairs unreadable, the first: "
                                   f"{unreadable[0][1]})" if unreadable else ""))
    fit = _fit(objects, left_corners, right_corners, size_wh)
    worse = fit.pair_errors_px.max(axis=1)
    threshold = max(OUTLIER_MIN_PX, OUTLIER_FACTOR * float(np.median(worse)))
    outlier = worse > threshold
    dropped, dropped_errors = [], []
    if outlier.any() and len(used) - outlier.sum() >= MIN_PAIRS:
        dropped = [p for p, o in zip(used, outlier) if o]
        dropped_errors = [tuple(map(float, e)) for e, o in zip(fit.pair_errors_px, outlier) if o]
        keep = np.flatnonzero(~outlier)
        used, index = [used[k] for k in keep], [index[k] for k in keep]
        objects = [objects[k] for k in keep]
        left_corners = [left_corners[k] for k in keep]
        right_corners = [right_corners[k] for k in keep]
        fit = _fit(objects, left_corners, right_corners, size_wh)
    # the rig (and its checks) of the final fit only: the first may hold the outlier views
    rig = StereoRig(tuple(int(v) for v in size_wh), *fit.cameras)
    problems += _problems(fit.rms_px, rig.baseline_m, len(used), square_m)
    report = CalibrationReport(fit.rms_px, tuple(used), tuple(skipped),
                               tuple(tuple(map(float, e)) for e in fit.pair_errors_px),
                               tuple(dropped), rectified_vertical_offset_px(
                                   rig, left_corners, right_corners), tuple(problems),
                               tuple(index), tuple(dropped_errors), threshold,
                               tuple(unreadable))
    if problems and not force:
        raise CalibrationError(problems[0] + " (--force writes the rig anyway)")
    return rig, report


@dataclass(frozen=True)
class _Fit:
    rms_px: float
    cameras: tuple  # K1, D1, K2, D2, R, T as cv2.stereoCalibrateExtended gives them
    pair_errors_px: np.ndarray  # (N, 2): each pair's left and right RMS reprojection error


def _fit(object_points: list, left_corners: list, right_corners: list, size_wh) -> _Fit:
    """Each camera alone (intrinsics), then both together (cv2.stereoCalibrateExtended, which
    also gives each pair's errors); ``object_points[k]`` are pair ``k``'s board points."""
    try:
        _, K1, D1, _, _ = cv2.calibrateCamera(object_points, left_corners, size_wh, None, None)
        _, K2, D2, _, _ = cv2.calibrateCamera(object_points, right_corners, size_wh, None, None)
        out = cv2.stereoCalibrateExtended(
            object_points, left_corners, right_corners, K1, D1, K2, D2, size_wh,
            np.eye(3), np.zeros((3, 1)), flags=cv2.CALIB_USE_INTRINSIC_GUESS,
            criteria=(cv2.TERM_CRITERIA_COUNT + cv2.TERM_CRITERIA_EPS, 100, 1e-6))
    except cv2.error as exc:
        reason = str(exc).strip().splitlines()[-1] if str(exc).strip() else type(exc).__name__
        raise CalibrationError(f"expected views of the board OpenCV can calibrate from, got "
                               f"an OpenCV failure ({reason})") from None
    return _Fit(float(out[0]), tuple(out[1:7]), np.asarray(out[-1], np.float64).reshape(-1, 2))


def _problems(rms_px: float, baseline_m: float, n_pairs: int, square_m: float) -> list[str]:
    """The sanity checks of a finished calibration, each a message naming the likely mistake."""
    found = []
    if not MIN_RIG_BASELINE_M <= baseline_m <= MAX_RIG_BASELINE_M:
        found.append(f"expected a baseline between {MIN_RIG_BASELINE_M * 1e3:g} mm and "
                     f"{MAX_RIG_BASELINE_M:g} m, got {baseline_m:.4g} m (is --square-m in "
                     f"metres? you gave {square_m:g})")
    if rms_px > MAX_RMS_PX:
        found.append(f"expected an RMS reprojection error of at most {MAX_RMS_PX:g} px, got "
                     f"{rms_px:.3f} px (a wrong --board size, blurred views, or a board that "
                     "is not flat)")
    if n_pairs < MIN_GOOD_PAIRS:
        found.append(f"expected the board in both views of at least {MIN_GOOD_PAIRS} pairs, "
                     f"got {n_pairs} (add views with the board tilted and near the corners)")
    return found


def rectified_vertical_offset_px(rig: StereoRig, left_corners: Sequence[np.ndarray],
                                 right_corners: Sequence[np.ndarray]) -> float:
    """Median ``|v_left - v_right|`` (pixels) of matched corners moved into the rectified
    images (``cv2.undistortPoints`` with the rig's rectification): how far the rectified rows
    are from sharing each corner, the figure that the epipolar band of the matching relies on."""
    if rig.is_rectified:
        offsets = [np.abs(lc.reshape(-1, 2)[:, 1] - rc.reshape(-1, 2)[:, 1])
                   for lc, rc in zip(left_corners, right_corners)]
        return float(np.median(np.concatenate(offsets)))
    R1, R2, P1, P2, _ = rig.rectify_matrices
    offsets = []
    for lc, rc in zip(left_corners, right_corners):
        vl = cv2.undistortPoints(lc.reshape(-1, 1, 2), rig.K1, rig.D1, R=R1, P=P1)[:, 0, 1]
        vr = cv2.undistortPoints(rc.reshape(-1, 1, 2), rig.K2, rig.D2, R=R2, P=P2)[:, 0, 1]
        offsets.append(np.abs(vl - vr))
    return float(np.median(np.concatenate(offsets)))


def _error_chart(report: CalibrationReport) -> np.ndarray:
    """A bar chart (BGR image) of each pair's left and right RMS error, dropped pairs in red,
    the outlier threshold as a line: drawn with OpenCV's own fonts (nothing to download)."""
    threshold_px = report.outlier_threshold_px
    names = [p.split(" + ")[0].rsplit("/", 1)[-1] for p in report.used + report.dropped]
    errors = list(report.pair_errors_px) + list(report.dropped_errors_px)
    top = max([threshold_px, *(max(e) for e in errors)]) * 1.15
    w, h, left, bottom, bar = max(480, 36 * len(errors) + 80), 320, 56, 60, 12
    img = np.full((h, w, 3), 255, np.uint8)
    y = lambda v: int(round(h - bottom - v / top * (h - bottom - 30)))  # noqa: E731
    for tick in np.linspace(0, top, 5):
        cv2.line(img, (left, y(tick)), (w - 10, y(tick)), (225, 225, 225), 1)
        cv2.putText(img, f"{tick:.2f}", (4, y(tick) + 4), cv2.FONT_HERSHEY_SIMPLEX, 0.35,
                    (80, 80, 80), 1, cv2.LINE_AA)
    for k, (name, e) in enumerate(zip(names, errors)):
        x = left + 10 + 36 * k
        dropped = k >= len(report.used)
        for j, colour in enumerate(((200, 120, 40), (60, 160, 60))):
            colour = (40, 40, 220) if dropped else colour
            cv2.rectangle(img, (x + j * bar, y(e[j])), (x + (j + 1) * bar - 1, y(0)), colour, -1)
        cv2.putText(img, name[:10], (x - 2, h - bottom + 14 + 12 * (k % 2)),
                    cv2.FONT_HERSHEY_SIMPLEX, 0.3, (0, 0, 0), 1, cv2.LINE_AA)
    cv2.line(img, (left, y(threshold_px)), (w - 10, y(threshold_px)), (40, 40, 220), 1)
    cv2.putText(img, f"RMS reprojection error per pair, px (left, right; red: dropped; line: "
                f"outlier threshold {threshold_px:.2f})", (8, 18), cv2.FONT_HERSHEY_SIMPLEX,
                0.4, (0, 0, 0), 1, cv2.LINE_AA)
    return img


def _with_guides(left: np.ndarray, right: np.ndarray, step_px: int = 32) -> np.ndarray:
    """A rectified pair side by side with horizontal lines every ``step_px`` rows: a point
    and its match should sit on the same line."""
    both = np.hstack([left, right])
    if both.ndim == 2:
        both = cv2.cvtColor(both, cv2.COLOR_GRAY2BGR)
    for row in range(step_px // 2, both.shape[0], step_px):
        cv2.line(both, (0, row), (both.shape[1] - 1, row), (0, 200, 0), 1)
    return both


def write_calibration_report(folder: str | os.PathLike, rig: StereoRig,
                             report: CalibrationReport, left_paths: Sequence,
                             right_paths: Sequence) -> list[Path]:
    """``calibrate --report DIR``: report.json (the report, the rig's baseline and rectified
    focal length), pair_errors.png (:func:`_error_chart`) and rectified_NN.jpg for each used
    pair (:func:`_with_guides`; NN its position in the input lists, so that a dropped or
    skipped pair leaves a gap instead of renumbering the rest). Returns the files written."""
    from fruitloc._io import write_image, write_json

    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    rect = rig.rectification
    doc = {**report.to_dict(), "baseline_m": rect.baseline_m, "rectified_fx_px": rect.fx_px,
           "image_wh": list(rig.image_wh)}
    written = [folder / "report.json", folder / "pair_errors.png"]
    write_json(written[0], doc)
    write_image(written[1], _error_chart(report))
    for k in report.used_index:
        left, right = (read_image(p, as_grey=True) for p in (left_paths[k], right_paths[k]))
        path = folder / f"rectified_{k:02d}.jpg"
        write_image(path, _with_guides(*rig.rectify(left, right)))
        written.append(path)
    return written
